"""The analytics at scale on PostgreSQL: a fresh database is filled with session reports spread
over 30 days, 100 GPUs and two releases, then a real `fidelity serve --workers 2` is measured on it,
at 100,000 reports and again at the full size (default 1,000,000; the issue's figure is
`--reports 10000000`), in the same run:

  POST /v1/admin/recompute  median of 5 runs (the policy over every GPU and release), first
  GET /v1/dashboard p50/p95 (200 sequential calls, last 30 days, all GPUs, the rollouts it started)
  server RSS                the largest uvicorn worker after the calls
  ingest                    reports/s through HTTP with rollups at ingest vs rollups off
                            (FIDELITY_ROLLUPS_AT_INGEST=false): two servers, runs alternated,
                            the median of each (the machine is shared and noisy)

On a 2-core machine the bulk of the rows is loaded by SQL (`INSERT ... SELECT generate_series`,
from a few hundred plausible report variants made in Python), and the rollups and evidence are
then built by `fidelity analytics rebuild` (the ingest code path); the HTTP sample goes through
every check of ingest. Targets (issue 14): dashboard p95 <= 100 ms and recompute <= 2 s at 10 M
reports, each at most 2x its figure at 100 k; ingest with rollups >= 70 % of without; RSS flat.

    .venv/bin/python bench/analytics_scale.py [--reports 10000000] [--small 100000] [--sample 4000]
"""

from __future__ import annotations

import argparse
import json
import os
import random
import signal
import statistics
import subprocess
import sys
import threading
import time
from dataclasses import dataclass
from datetime import UTC, datetime, timedelta
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from service.testing import FIDELITY, Server, create_pg_database, drop_pg_database  # noqa: E402

API_KEY, ADMIN = "bench-key-0123456789", "bench-admin-0123456789"
DAYS, GPUS, RELEASES = 30, 100, ("1.0.0", "1.1.0")

TARGET_DASH_P95_MS, TARGET_RECOMPUTE_S, TARGET_GROWTH, TARGET_INGEST_RATIO = 100.0, 2.0, 2.0, 0.70


# -- the database --------------------------------------------------------------------------------

@dataclass(frozen=True)
class Gpu:
    profile: str
    gpu: str  # a GL string that resolves to the profile exactly (synthetic GPUs: their id)
    tier: str
    target: int
    version: int


def prepare(url: str) -> list[Gpu]:
    """Migrate, seed every real GPU from the simulator, add synthetic GPUs up to 100 (settings rows
    of their own: the dashboard and the policy see 100 GPUs), and make the 30 days' partitions."""
    from device_profiles import load_profiles
    from device_profiles.store import DEFAULT_ID
    from service import store
    from service.db import make_engine, session_factory, upgrade
    from service.seed import simulate_seeds, write_seeds

    upgrade(url)
    seeds = simulate_seeds(minutes=2.0, seed=0)
    engine = make_engine(url)
    real = {p.id: p for p in load_profiles() if p.id != DEFAULT_ID}
    with session_factory(engine)() as s, s.begin():
        write_seeds(s, seeds, force=True)
        for i in range(max(0, GPUS - len(real))):
            store.change(s, f"bench-gpu-{i:02d}", "medium", 30, "seed", "bench: synthetic GPU")
        rows = store.all_current(s)
    today = datetime.now(UTC).date()
    with engine.begin() as c:
        store.ensure_partitions(c, today - timedelta(days=DAYS), today + timedelta(days=7))
    engine.dispose()
    gpus = []
    for pid, cur in sorted(rows.items()):
        if pid == DEFAULT_ID:
            continue
        p = real.get(pid)
        exact = p.renderer_strings[0] if p and p.renderer_strings else pid
        gpus.append(Gpu(pid, exact, cur.tier, cur.target_fps, cur.version))
    return gpus[:GPUS]


def _variants(gpus: list[Gpu], n_per_gpu: int = 6) -> list[dict]:
    """Plausible reports per GPU: FPS around the target, 5-30 minute sessions, drain 10-40 %/h."""
    from contracts.frame_histogram import BUCKETS, FRAME_TIME_EDGES_MS
    from contracts.on_target import session_on_target

    rng = random.Random(0)
    out = []
    for gi, g in enumerate(gpus):
        for _ in range(n_per_gpu):
            fps = round(g.target * rng.uniform(0.85, 1.0), 2)
            dur = rng.choice([300.0, 600.0, 900.0, 1800.0])
            counts = [0] * BUCKETS
            mean = 1000.0 / fps
            i = max(k for k, e in enumerate(FRAME_TIME_EDGES_MS) if e <= mean)
            frames = round(fps * dur)
            counts[i] = frames - frames // 20
            counts[min(i + 2, BUCKETS - 1)] = frames // 20
            out.append({"gi": gi, "fps": fps, "dur": dur, "frames": frames, "counts": json.dumps(counts),
                        "drain": round(rng.uniform(10, 40), 2), "on": session_on_target(fps, g.target)})
    return out


def bulk_load(url: str, gpus: list[Gpu], first: int, count: int, installs: int) -> float:
    """Rows first..first+count-1, by SQL: each row picks a variant of its install's GPU."""
    import psycopg

    variants = _variants(gpus)
    per = len(variants) // len(gpus)
    dsn = url.replace("postgresql+psycopg://", "postgresql://")
    t0 = time.perf_counter()
    with psycopg.connect(dsn, autocommit=True) as c:
        c.execute("SET TIME ZONE 'UTC'")  # the partitions are UTC days
        c.execute("CREATE TEMP TABLE v (k int PRIMARY KEY, profile text, tier text, version int, target int, "
                  "fps float8, dur float8, frames bigint, counts json, drain float8, on_target bool, gpu text)")
        with c.cursor() as cur:
            cur.executemany("INSERT INTO v VALUES (%s,%s,%s,%s,%s,%s,%s,%s,%s,%s,%s,%s)", [
                (k, gpus[x["gi"]].profile, gpus[x["gi"]].tier, gpus[x["gi"]].version, gpus[x["gi"]].target,
                 x["fps"], x["dur"], x["frames"], x["counts"], x["drain"], x["on"], gpus[x["gi"]].gpu)
                for k, x in enumerate(variants)])
        # install i plays GPU i % 100 and release i % 2; row g is a session of install hash(g) % installs
        step = 1_000_000
        for lo in range(first, first + count, step):
            hi = min(lo + step, first + count) - 1
            c.execute(f"""
                INSERT INTO session_reports (install_id, session_id, received_at, profile_id, gpu, device_model,
                    os, app_version, tier, settings_version, target_fps, duration_s, avg_fps, frames,
                    frame_counts, battery_start_pct, battery_end_pct, charging, drain_pct_per_h, on_target,
                    final_tier, probe_fps, thermal)
                SELECT 'i' || inst, 's' || g,
                       date_trunc('day', now()) - ((g % {DAYS}) || ' days')::interval
                           + ((g * 7919) % 86000 || ' seconds')::interval,
                       v.profile, v.gpu, 'bench device', 'Android 14',
                       (ARRAY['{RELEASES[0]}', '{RELEASES[1]}'])[1 + inst % 2], v.tier, v.version, v.target,
                       v.dur, v.fps, v.frames, v.counts, 90, 90 - v.drain * v.dur / 3600, false, v.drain,
                       v.on_target, v.tier, NULL, '[]'::json
                FROM (SELECT g, (g * 2654435761) % {installs} AS inst
                      FROM generate_series({lo}::bigint, {hi}::bigint) g) s
                JOIN v ON v.k = (s.inst % {len(gpus)}) * {per} + (s.g % {per})""")
            c.execute(f"""INSERT INTO session_keys (install_id, session_id, content_hash, day)
                SELECT 'i' || ((g * 2654435761) % {installs}), 's' || g, md5(g::text),
                       (date_trunc('day', now()) - ((g % {DAYS}) || ' days')::interval)::date
                FROM generate_series({lo}::bigint, {hi}::bigint) g""")
        c.execute("ANALYZE")
    return time.perf_counter() - t0


def rebuild(url: str) -> float:
    t0 = time.perf_counter()
    subprocess.run([FIDELITY, "analytics", "rebuild", "--database-url", url, "--json"], check=True,
                   stdout=subprocess.DEVNULL)
    return time.perf_counter() - t0


# -- the server ----------------------------------------------------------------------------------

class Serve(Server):
    """`fidelity serve --workers 2` on the bench database (service.testing's server, so what the
    bench measures is the server the tests start), with the resident memory of its processes."""

    def __init__(self, url: str, log: Path, **env: str) -> None:
        super().__init__(url, {"FIDELITY_API_KEYS": API_KEY, "FIDELITY_ADMIN_TOKEN": ADMIN,
                               "FIDELITY_RECOMPUTE_INTERVAL_S": "0", "FIDELITY_MAINTENANCE_INTERVAL_S": "0",
                               "FIDELITY_POLICY_COOLDOWN_S": "0",
                               "FIDELITY_RAW_RETENTION_DAYS": str(DAYS + 5), **env},
                         workers=2, log_path=log)
        self.start()

    def rss_mb(self) -> float:
        """Largest resident set of the server's processes (the supervisor and its workers)."""
        assert self.proc is not None
        best = 0.0
        for pid in os.listdir("/proc"):
            if not pid.isdigit():
                continue
            try:
                ppid = int(Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[1])
                if self.proc.pid not in (int(pid), ppid):
                    continue
                for line in Path(f"/proc/{pid}/status").read_text().splitlines():
                    if line.startswith("VmRSS:"):
                        best = max(best, int(line.split()[1]) / 1024.0)
            except (OSError, IndexError, ValueError):
                continue
        return best


@dataclass
class Figures:
    reports: int
    dash_p50_ms: float
    dash_p95_ms: float
    dash_bytes: int
    recompute_s: float
    rss_mb: float
    rebuild_s: float
    load_s: float


def measure(srv: Serve, calls: int) -> tuple[float, float, int, float]:
    import httpx

    auth = {"Authorization": f"Bearer {ADMIN}"}
    with httpx.Client(base_url=srv.url, timeout=120, headers=auth) as c:
        # the policy first: its first run at a size starts rollouts, which the dashboard shows, so
        # that both sizes show the same kind of document (measured the other way round, the small
        # one had none and the large one the small one's: 189 against 283 KB)
        rec = []
        for _ in range(5):
            t0 = time.perf_counter()
            c.post("/v1/admin/recompute").raise_for_status()
            rec.append(time.perf_counter() - t0)
        c.get("/v1/dashboard").raise_for_status()  # warm: caches, connections
        times, size = [], 0
        for _ in range(calls):
            t0 = time.perf_counter()
            r = c.get("/v1/dashboard", params={"days": DAYS})
            times.append(time.perf_counter() - t0)
            r.raise_for_status()
            size = len(r.content)
    times.sort()
    p = lambda q: 1000.0 * times[min(len(times) - 1, round(q * (len(times) - 1)))]  # noqa: E731
    return p(0.5), p(0.95), size, statistics.median(rec)


def ingest_rate(srv: Serve, gpus: list[Gpu], n: int, tag: str, threads: int = 4, batch: int = 100) -> float:
    """Reports/s of `n` plausible reports (the served settings of each real GPU), `threads` clients."""
    import httpx

    from contracts.frame_histogram import BUCKETS, FRAME_TIME_EDGES_MS

    real = [g for g in gpus if not g.profile.startswith("bench-gpu-")]
    with httpx.Client(base_url=srv.url, timeout=60) as c:
        served = {g.profile: c.get("/v1/settings", params={"gpu": g.gpu, "app_version": RELEASES[0]}).json()
                  for g in real}
    reports = []
    for k in range(n):
        g = real[k % len(real)]
        sv = served[g.profile]
        fps = round(sv["target_fps"] * 0.98, 2)
        counts = [0] * BUCKETS
        counts[max(i for i, e in enumerate(FRAME_TIME_EDGES_MS) if e <= 1000.0 / fps)] = round(fps * 900)
        reports.append({
            "session_id": f"{tag}-{k}", "install_id": f"{tag}-inst-{k % (n // 2 + 1)}", "gpu": sv["gpu"],
            "device_model": "bench device", "tier": sv["tier"], "settings_version": sv["settings_version"],
            "duration_s": 900.0, "avg_fps": fps, "target_fps": sv["target_fps"],
            "frame_time_histogram": {"edges_ms": list(FRAME_TIME_EDGES_MS), "counts": counts},
            "battery_start_pct": 90.0, "battery_end_pct": 84.0, "charging": False,
            "app_version": RELEASES[0]})
    bodies = [json.dumps({"sessions": reports[i:i + batch]}) for i in range(0, n, batch)]
    todo = iter(range(len(bodies)))
    lock = threading.Lock()
    accepted = [0]
    errors: list[str] = []

    def worker() -> None:
        with httpx.Client(base_url=srv.url, timeout=120,
                          headers={"X-Api-Key": API_KEY, "Content-Type": "application/json"}) as c:
            while True:
                with lock:
                    i = next(todo, None)
                if i is None:
                    return
                r = c.post("/v1/analytics/sessions", content=bodies[i])
                with lock:
                    if r.status_code == 200:
                        accepted[0] += r.json()["accepted"]
                    else:
                        errors.append(f"{r.status_code} {r.text[:200]}")

    t0 = time.perf_counter()
    pool = [threading.Thread(target=worker) for _ in range(threads)]
    for t in pool:
        t.start()
    for t in pool:
        t.join()
    took = time.perf_counter() - t0
    if errors or accepted[0] != n:
        raise RuntimeError(f"ingest {tag}: {accepted[0]} of {n} accepted; {errors[:3]}")
    return n / took


# -- the run -------------------------------------------------------------------------------------

def phase(url: str, gpus: list[Gpu], reports: int, load_s: float, calls: int, log: Path) -> Figures:
    print(f"[{reports:,}] analytics rebuild ...", flush=True)
    rb = rebuild(url)
    srv = Serve(url, log)
    try:
        p50, p95, size, rec = measure(srv, calls)
        rss = srv.rss_mb()
    finally:
        srv.stop()
    print(f"[{reports:,}] dashboard p50 {p50:.1f} ms p95 {p95:.1f} ms ({size:,} B); recompute {rec:.3f} s; "
          f"RSS {rss:.0f} MB; rebuild {rb:.1f} s", flush=True)
    return Figures(reports, p50, p95, size, rec, rss, rb, load_s)


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0] if __doc__ else None)
    p.add_argument("--reports", type=int, default=1_000_000, help="full size (the issue's: 10000000)")
    p.add_argument("--small", type=int, default=100_000, help="the size compared against (default 100000)")
    p.add_argument("--installs", type=int, default=200_000, help="distinct installs (default 200000)")
    p.add_argument("--sample", type=int, default=4000, help="reports posted through HTTP per ingest run")
    p.add_argument("--calls", type=int, default=200,
                   help="dashboard calls per size (default 200: a p95 of 40 calls is their third slowest)")
    p.add_argument("--rounds", type=int, default=3, help="alternated ingest runs with and without rollups")
    args = p.parse_args(argv)
    if not 0 < args.small < args.reports:
        p.error("need 0 < --small < --reports")
    signal.signal(signal.SIGTERM, lambda *_: sys.exit(143))
    name, url = create_pg_database("fidelity_bench")
    log = Path(f"/tmp/{name}.log")
    print(f"database {name}; server log {log}", flush=True)
    try:
        t0 = time.perf_counter()
        gpus = prepare(url)
        print(f"{len(gpus)} GPUs ({sum(not g.profile.startswith('bench-gpu-') for g in gpus)} real profiles), "
              f"{args.installs:,} installs, {DAYS} days, releases {', '.join(RELEASES)}; "
              f"prepared in {time.perf_counter() - t0:.1f} s", flush=True)
        load = bulk_load(url, gpus, 0, args.small, args.installs)
        small = phase(url, gpus, args.small, load, args.calls, log)
        load = bulk_load(url, gpus, args.small, args.reports - args.small, args.installs)
        print(f"[{args.reports:,}] loaded {args.reports - args.small:,} more rows in {load:.1f} s", flush=True)
        big = phase(url, gpus, args.reports, load, args.calls, log)
        print(f"ingest through HTTP: rollups at ingest and rollups off, alternated, {args.rounds} rounds "
              "each (the median of each) ...", flush=True)
        with_rollups = Serve(url, log)
        without = Serve(url, log, FIDELITY_ROLLUPS_AT_INGEST="false")
        ons, offs = [], []
        try:
            for rnd in range(args.rounds):
                ons.append(ingest_rate(with_rollups, gpus, args.sample, f"on{rnd}"))
                offs.append(ingest_rate(without, gpus, args.sample, f"off{rnd}"))
                print(f"  round {rnd + 1}: {ons[-1]:,.0f} vs {offs[-1]:,.0f} reports/s", flush=True)
        finally:
            with_rollups.stop()
            without.stop()
        on, off = statistics.median(ons), statistics.median(offs)
    finally:
        drop_pg_database(name)
        print(f"dropped database {name}", flush=True)
    return report(small, big, on, off, args)


def report(small: Figures, big: Figures, on: float, off: float, args: argparse.Namespace) -> int:
    print()
    print(f"machine: {os.cpu_count()} CPUs; PostgreSQL 127.0.0.1; fidelity serve --workers 2; "
          f"dashboard: {args.calls} sequential calls (days={DAYS}); recompute: median of 5")
    head = (f"{'reports':>12} {'dash p50 ms':>12} {'dash p95 ms':>12} {'recompute s':>12} {'RSS MB':>8} "
            f"{'rebuild s':>10}")
    print(head)
    print("-" * len(head))
    for f in (small, big):
        print(f"{f.reports:>12,} {f.dash_p50_ms:>12.1f} {f.dash_p95_ms:>12.1f} {f.recompute_s:>12.3f} "
              f"{f.rss_mb:>8.0f} {f.rebuild_s:>10.1f}")
    print(f"ingest ({args.sample:,} reports per run, batches of 100, 4 clients, median of {args.rounds} "
          f"alternated runs): rollups on {on:,.0f} reports/s, off {off:,.0f} reports/s")
    ok = True
    checks = [
        (f"dashboard p95 at {big.reports:,}: {big.dash_p95_ms:.1f} ms (target <= {TARGET_DASH_P95_MS:g})",
         big.dash_p95_ms <= TARGET_DASH_P95_MS),
        (f"recompute at {big.reports:,}: {big.recompute_s:.3f} s (target <= {TARGET_RECOMPUTE_S:g})",
         big.recompute_s <= TARGET_RECOMPUTE_S),
        (f"dashboard p95 ratio {big.reports:,}/{small.reports:,}: {big.dash_p95_ms / small.dash_p95_ms:.2f} "
         f"(target <= {TARGET_GROWTH:g})", big.dash_p95_ms / small.dash_p95_ms <= TARGET_GROWTH),
        (f"recompute ratio: {big.recompute_s / small.recompute_s:.2f} (target <= {TARGET_GROWTH:g})",
         big.recompute_s / small.recompute_s <= TARGET_GROWTH),
        (f"ingest with rollups / without: {on / off:.2f} (target >= {TARGET_INGEST_RATIO:.2f})",
         on / off >= TARGET_INGEST_RATIO),
        (f"server RSS ratio: {big.rss_mb / small.rss_mb:.2f} (flat: <= 1.25)",
         big.rss_mb / small.rss_mb <= 1.25),
    ]
    print("verdicts")
    for text, passed in checks:
        print(f"  {'PASS' if passed else 'MISS'}  {text}")
        ok = ok and passed
    if big.reports < 10_000_000:
        print(f"  (the issue's targets are stated at 10,000,000 reports; this run: {big.reports:,})")
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main())
