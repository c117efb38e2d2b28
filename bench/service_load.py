"""Load figures of the quality service: a real `fidelity serve --workers 2` on loopback, driven by
a load generator in another process, on SQLite and then on a fresh PostgreSQL database.

Per backend:
  (a) GET /healthz                        the trivial baseline endpoint
  (b) GET /v1/settings?gpu=...            the game-start call (served from the settings cache)
  (c) the same with If-None-Match = ETag  the 304 path
      each for a fixed duration at a fixed concurrency (closed loop, keep-alive connections);
  (d) ingest: a fixed number of reports in batches of 100 unique session ids, then the rows in
      the database are counted and must equal the reports acknowledged.
Targets: settings >= 70 % of the trivial endpoint's requests/s and >= 15,000 reports/s into
PostgreSQL (plausibility checks, rollups and rollout evidence on: the server's defaults; the run
exits 1 on a miss). Beside the ingest figure, the same run measures a floor on the same database
with the same concurrency: the same rows (as the service stores them) COPYed straight into a copy
of the raw table, a transaction per 100 rows (`raw COPY`), and prints the service's rate as a share
of it, with the machine's load average: other work on a shared 2-core machine moves both.
Its p99 latencies are printed for information only, with no verdict: a closed loop
measures throughput and counts ingest exactly, but its latencies hide queueing (a slow reply delays
the next request instead of queueing it). The p99 target (< 20 ms) is judged by
bench/service_latency.py, which measures the GETs' latency under a fixed offered rate (open loop),
up to saturation.

The load generator speaks HTTP/1.1 over asyncio streams itself (default, `--client raw`): on a
2-core machine the client shares the CPUs with the server, and a heavier client (httpx: `--client
httpx`) spends more of them on itself than the server does on a trivial request, which flattens
every ratio towards 1. Its own CPU use is printed ("client cpu") to show how much it took.

    .venv/bin/python bench/service_load.py [--duration 5] [--concurrency 32] [--backends sqlite,postgresql]
"""

from __future__ import annotations

import argparse
import asyncio
import json
import multiprocessing
import os
import platform
import signal
import subprocess
import sys
import tempfile
import time
import uuid
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import results  # bench/results.py: figures for --json
from raw_http import HOST, Conn, get_request, post_request

ROOT = Path(__file__).resolve().parents[1]
API_KEY = "bench-key-0123456789"
SETTINGS_PATH = "/v1/settings?gpu=Adreno%20(TM)%20530&device_model=x"

TARGET_RATIO = 0.70
TARGET_PG_INGEST = 15_000.0


# -- the load generator (runs in its own process) ----------------------------------------------

@dataclass
class LoadResult:
    name: str
    requests: int = 0
    seconds: float = 0.0
    latencies_s: list[float] = field(default_factory=list)
    statuses: dict[int, int] = field(default_factory=dict)
    errors: list[str] = field(default_factory=list)
    client_cpu_s: float = 0.0
    accepted: int = 0  # ingest: reports the server said it stored

    @property
    def rps(self) -> float:
        return self.requests / self.seconds if self.seconds else 0.0

    def pct_ms(self, q: float) -> float:
        if not self.latencies_s:
            return float("nan")
        xs = sorted(self.latencies_s)
        return 1000.0 * xs[min(len(xs) - 1, round(q * (len(xs) - 1)))]


async def _timed_raw(port: int, raw: bytes, expect: int, concurrency: int, per_conn: int,
                     warmup_s: float, duration_s: float, res: LoadResult) -> None:
    start = time.perf_counter()
    record_from, stop_at = start + warmup_s, start + warmup_s + duration_s

    async def one() -> None:
        conn = Conn(port)
        done = 0
        try:
            while (t0 := time.perf_counter()) < stop_at:
                if done and done % per_conn == 0:  # see --requests-per-connection
                    await conn.close()
                done += 1
                try:
                    status, _ = await conn.request(raw)
                except (OSError, asyncio.IncompleteReadError, ValueError) as exc:
                    res.errors.append(f"{type(exc).__name__}: {exc}")
                    await asyncio.sleep(0.01)
                    continue
                t1 = time.perf_counter()
                if t0 >= record_from:
                    res.requests += 1
                    res.latencies_s.append(t1 - t0)
                    res.statuses[status] = res.statuses.get(status, 0) + 1
                    if status != expect:
                        res.errors.append(f"status {status}")
        finally:
            await conn.close()

    await asyncio.gather(*(one() for _ in range(concurrency)))
    res.seconds = duration_s


async def _timed_httpx(port: int, path: str, headers: dict[str, str], expect: int, concurrency: int,
                       warmup_s: float, duration_s: float, res: LoadResult) -> None:
    import httpx

    start = time.perf_counter()
    record_from, stop_at = start + warmup_s, start + warmup_s + duration_s
    limits = httpx.Limits(max_connections=concurrency, max_keepalive_connections=concurrency)
    async with httpx.AsyncClient(base_url=f"http://{HOST}:{port}", limits=limits, timeout=30) as client:

        async def one() -> None:
            while (t0 := time.perf_counter()) < stop_at:
                try:
                    r = await client.get(path, headers=headers)
                except httpx.HTTPError as exc:
                    res.errors.append(f"{type(exc).__name__}: {exc}")
                    await asyncio.sleep(0.01)
                    continue
                t1 = time.perf_counter()
                if t0 >= record_from:
                    res.requests += 1
                    res.latencies_s.append(t1 - t0)
                    res.statuses[r.status_code] = res.statuses.get(r.status_code, 0) + 1
                    if r.status_code != expect:
                        res.errors.append(f"status {r.status_code}")

        await asyncio.gather(*(one() for _ in range(concurrency)))
    res.seconds = duration_s


def report_body(session_id: str, i: int, served: dict[str, Any], thermal: int = 1) -> dict[str, Any]:
    """A report the server's plausibility checks accept: the settings it served (`served`, its
    GET /v1/settings answer), a frame-time histogram in its fixed layout that agrees with avg_fps,
    and `thermal` thermal samples over its 15 minutes (a game reading the headroom every 30 s sends
    30, client/fleet.py's default; one that reads it as often as the service takes, 180)."""
    from contracts.frame_histogram import BUCKETS, FRAME_TIME_EDGES_MS

    target = int(served["target_fps"])
    fps = round(target * (0.90 + 0.01 * (i % 10)), 2)
    counts = [0] * BUCKETS
    counts[max(k for k, e in enumerate(FRAME_TIME_EDGES_MS) if e <= 1000.0 / fps)] = round(fps * 900)
    return {
        "session_id": session_id, "install_id": f"inst-{i % 997}", "gpu": served["gpu"],
        "device_model": "Samsung Galaxy S7 (Snapdragon 820)", "tier": served["tier"],
        "settings_version": served["settings_version"], "duration_s": 900.0, "avg_fps": fps,
        "target_fps": target,
        "frame_time_histogram": {"edges_ms": list(FRAME_TIME_EDGES_MS), "counts": counts},
        "battery_start_pct": 90.0, "battery_end_pct": 84.0, "charging": False,
        "thermal": [{"t_s": 60.0 + k * 840.0 / max(thermal - 1, 1), "headroom": 0.6, "status": 0}
                    for k in range(thermal)],
    }


async def _ingest_raw(port: int, reports: int, batch: int, concurrency: int, per_conn: int,
                      res: LoadResult, served: dict[str, Any], thermal: int = 1) -> None:
    run = uuid.uuid4().hex[:10]
    bodies = [json.dumps({"sessions": [report_body(f"b-{run}-{n}-{i}", n * batch + i, served, thermal)
                                       for i in range(min(batch, reports - n * batch))]}).encode()
              for n in range((reports + batch - 1) // batch)]
    raws = [post_request("/v1/analytics/sessions", b, {"X-Api-Key": API_KEY}) for b in bodies]
    next_batch = iter(range(len(raws)))

    async def one() -> None:
        conn = Conn(port)
        done = 0
        try:
            for n in next_batch:  # shared iterator: each batch is posted by exactly one task
                if done and done % per_conn == 0:  # see --ingest-batches-per-connection
                    await conn.close()
                done += 1
                t0 = time.perf_counter()
                try:
                    status, body = await conn.request(raws[n])
                except (OSError, asyncio.IncompleteReadError, ValueError) as exc:
                    res.errors.append(f"batch {n}: {type(exc).__name__}: {exc}")
                    continue
                res.latencies_s.append(time.perf_counter() - t0)
                res.statuses[status] = res.statuses.get(status, 0) + 1
                if status == 200:
                    out = json.loads(body)
                    res.accepted += int(out["accepted"])
                    if out["duplicates"]:
                        res.errors.append(f"batch {n}: duplicates {out['duplicates'][:3]}")
                else:
                    res.errors.append(f"batch {n}: status {status} {body[:200]!r}")
        finally:
            await conn.close()

    t0 = time.perf_counter()
    await asyncio.gather(*(one() for _ in range(concurrency)))
    res.seconds = time.perf_counter() - t0
    res.requests = sum(res.statuses.values())


def stored_row(body: dict[str, Any], served: dict[str, Any], received_at: Any) -> tuple:
    """A report as the service stores it (its raw columns, in `BASELINE_COLUMNS` order)."""
    counts = body["frame_time_histogram"]["counts"]
    drain = (body["battery_start_pct"] - body["battery_end_pct"]) * 3600.0 / body["duration_s"]
    return (body["install_id"], body["session_id"], received_at, served["profile"], body["gpu"],
            body["device_model"], "", "", body["tier"], body["settings_version"], body["target_fps"],
            body["duration_s"], body["avg_fps"], sum(counts), json.dumps(counts), None,
            body["battery_start_pct"], body["battery_end_pct"], body["charging"], drain, True, None, None,
            json.dumps(body["thermal"]))


BASELINE_COLUMNS = ("install_id, session_id, received_at, profile_id, gpu, device_model, os, app_version, "
                    "tier, settings_version, target_fps, duration_s, avg_fps, frames, frame_counts, "
                    "first_minute_counts, battery_start_pct, battery_end_pct, charging, drain_pct_per_h, "
                    "on_target, final_tier, probe_fps, thermal")


async def _baseline_copy(dsn: str, reports: int, batch: int, concurrency: int, res: LoadResult,
                         served: dict[str, Any], thermal: int = 1) -> None:
    """The floor: the rows alone, by COPY into a table like the raw one (its keys and index, not
    partitioned), one transaction per batch, `concurrency` connections, from this process."""
    from datetime import UTC, datetime

    import psycopg

    run = uuid.uuid4().hex[:10]
    now = datetime.now(UTC)
    batches = [[stored_row(report_body(f"c-{run}-{n}-{i}", n * batch + i, served, thermal), served, now)
                for i in range(min(batch, reports - n * batch))]
               for n in range((reports + batch - 1) // batch)]
    async with await psycopg.AsyncConnection.connect(dsn, autocommit=True) as c:
        await c.execute("CREATE TABLE IF NOT EXISTS bench_baseline "
                        "(LIKE session_reports INCLUDING DEFAULTS INCLUDING INDEXES)")
    next_batch = iter(range(len(batches)))

    async def one() -> None:
        async with await psycopg.AsyncConnection.connect(dsn) as c:
            for n in next_batch:
                async with c.transaction(), c.cursor() as cur, cur.copy(
                        f"COPY bench_baseline ({BASELINE_COLUMNS}) FROM STDIN") as copy:
                    for row in batches[n]:
                        await copy.write_row(row)
                res.accepted += len(batches[n])

    t0 = time.perf_counter()
    await asyncio.gather(*(one() for _ in range(concurrency)))
    res.seconds = time.perf_counter() - t0
    res.requests = len(batches)


def load_process(job: dict[str, Any]) -> LoadResult:
    """Entry point of the load-generator process."""
    try:
        import uvloop

        uvloop.install()
    except ImportError:
        pass
    res = LoadResult(job["name"])
    cpu0 = time.process_time()
    if job["kind"] == "baseline":
        coro = _baseline_copy(job["dsn"], job["reports"], job["batch"], job["concurrency"], res, job["served"],
                              job["thermal"])
    elif job["kind"] == "ingest":
        coro = _ingest_raw(job["port"], job["reports"], job["batch"], job["concurrency"], job["per_conn"], res,
                           job["served"], job["thermal"])
    elif job["client"] == "httpx":
        coro = _timed_httpx(job["port"], job["path"], job["headers"], job["expect"], job["concurrency"],
                            job["warmup_s"], job["duration_s"], res)
    else:
        coro = _timed_raw(job["port"], get_request(job["path"], job["headers"]), job["expect"],
                          job["concurrency"], job["per_conn"], job["warmup_s"], job["duration_s"], res)
    asyncio.run(coro)
    res.client_cpu_s = time.process_time() - cpu0
    res.errors = res.errors[:20] + ([f"... {len(res.errors) - 20} more"] if len(res.errors) > 20 else [])
    return res


# -- the server, the databases -----------------------------------------------------------------

def count_reports(url: str) -> int:
    from sqlalchemy import create_engine, func, select

    from service.tables import SessionReport

    engine = create_engine(url)
    try:
        with engine.connect() as c:
            return int(c.execute(select(func.count()).select_from(SessionReport)).scalar_one())
    finally:
        engine.dispose()


def served_settings(port: int) -> dict[str, Any]:
    """What the server serves the GPU of the ingest reports (a report must say so)."""
    import httpx

    r = httpx.get(f"http://{HOST}:{port}{SETTINGS_PATH}", timeout=10)
    r.raise_for_status()
    return dict(r.json())


def settings_etag(port: int) -> str:
    import httpx

    r = httpx.get(f"http://{HOST}:{port}{SETTINGS_PATH}", timeout=10)
    r.raise_for_status()
    return r.headers["etag"]


# -- the run -----------------------------------------------------------------------------------

@dataclass
class BackendFigures:
    backend: str
    healthz: LoadResult
    settings: LoadResult
    not_modified: LoadResult
    ingest: LoadResult
    stored: int
    baseline: LoadResult | None = None  # PostgreSQL: the raw COPY of the same rows
    load: tuple[float, float] = (0.0, 0.0)  # 1-minute load average before and after the ingest
    cpu_s: dict[str, float] = field(default_factory=dict)  # the ingest's CPU: server, database
    shares: list[float] = field(default_factory=list)  # the server processes' shares of its CPU


def _cpu_s(pid: int) -> float:
    """User + system CPU seconds of a process so far (0 when it is gone or unreadable)."""
    try:
        rest = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
    except (OSError, IndexError):
        return 0.0
    return (int(rest[11]) + int(rest[12])) / os.sysconf("SC_CLK_TCK")


def _tree(root: int) -> list[int]:
    """`root` and every process below it (the server's uvicorn workers)."""
    parent: dict[int, int] = {}
    for d in Path("/proc").iterdir():
        if d.name.isdigit():
            try:
                parent[int(d.name)] = int((d / "stat").read_text().rsplit(")", 1)[1].split()[1])
            except (OSError, IndexError, ValueError):
                continue
    out, todo = [], [root]
    while todo:
        p = todo.pop()
        out.append(p)
        todo += [c for c, pp in parent.items() if pp == p]
    return out


def cpu_snapshot(server_pid: int, url: str) -> dict[str, dict[int, float]]:
    """CPU seconds so far of the server's processes and of the PostgreSQL backends connected to
    its database (the same machine: /proc): the ingest's CPU per batch is the difference of two,
    a figure the machine's other load moves far less than a rate."""
    snap: dict[str, dict[int, float]] = {"server": {p: _cpu_s(p) for p in _tree(server_pid)}, "database": {}}
    if url.startswith("postgresql"):
        import psycopg

        with psycopg.connect(url.replace("postgresql+psycopg", "postgresql"), autocommit=True) as c:
            pids = [r[0] for r in c.execute("SELECT pid FROM pg_stat_activity WHERE datname = "
                                            "current_database() AND pid <> pg_backend_pid()")]
        snap["database"] = {p: _cpu_s(p) for p in pids}
    return snap


def cpu_used(before: dict[str, dict[int, float]], after: dict[str, dict[int, float]]) -> dict[str, float]:
    return {k: sum(v - before[k].get(p, 0.0) for p, v in after[k].items()) for k in after}


def worker_shares(before: dict[str, dict[int, float]], after: dict[str, dict[int, float]]) -> list[float]:
    """Each server process's share of the server's CPU, largest first: a 0.95/0.05 split says one
    worker did the work on one core (connections stay with the worker that accepted them)."""
    used = sorted((v - before["server"].get(p, 0.0) for p, v in after["server"].items()), reverse=True)
    total = sum(used)
    return [u / total for u in used if u / total >= 0.01] if total > 0 else []


def run_backend(backend: str, url: str, args: argparse.Namespace, pool: Any, tmp: Path) -> BackendFigures:
    from service.testing import FIDELITY, Server  # the `fidelity serve` runner the tests use

    print(f"[{backend}] seeding: fidelity settings seed", flush=True)
    subprocess.run([FIDELITY, "settings", "seed", "--database-url", url], check=True,
                   stdout=subprocess.DEVNULL)
    svc = Server(url, {"FIDELITY_API_KEYS": API_KEY, "FIDELITY_RECOMPUTE_INTERVAL_S": "0",
                       "FIDELITY_RATE_SOURCE_PER_S": "0"},  # one address plays every client
                 workers=args.workers, log_path=tmp / f"serve-{backend}.log")
    try:
        svc.start()
        print(f"[{backend}] fidelity serve --workers {args.workers} on {HOST}:{svc.port}", flush=True)
        etag = settings_etag(svc.port)
        timed = {"kind": "timed", "port": svc.port, "client": args.client, "concurrency": args.concurrency,
                 "per_conn": args.requests_per_connection, "warmup_s": args.warmup,
                 "duration_s": args.duration}
        gets = [
            {**timed, "name": "GET /healthz", "path": "/healthz", "headers": {}, "expect": 200},
            {**timed, "name": "GET /v1/settings", "path": SETTINGS_PATH, "headers": {}, "expect": 200},
            {**timed, "name": "GET /v1/settings 304", "path": SETTINGS_PATH,
             "headers": {"If-None-Match": etag}, "expect": 304},
        ]
        served = served_settings(svc.port)
        ingest = {"kind": "ingest", "name": f"POST ingest x{args.ingest_batch}", "port": svc.port,
                  "client": "raw", "reports": args.ingest_reports, "batch": args.ingest_batch,
                  "concurrency": args.ingest_concurrency, "per_conn": args.ingest_batches_per_connection,
                  "served": served, "thermal": args.ingest_thermal}
        done = []
        for job in ([] if args.ingest_only else gets):
            print(f"[{backend}] {job['name']} ...", flush=True)
            done.append(pool.apply(load_process, (job,)))  # in the load-generator process
        if args.ingest_only:
            done = [LoadResult(j["name"]) for j in gets]
        print(f"[{backend}] {ingest['name']} ...", flush=True)
        load0 = os.getloadavg()[0]
        assert svc.proc is not None
        cpu0 = cpu_snapshot(svc.proc.pid, url)
        done.append(pool.apply(load_process, (ingest,)))
        cpu1 = cpu_snapshot(svc.proc.pid, url)
        cpu, shares = cpu_used(cpu0, cpu1), worker_shares(cpu0, cpu1)
        load1 = os.getloadavg()[0]
        stored = count_reports(url)
    finally:
        svc.stop()
    baseline = None
    if backend == "postgresql":  # the floor, on the same database once the server is gone
        print(f"[{backend}] raw COPY of the same rows ...", flush=True)
        baseline = pool.apply(load_process, ({**ingest, "kind": "baseline", "name": "raw COPY x100",
                                              "dsn": url.replace("postgresql+psycopg", "postgresql")},))
    return BackendFigures(backend, *done, stored=stored, baseline=baseline, load=(load0, load1), cpu_s=cpu,
                         shares=shares)


def print_report(figs: list[BackendFigures], args: argparse.Namespace) -> bool:
    print()
    print(f"machine: {os.cpu_count()} CPUs, {platform.python_implementation()} {platform.python_version()}; "
          f"server: fidelity serve --workers {args.workers} (uvicorn), load generator: 1 process "
          f"({args.client} HTTP/1.1, keep-alive)")
    print(f"GETs: {args.concurrency} connections, {args.warmup:g} s warm-up + {args.duration:g} s measured; "
          f"ingest: {args.ingest_reports} reports ({args.ingest_thermal} thermal samples each) in batches of "
          f"{args.ingest_batch}, "
          f"{args.ingest_concurrency} connections, each reopened after "
          f"{args.ingest_batches_per_connection} batches")
    if args.client == "raw":
        print(f"each GET connection is reopened after {args.requests_per_connection} requests "
              "(spreads connections over the server's workers; the connect is in that request's latency)")
    print()
    head = (f"{'backend':<11} {'scenario':<24} {'req/s':>9} {'reports/s':>10} {'p50 ms':>8} {'p99 ms':>8} "
            f"{'errors':>7} {'client cpu':>10}")
    print(head)
    print("-" * len(head))
    for f in figs:
        rows = [r for r in (f.healthz, f.settings, f.not_modified) if r.requests] + [f.ingest]
        for r in rows + ([f.baseline] if f.baseline else []):
            reports = f"{r.accepted / r.seconds:,.0f}" if r in (f.ingest, f.baseline) and r.seconds else ""
            wall = r.seconds + (args.warmup if r not in (f.ingest, f.baseline) else 0.0)
            cpu = f"{100 * r.client_cpu_s / max(wall, 1e-9):.0f} %"
            print(f"{f.backend:<11} {r.name:<24} {r.rps:>9,.0f} {reports:>10} {r.pct_ms(0.50):>8.2f} "
                  f"{r.pct_ms(0.99):>8.2f} {len(r.errors):>7} {cpu:>10}")
    print()
    ok = True
    print("verdicts")
    for f in figs:
        ratio = f.settings.rps / f.healthz.rps if f.healthz.rps else 0.0
        ratio304 = f.not_modified.rps / f.healthz.rps if f.healthz.rps else 0.0
        if not args.ingest_only:
            results.verdict(f"{f.backend}: settings >= {TARGET_RATIO:.2f} x the trivial endpoint's req/s",
                            ratio >= TARGET_RATIO, f"{ratio:.2f}")
            results.verdict(f"{f.backend}: 304 >= {TARGET_RATIO:.2f} x the trivial endpoint's req/s",
                            ratio304 >= TARGET_RATIO, f"{ratio304:.2f}")
            for r in (f.settings, f.not_modified):
                print(f"  {f.backend:<11} {r.name + ' p99':<24} {r.pct_ms(0.99):6.2f} ms (closed loop, for "
                      "information: the p99 target is judged open loop by bench/service_latency.py)")
        rate = f.ingest.accepted / f.ingest.seconds if f.ingest.seconds else 0.0
        if f.backend == "postgresql":
            floor = f.baseline.accepted / f.baseline.seconds if f.baseline and f.baseline.seconds else 0.0
            versus = (f"; {rate / floor:.2f} x a raw COPY of the same rows in this run ({floor:,.0f} rows/s, "
                      f"a transaction per {args.ingest_batch}, {args.ingest_concurrency} connections)"
                      if floor else "")
            results.verdict(f"postgresql: ingest >= {TARGET_PG_INGEST:,.0f} reports/s",
                            rate >= TARGET_PG_INGEST,
                            f"{rate:,.0f} reports/s, load average {f.load[0]:.1f} before and {f.load[1]:.1f} "
                            f"after on {os.cpu_count()} CPUs{versus}")
            results.figure("postgresql ingest", rate, "reports/s",
                           f"batches of {args.ingest_batch}, load average {f.load[1]:.1f}")
            if floor:
                results.figure("postgresql ingest / raw COPY", rate / floor, "",
                               f"raw COPY {floor:,.0f} rows/s in the same run")
        else:
            print(f"  {f.backend:<11} ingest reports/s        {rate:8,.0f}  (no target)")
        batches = f.ingest.requests
        if batches and f.cpu_s:
            per = {k: 1000.0 * v / batches for k, v in f.cpu_s.items()}
            print(f"  {f.backend:<11} ingest CPU per batch    server {per['server']:.1f} ms"
                  + (f", PostgreSQL backends {per['database']:.1f} ms" if f.backend == "postgresql" else "")
                  + f", client {1000.0 * f.ingest.client_cpu_s / batches:.1f} ms (for information: "
                  "/proc's counters, which other work moves less than a rate)")
            print(f"  {f.backend:<11} ingest server CPU by process  "
                  + " / ".join(f"{100 * x:.0f} %" for x in f.shares)
                  + f" (the {args.workers} workers and uvicorn's supervisor: connections stay with the "
                  "worker that accepted them)")
            results.figure(f"{f.backend} ingest server CPU per batch", per["server"], "ms", "")
            if f.backend == "postgresql":
                results.figure("postgresql ingest database CPU per batch", per["database"], "ms", "")
        same = f.stored == f.ingest.accepted == args.ingest_reports
        results.verdict(f"{f.backend}: every acknowledged report stored, exactly once", same,
                        f"rows in the database {f.stored:,} = acknowledged {f.ingest.accepted:,} "
                        f"= sent {args.ingest_reports:,}")
        ok = ok and same
        for r in (f.healthz, f.settings, f.not_modified, f.ingest, *([f.baseline] if f.baseline else [])):
            if r.errors:
                print(f"  {f.backend:<11} {r.name}: {len(r.errors)} errors, e.g. {r.errors[:3]}; "
                      f"statuses {r.statuses}")
                ok = False
    return ok


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0] if __doc__ else None)
    p.add_argument("--duration", type=float, default=5.0, help="measured seconds per GET scenario")
    p.add_argument("--warmup", type=float, default=1.0, help="unmeasured seconds before each")
    p.add_argument("--concurrency", type=int, default=32)
    p.add_argument("--workers", type=int, default=2, help="uvicorn workers of the server")
    p.add_argument("--client", choices=("raw", "httpx"), default="raw", help="load generator for the GETs")
    p.add_argument("--requests-per-connection", type=int, default=100,
                   help="raw client: reconnect after this many requests. uvicorn's workers share one "
                   "listening socket and keep-alive connections stay where they were accepted, so "
                   "a fixed set of connections often lands on one worker (seen: 32 of 32) and the "
                   "figures then measure that split; reconnecting lets an idle worker take its share")
    p.add_argument("--ingest-reports", type=int, default=20_000)
    p.add_argument("--ingest-batch", type=int, default=100)
    p.add_argument("--ingest-concurrency", type=int, default=8)
    p.add_argument("--ingest-thermal", type=int, default=1,
                   help="thermal samples per report (default 1; 30: a reading every 30 s of the 15-minute "
                   "session, as client/fleet.py sends; 180: one every 5 s, the most the service takes)")
    p.add_argument("--ingest-batches-per-connection", type=int, default=1,
                   help="ingest: reconnect after this many batches (default 1: a game posts its "
                   "session's report at the end of a session, over a connection of its own). Eight "
                   "keep-alive connections held for the whole run land where uvicorn's workers "
                   "happened to accept them: seen 8 of 8 on one worker, which then did all the work "
                   "on one core, 10-11k reports/s against 15-16k for a 4/4 split in the same server")
    p.add_argument("--backends", default="sqlite,postgresql")
    p.add_argument("--ingest-only", action="store_true", help="skip the GETs (their verdicts too)")
    args = p.parse_args(argv)
    backends = [b.strip() for b in args.backends.split(",") if b.strip()]
    if not set(backends) <= {"sqlite", "postgresql"}:
        p.error("--backends: sqlite and/or postgresql")

    figs = each_backend(backends, run_backend, args, "fidelity-bench-")
    return 0 if print_report(figs, args) else 1


def each_backend(backends: list[str], run: Any, args: argparse.Namespace, prefix: str) -> list[Any]:
    """`run(backend, url, args, pool, tmp)` on a fresh database of each backend (SQLite in a temporary
    folder, PostgreSQL a database of its own, dropped after), with one spawned worker process."""
    # a SIGTERM runs the cleanup below too (servers stopped, the PostgreSQL database dropped)
    signal.signal(signal.SIGTERM, lambda *_: sys.exit(143))
    figs: list[Any] = []
    ctx = multiprocessing.get_context("spawn")
    with tempfile.TemporaryDirectory(prefix=prefix) as tmpdir, ctx.Pool(1) as pool:
        tmp = Path(tmpdir)
        for backend in backends:
            if backend == "sqlite":
                figs.append(run(backend, f"sqlite:///{tmp / 'bench.sqlite3'}", args, pool, tmp))
                continue
            from service.testing import create_pg_database, drop_pg_database

            name, url = create_pg_database("fidelity_bench")
            try:
                figs.append(run(backend, url, args, pool, tmp))
            finally:
                drop_pg_database(name)
                print(f"[{backend}] dropped database {name}", flush=True)
    return figs


if __name__ == "__main__":
    import sys

    sys.path.insert(0, str(ROOT))
    sys.exit(results.run(main, __file__))  # the same run, and its figures as JSON with --json PATH
