"""The analytics at scale on PostgreSQL: a fresh database is filled with session reports spread
over 30 days, 100 GPUs and two releases, then a real `fidelity serve --workers 2` is measured on it,
at 100,000 reports and again at the full size (default 1,000,000; the targets' size is
`--reports 10000000`), in the same run:

  POST /v1/admin/recompute  median of 5 runs (the policy over every GPU and release), first
  GET /v1/dashboard p50/p95 (200 sequential calls, last 30 days, all GPUs, the rollouts it started)
  server RSS                the largest uvicorn worker after the calls
  ingest                    reports/s through HTTP with rollups at ingest vs rollups off
                            (FIDELITY_ROLLUPS_AT_INGEST=false): two servers, runs alternated,
                            the median of each (the machine is shared and noisy)

and three phases of what grows with time rather than with reports, each a ratio in the same run:

  dashboard window          the default GET /v1/dashboard (no days=) with 30 days of rollups, and
                            again with 390 days of them (rollups are kept for ever)
  settings history          the per-worker settings reload and POST /v1/admin/recompute (in
                            process), GET /v1/settings p50/p99 on a server taking junk
                            settings_versions at 2 requests/s, at the seed's ~100 history rows and
                            at 10,000 more
  ingest during maintenance POST /v1/analytics/sessions latency while `fidelity db maintain`
                            drops an expired partition and withdraws 100,000 expired installs
                            and 300,000 old keys, against the same posts with no maintenance

On a 2-core machine the bulk of the rows is loaded by SQL (`INSERT ... SELECT generate_series`,
from a few hundred plausible report variants made in Python), and the rollups and evidence are
then built by `fidelity analytics rebuild` (the ingest code path); the HTTP sample goes through
every check of ingest. Targets: dashboard p95 <= 100 ms and recompute <= 2 s at 10 M
reports, each at most 2x its figure at 100 k; ingest with rollups >= 70 % of without; RSS flat;
the default dashboard, the settings reload, recompute and /v1/settings p99 at most 2x as history
grows; ingest p95 during maintenance at most 3x without, and no request waiting a second (it
waited for the whole maintenance: 40 s).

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

from bench.results import verdict  # noqa: E402
from service.testing import FIDELITY, Server, create_pg_database, drop_pg_database  # noqa: E402

API_KEY, ADMIN = "bench-key-0123456789", "bench-admin-0123456789"
DAYS, GPUS, RELEASES = 30, 100, ("1.0.0", "1.1.0")

TARGET_DASH_P95_MS, TARGET_RECOMPUTE_S, TARGET_GROWTH, TARGET_INGEST_RATIO = 100.0, 2.0, 2.0, 0.70
TARGET_MAINTENANCE_P95, TARGET_MAINTENANCE_WAIT_S = 3.0, 1.0  # ingest during maintenance vs not
HISTORY_ROWS, EXPIRED_INSTALLS, OLD_KEYS, OLD_ROWS = 10_000, 100_000, 300_000, 100_000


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
    seeds = simulate_seeds(seed=0)
    engine = make_engine(url)
    real = {p.id: p for p in load_profiles() if p.id != DEFAULT_ID}
    with session_factory(engine)() as s, s.begin():
        write_seeds(s, seeds, force=True)
        for i in range(max(0, GPUS - len(real))):
            store.change(s, f"bench-gpu-{i:02d}", "medium", 30, "seed", "bench: synthetic GPU")
        for rel in RELEASES:  # their reports are evidence of their own (GET /v1/admin/releases)
            store.register_release(s, rel, "bench")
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
                               "FIDELITY_RATE_SOURCE_PER_S": "0",  # one address plays every client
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


def _report(sv: dict, session: str, install: str, **over: object) -> dict:
    """A plausible report of 15 minutes on the served settings `sv`."""
    from contracts.frame_histogram import BUCKETS, FRAME_TIME_EDGES_MS

    fps = round(sv["target_fps"] * 0.98, 2)
    counts = [0] * BUCKETS
    counts[max(i for i, e in enumerate(FRAME_TIME_EDGES_MS) if e <= 1000.0 / fps)] = round(fps * 900)
    return {"session_id": session, "install_id": install, "gpu": sv["gpu"], "device_model": "bench device",
            "tier": sv["tier"], "settings_version": sv["settings_version"], "duration_s": 900.0,
            "avg_fps": fps, "target_fps": sv["target_fps"],
            "frame_time_histogram": {"edges_ms": list(FRAME_TIME_EDGES_MS), "counts": counts},
            "battery_start_pct": 90.0, "battery_end_pct": 84.0, "charging": False, "app_version": RELEASES[0],
            **over}


def _served(srv: Serve, gpus: list[Gpu]) -> dict[str, dict]:
    import httpx

    real = [g for g in gpus if not g.profile.startswith("bench-gpu-")]
    with httpx.Client(base_url=srv.url, timeout=60) as c:
        return {g.profile: c.get("/v1/settings", params={"gpu": g.gpu, "app_version": RELEASES[0]}).json()
                for g in real}


def ingest_rate(srv: Serve, gpus: list[Gpu], n: int, tag: str, threads: int = 4, batch: int = 100) -> float:
    """Reports/s of `n` plausible reports (the served settings of each real GPU), `threads` clients."""
    import httpx

    real = [g for g in gpus if not g.profile.startswith("bench-gpu-")]
    served = _served(srv, gpus)
    reports = [_report(served[real[k % len(real)].profile], f"{tag}-{k}", f"{tag}-inst-{k % (n // 2 + 1)}")
               for k in range(n)]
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


def _pg(url: str):  # type: ignore[no-untyped-def]
    import psycopg

    return psycopg.connect(url.replace("postgresql+psycopg://", "postgresql://"), autocommit=True)


def _quantile(xs: list[float], q: float) -> float:
    xs = sorted(xs)
    return xs[min(len(xs) - 1, round(q * (len(xs) - 1)))]


def _columns(table: str) -> list[str]:
    from service.tables import Base

    return [c.name for c in Base.metadata.tables[table].columns]


@dataclass
class Window:
    p50_30: float
    p95_30: float
    p50_year: float
    p95_year: float
    bytes_30: int
    bytes_year: int


def dashboard_window(url: str, log: Path, calls: int) -> Window:
    """The default dashboard (no days=) with 30 days of rollups, then with 12 earlier copies of
    them: 390 days of rollups (kept for ever)."""
    import httpx

    def run(srv: Serve) -> tuple[float, float, int]:
        with httpx.Client(base_url=srv.url, timeout=120, headers={"Authorization": f"Bearer {ADMIN}"}) as c:
            c.get("/v1/dashboard").raise_for_status()
            ts, size = [], 0
            for _ in range(calls):
                t0 = time.perf_counter()
                r = c.get("/v1/dashboard")
                ts.append(1000.0 * (time.perf_counter() - t0))
                r.raise_for_status()
                size = len(r.content)
        return _quantile(ts, 0.5), _quantile(ts, 0.95), size

    srv = Serve(url, log)
    try:
        a = run(srv)
        cols = _columns("rollup_daily")
        rest = ", ".join(c for c in cols if c != "day")
        with _pg(url) as c:
            for k in range(1, 13):  # 390 days in all
                c.execute(f"INSERT INTO rollup_daily (day, {rest}) SELECT day - {DAYS * k}, {rest} "
                          f"FROM rollup_daily WHERE day > current_date - {DAYS}")
            c.execute("ANALYZE rollup_daily")
            kept = c.execute("SELECT count(DISTINCT day) FROM rollup_daily").fetchone()[0]  # type: ignore[index]
        b = run(srv)
    finally:
        srv.stop()
    print(f"[window] default dashboard, 30 days of rollups: p50 {a[0]:.1f} p95 {a[1]:.1f} ms ({a[2]:,} B); "
          f"{kept} days kept: p50 {b[0]:.1f} p95 {b[1]:.1f} ms ({b[2]:,} B)", flush=True)
    return Window(a[0], a[1], b[0], b[1], a[2], b[2])


@dataclass
class History:
    rows: tuple[int, int]
    refresh_ms: tuple[float, float]
    recompute_s: tuple[float, float]
    settings_p50_ms: tuple[float, float]
    settings_p99_ms: tuple[float, float]


def settings_history(url: str, log: Path, gpus: list[Gpu], calls: int) -> History:
    """What the settings history costs as it grows: at the seed's rows and with `HISTORY_ROWS` more
    (old changes of other GPUs and releases: the audit's shape), the per-worker reload and the
    policy run in process, and GET /v1/settings on a server that takes junk settings_versions at
    2 requests/s (each one a miss: it used to force a reload of the whole history)."""
    import httpx

    from service import store
    from service.config import ServiceSettings
    from service.db import make_engine, session_factory
    from service.ladder import TierLadder
    from service.policy import run_recompute
    from simulator.workload import game_workload

    engine = make_engine(url)
    factory = session_factory(engine)
    cfg = ServiceSettings(database_url=url)
    ladder = TierLadder.from_workload(game_workload(cfg.workload))
    out: list[tuple[int, float, float, float, float]] = []
    try:
        for step in (0, HISTORY_ROWS):
            with _pg(url) as c:
                if step:
                    c.execute("INSERT INTO settings_changes (profile_id, app_version, version, from_tier, "
                              "to_tier, target_fps, reason, at) SELECT 'hist-' || (g % 100), 'r' || (g / 100), "
                              "1000 + g, 'high', 'medium', 30, 'step down: old history', now() - interval "
                              f"'30 days' FROM generate_series(1, {step}) g")
                    c.execute("ANALYZE settings_changes")
                rows = c.execute("SELECT count(*) FROM settings_changes").fetchone()[0]  # type: ignore[index]
            cache = store.SettingsCache(factory, 2.0)
            ts = []
            for _ in range(20):
                t0 = time.perf_counter()
                cache.refresh()
                ts.append(1000.0 * (time.perf_counter() - t0))
            rs = []
            for _ in range(3):
                t0 = time.perf_counter()
                run_recompute(factory, cfg, ladder)
                rs.append(time.perf_counter() - t0)
            srv = Serve(url, log, FIDELITY_SETTINGS_CACHE_S="2")
            try:
                sv = next(iter(_served(srv, gpus).values()))
                stop = threading.Event()

                def junk(sv: dict = sv, stop: threading.Event = stop, base: str = srv.url,
                         step: int = step) -> None:
                    with httpx.Client(base_url=base, timeout=30, headers={"X-Api-Key": API_KEY}) as c:
                        i = 0
                        while not stop.wait(0.5):
                            i += 1
                            c.post("/v1/analytics/sessions", json=_report(
                                sv, f"junk-{step}-{i}", f"junk-{step}-{i}", settings_version=10**8 + i))

                th = threading.Thread(target=junk)
                th.start()
                lat = []
                with httpx.Client(base_url=srv.url, timeout=30) as c:
                    for _ in range(calls):
                        t0 = time.perf_counter()
                        c.get("/v1/settings", params={"gpu": sv["gpu"]}).raise_for_status()
                        lat.append(1000.0 * (time.perf_counter() - t0))
                stop.set()
                th.join()
            finally:
                srv.stop()
            out.append((int(rows), statistics.median(ts), statistics.median(rs), _quantile(lat, 0.5),
                        _quantile(lat, 0.99)))
            print(f"[history {rows:,} rows] settings reload {out[-1][1]:.1f} ms, recompute {out[-1][2]:.3f} s, "
                  f"GET /v1/settings with junk posts p50 {out[-1][3]:.2f} p99 {out[-1][4]:.2f} ms", flush=True)
    finally:
        engine.dispose()
    a, b = out
    return History((a[0], b[0]), (a[1], b[1]), (a[2], b[2]), (a[3], b[3]), (a[4], b[4]))


@dataclass
class Maintenance:
    quiet_p95_ms: float
    during_p95_ms: float
    during_max_ms: float
    quiet_max_ms: float
    took_s: float
    posts: int


def maintenance_phase(url: str, log: Path, gpus: list[Gpu]) -> Maintenance:
    """Ingest latency (sequential posts of 10 reports) with no maintenance, then while `fidelity db
    maintain` drops an expired day's partition of `OLD_ROWS` rows and withdraws `EXPIRED_INSTALLS`
    expired installs and `OLD_KEYS` old keys. The expired data goes in after the server has
    started (its start-up maintenance would take it)."""
    import httpx

    from service import store
    from service.db import make_engine

    srv = Serve(url, log)
    try:
        served = list(_served(srv, gpus).values())
        old = datetime.now(UTC).date() - timedelta(days=DAYS + 10)
        engine = make_engine(url)
        with engine.begin() as c:
            store.ensure_partitions(c, old, old)
        engine.dispose()
        cols = _columns("session_reports")
        pick = ", ".join("received_at - interval '40 days'" if c == "received_at" else
                         "'old-' || session_id" if c == "session_id" else c for c in cols)
        with _pg(url) as c:
            c.execute(f"INSERT INTO session_reports ({', '.join(cols)}) SELECT {pick} FROM session_reports "
                      f"WHERE received_at >= date_trunc('day', now()) LIMIT {OLD_ROWS}")
            c.execute("INSERT INTO install_evidence (profile_id, app_version, settings_version, install_id, "
                      "sessions, counted, missed, long, room, drain_sum, drain_n, last_day) SELECT "
                      "'bench-expired', '', 1, 'x' || g, 3, 3, 1, 1, 0, 60, 3, CAST(%s AS date) "
                      f"FROM generate_series(1, {EXPIRED_INSTALLS}) g", (old,))
            c.execute("INSERT INTO version_evidence (profile_id, app_version, settings_version, installs, "
                      "missed, long_installs, room, drain_installs, drain_over, drain_high, sessions, "
                      "long_sessions) "
                      f"VALUES ('bench-expired', '', 1, {EXPIRED_INSTALLS}, 0, {EXPIRED_INSTALLS}, 0, "
                      f"{EXPIRED_INSTALLS}, 0, 0, {3 * EXPIRED_INSTALLS}, {EXPIRED_INSTALLS})")
            c.execute("INSERT INTO session_keys (install_id, session_id, content_hash, day) SELECT 'x' || g, "
                      f"'s' || g, md5(g::text), CAST(%s AS date) FROM generate_series(1, {OLD_KEYS}) g", (old,))
            c.execute("ANALYZE")
        k = [0]

        def post(c: httpx.Client) -> float:
            k[0] += 1
            body = {"sessions": [_report(served[(k[0] + j) % len(served)], f"m-{k[0]}-{j}", f"m-{k[0]}-{j}")
                                 for j in range(10)]}
            t0 = time.perf_counter()
            c.post("/v1/analytics/sessions", json=body).raise_for_status()
            return 1000.0 * (time.perf_counter() - t0)

        with httpx.Client(base_url=srv.url, timeout=120, headers={"X-Api-Key": API_KEY}) as c:
            quiet = [post(c) for _ in range(200)]
            env = {**os.environ, "FIDELITY_RAW_RETENTION_DAYS": str(DAYS + 5)}
            t0 = time.perf_counter()
            proc = subprocess.Popen([FIDELITY, "db", "maintain", "--database-url", url, "--json"], env=env,
                                    stdout=subprocess.PIPE, text=True)
            during = []
            while proc.poll() is None:
                during.append(post(c))
            took = time.perf_counter() - t0
            result = json.loads(proc.communicate()[0])
    finally:
        srv.stop()
    if proc.returncode != 0 or str(old) not in result["dropped_partitions"] \
            or result["expired_installs"] < EXPIRED_INSTALLS:
        raise RuntimeError(f"maintenance did not do its work: {result}")
    m = Maintenance(_quantile(quiet, 0.95), _quantile(during, 0.95) if during else 0.0,
                    max(during, default=0.0), max(quiet), took, len(during))
    print(f"[maintenance] {took:.1f} s ({EXPIRED_INSTALLS:,} installs, {OLD_KEYS:,} keys, a partition of "
          f"{OLD_ROWS:,} rows); ingest p95 {m.quiet_p95_ms:.1f} ms quiet, {m.during_p95_ms:.1f} ms during "
          f"({m.posts} posts, slowest {m.during_max_ms:.1f} ms)", flush=True)
    return m


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0] if __doc__ else None)
    p.add_argument("--reports", type=int, default=1_000_000, help="full size (the targets': 10000000)")
    p.add_argument("--small", type=int, default=100_000, help="the size compared against (default 100000)")
    p.add_argument("--installs", type=int, default=200_000, help="distinct installs (default 200000)")
    p.add_argument("--sample", type=int, default=4000, help="reports posted through HTTP per ingest run")
    p.add_argument("--calls", type=int, default=200,
                   help="dashboard calls per size (default 200: a p95 of 40 calls is their third slowest)")
    p.add_argument("--rounds", type=int, default=3, help="alternated ingest runs with and without rollups")
    p.add_argument("--settings-calls", type=int, default=3000,
                   help="GET /v1/settings calls per history size (default 3000: a p99 of 30)")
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
        window = dashboard_window(url, log, args.calls)
        hist = settings_history(url, log, gpus, args.settings_calls)
        maint = maintenance_phase(url, log, gpus)
    finally:
        drop_pg_database(name)
        print(f"dropped database {name}", flush=True)
    return report(small, big, on, off, window, hist, maint, args)


def report(small: Figures, big: Figures, on: float, off: float, window: Window, hist: History,
           maint: Maintenance, args: argparse.Namespace) -> int:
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
    print(f"default dashboard ({args.calls} calls): 30 days of rollups p50/p95 {window.p50_30:.1f}/"
          f"{window.p95_30:.1f} ms ({window.bytes_30:,} B), 390 days kept {window.p50_year:.1f}/"
          f"{window.p95_year:.1f} ms ({window.bytes_year:,} B)")
    for i in (0, 1):
        print(f"settings history {hist.rows[i]:,} rows: reload {hist.refresh_ms[i]:.1f} ms, recompute "
              f"{hist.recompute_s[i]:.3f} s, GET /v1/settings with junk posts p50/p99 "
              f"{hist.settings_p50_ms[i]:.2f}/{hist.settings_p99_ms[i]:.2f} ms")
    print(f"maintenance {maint.took_s:.1f} s: ingest (10 reports a post) p95 {maint.quiet_p95_ms:.1f} ms "
          "without, "
          f"{maint.during_p95_ms:.1f} ms during ({maint.posts} posts, slowest {maint.during_max_ms:.1f} ms)")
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
        (f"default dashboard p95, 390 days of rollups / 30: {window.p95_year / window.p95_30:.2f} "
         f"(target <= {TARGET_GROWTH:g})", window.p95_year / window.p95_30 <= TARGET_GROWTH),
        *((f"{name}, {hist.rows[1]:,} / {hist.rows[0]:,} history rows: {b / a:.2f} "
           f"(target <= {TARGET_GROWTH:g})", b / a <= TARGET_GROWTH) for name, (a, b) in (
            ("settings reload", hist.refresh_ms), ("recompute", hist.recompute_s),
            ("GET /v1/settings p99 with junk versions posted", hist.settings_p99_ms))),
        (f"ingest p95 during maintenance / without: {maint.during_p95_ms / maint.quiet_p95_ms:.2f} "
         f"(target <= {TARGET_MAINTENANCE_P95:g})",
         maint.during_p95_ms / maint.quiet_p95_ms <= TARGET_MAINTENANCE_P95),
        (f"slowest ingest during maintenance ({maint.took_s:.1f} s): {maint.during_max_ms / 1000:.3f} s "
         f"(target <= {TARGET_MAINTENANCE_WAIT_S:g})", maint.posts > 0
         and maint.during_max_ms <= 1000 * TARGET_MAINTENANCE_WAIT_S),
    ]
    print("verdicts")
    for text, passed in checks:
        ok = verdict(text, passed) and ok
    if big.reports < 10_000_000:
        print(f"  (the targets are stated at 10,000,000 reports; this run: {big.reports:,})")
    return 0 if ok else 1


if __name__ == "__main__":
    import sys

    import results  # bench/results.py: the same run, and its figures as JSON with --json PATH

    sys.exit(results.run(main, __file__))
