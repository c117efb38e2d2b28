"""CPU per batch of the ingest path, in process (no HTTP server, no client): where a batch's time
goes, phase by phase, on a fresh PostgreSQL database (or SQLite with `--backend sqlite`).

Wall figures of a loaded 2-core machine are noise; the process's own CPU time (time.process_time)
is not moved by other work, so each phase is timed by it over the same prepared batches:

  request   the whole ASGI app on one POST (middleware, body parse, endpoint, response), called
            directly with the body bytes: what a worker spends besides uvicorn's HTTP parsing
  parse     the body's bytes to the endpoint's payload as FastAPI does it (json.loads, validate)
  parse 1   the same in one pass, as the route does it (service.json_body: a batch validated as one)
  endpoint  `routers.analytics.ingest_batch` on an already parsed payload (checks, rollups, SQL)
  hash      `ingest.content_hash` of every report of a batch

Each figure is the least of a few rounds' means. The database server's own CPU is not in
these figures (another process). `--profile N` prints the top N functions of a cProfile of the endpoint phase.

    .venv/bin/python bench/ingest_cpu.py [--batches 60] [--backend postgresql] [--profile 25]
"""

from __future__ import annotations

import argparse
import asyncio
import cProfile
import json
import math
import pstats
import sys
import tempfile
import time
import uuid
from pathlib import Path
from typing import Any

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
sys.path.append(str(ROOT / "bench"))  # after the packages: bench/governors.py is not governors

from service_load import API_KEY, _cpu_s, report_body  # noqa: E402  (the bench's own reports)

from bench.results import figure  # noqa: E402

PATH = "/v1/analytics/sessions"


async def _asgi_post(app: Any, body: bytes) -> tuple[int, bytes]:
    """One POST through the whole ASGI app."""
    scope = {"type": "http", "asgi": {"version": "3.0"}, "http_version": "1.1", "method": "POST",
             "scheme": "http", "path": PATH, "raw_path": PATH.encode(), "query_string": b"",
             "root_path": "", "client": ("127.0.0.1", 5000), "server": ("127.0.0.1", 8000),
             "headers": [(b"host", b"127.0.0.1"), (b"content-type", b"application/json"),
                         (b"content-length", str(len(body)).encode()), (b"x-api-key", API_KEY.encode())]}
    sent = False
    out: dict[str, Any] = {"body": b""}

    async def receive() -> dict[str, Any]:
        nonlocal sent
        if not sent:
            sent = True
            return {"type": "http.request", "body": body, "more_body": False}
        await asyncio.sleep(3600)
        return {"type": "http.disconnect"}

    async def send(msg: dict[str, Any]) -> None:
        if msg["type"] == "http.response.start":
            out["status"] = msg["status"]
        elif msg["type"] == "http.response.body":
            out["body"] += msg.get("body", b"")

    await app(scope, receive, send)
    return int(out["status"]), out["body"]


def phases(analytics: Any) -> dict[str, float]:
    """Wrap what the endpoint calls (as `analytics` names it) in CPU timers: seconds each, in total."""
    from service import rollups, store
    from service.rollouts import lifecycle
    from service.store import rollouts as rstore

    spent: dict[str, float] = {}

    def timed(owner: Any, name: str, label: str) -> None:
        fn = getattr(owner, name)

        def wrapper(*a: Any, **k: Any) -> Any:
            t0 = time.thread_time()  # this thread's: not a background reload's
            try:
                return fn(*a, **k)
            finally:
                spent[label] = spent.get(label, 0.0) + time.thread_time() - t0

        setattr(owner, name, wrapper)

    timed(analytics, "check", "check (plausibility, rows, content_hash)")
    timed(store, "insert", "store.insert (keys + rows statement)")
    timed(store, "add_install_sums", "rollups: install sums upsert")
    timed(rollups, "_daily", "rollups: daily upsert")
    timed(store, "add_votes", "rollups: votes upsert")
    timed(rollups, "accumulate", "rollups: accumulate")
    timed(lifecycle, "record_sessions", "rollout evidence")
    timed(rstore, "running_later", "rollout check")
    timed(store, "bound_waits", "lock bound")
    return spent


def _database_cpu(url: str) -> dict[int, float]:
    """CPU seconds so far of each PostgreSQL backend connected to `url`'s database (this machine's
    /proc); {} on SQLite."""
    if not url.startswith("postgresql"):
        return {}
    import psycopg

    with psycopg.connect(url.replace("postgresql+psycopg", "postgresql"), autocommit=True) as c:
        pids = [r[0] for r in c.execute("SELECT pid FROM pg_stat_activity WHERE datname = "
                                        "current_database() AND pid <> pg_backend_pid()")]
    return {p: _cpu_s(p) for p in pids}


def _bodies(served: dict[str, Any], batches: int, size: int, tag: str, thermal: int = 1) -> list[bytes]:
    run = uuid.uuid4().hex[:8]
    return [json.dumps({"sessions": [report_body(f"c-{tag}-{run}-{n}-{i}", n * size + i, served, thermal)
                                     for i in range(size)]}).encode() for n in range(batches)]


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0] if __doc__ else None)
    p.add_argument("--batches", type=int, default=103, help="batches per phase")
    p.add_argument("--rounds", type=int, default=5, help="the figure is the least of this many rounds")
    p.add_argument("--batch", type=int, default=100)
    p.add_argument("--thermal", type=int, default=1, help="thermal samples per report (bench/service_load.py's "
                   "--ingest-thermal)")
    p.add_argument("--backend", choices=("postgresql", "sqlite"), default="postgresql")
    p.add_argument("--profile", type=int, default=0, help="print the top N of a cProfile of the endpoint")
    p.add_argument("--phases", action="store_true", help="the endpoint's CPU by callee")
    p.add_argument("--sort", default="tottime", help="the profile.s order (pstats: tottime, cumulative)")
    p.add_argument("--callees", default="", help="with --profile: what the functions matching this call")
    p.add_argument("--profile-request", type=int, default=0,
                   help="print the top N of a cProfile of the request phase's event loop thread")
    args = p.parse_args(argv)

    import os

    from service.testing import create_pg_database, drop_pg_database

    tmp = Path(tempfile.mkdtemp(prefix="ingest-cpu-"))
    if args.backend == "postgresql":
        name, url = create_pg_database("fidelity_ingest_cpu")
    else:
        name, url = "", f"sqlite:///{tmp / 'svc.db'}"
    os.environ.update({"FIDELITY_DATABASE_URL": url, "FIDELITY_API_KEYS": API_KEY,
                       "FIDELITY_RECOMPUTE_INTERVAL_S": "0", "FIDELITY_MAINTENANCE_INTERVAL_S": "0",
                       "FIDELITY_RATE_SOURCE_PER_S": "0", "FIDELITY_RATE_INSTALL_BURST": "1000000",
                       "FIDELITY_RATE_KEY_BURST": "100000000", "FIDELITY_RATE_KEY_PER_S": "100000000",
                       "FIDELITY_RATE_INSTALL_PER_H": "100000000"})
    try:
        from fastapi.testclient import TestClient

        from service.app import create_app
        from service.config import ServiceSettings
        from service.db import upgrade
        from service.ingest import content_hash
        from service.routers import analytics
        from service.schemas import IngestBody

        upgrade(url)
        import subprocess

        from service.testing import FIDELITY

        subprocess.run([FIDELITY, "settings", "seed", "--database-url", url], check=True,
                       stdout=subprocess.DEVNULL)
        app = create_app(ServiceSettings())
        state = app.state.service
        with TestClient(app) as client:  # runs the lifespan (partitions), then stays out of the way
            served = client.get("/v1/settings", params={"gpu": "Adreno (TM) 530", "device_model": "x"}).json()
            from pydantic import TypeAdapter

            adapter: TypeAdapter[Any] = TypeAdapter(IngestBody)
            figs: dict[str, float] = {}

            def rounds(items: list[Any]) -> list[list[Any]]:
                """`args.rounds` slices of `items` after the first 3 (they warm caches)."""
                rest = items[3:]
                n = max(1, len(rest) // args.rounds)
                return [rest[r:r + n] for r in range(0, len(rest) - n + 1, n)]

            def per_batch(name: str, fn: Any, items: list[Any]) -> None:
                """The least CPU per batch of `args.rounds` rounds (a collection, another
                thread's work land in some of them)."""
                for it in items[:3]:
                    fn(it)
                best = math.inf
                for part in rounds(items):
                    t0 = time.process_time()
                    for it in part:
                        fn(it)
                    best = min(best, (time.process_time() - t0) / len(part) * 1000.0)
                figs[name] = best

            async def post(body: bytes) -> None:
                status, out = await _asgi_post(app, body)
                if status != 200 or json.loads(out)["accepted"] != args.batch:
                    raise SystemExit(f"request: {status} {out[:300]!r}")

            async def requests(bodies: list[bytes], prof: cProfile.Profile | None) -> None:
                # one task of one loop throughout, as under uvicorn: anyio's thread pool belongs
                # to the loop's first task (a loop per request started a thread per request)
                for b in bodies[:3]:
                    await post(b)
                best = math.inf
                if prof is not None:
                    prof.enable()
                for part in rounds(bodies):
                    t0 = time.process_time()
                    for b in part:
                        await post(b)
                    best = min(best, (time.process_time() - t0) / len(part) * 1000.0)
                if prof is None:
                    figs["request"] = best
                else:
                    prof.disable()

            asyncio.run(requests(_bodies(served, args.batches, args.batch, "r", args.thermal), None))
            if args.profile_request:  # the event loop's thread only (the endpoint runs in another)
                prof = cProfile.Profile(time.process_time)  # CPU, not the waits on the server
                asyncio.run(requests(_bodies(served, 43, args.batch, "q", args.thermal), prof))
                pstats.Stats(prof).sort_stats("tottime").print_stats(args.profile_request)
            parse_in = _bodies(served, args.batches, args.batch, "p", args.thermal)
            per_batch("parse", lambda b: adapter.validate_python(json.loads(b)), parse_in)
            per_batch("parse 1", analytics.router.route_class.parse, parse_in)
            payloads = [adapter.validate_python(json.loads(b))
                        for b in _bodies(served, args.batches, args.batch, "e", args.thermal)]
            per_batch("hash", lambda pl: [content_hash(r) for r in pl.sessions], payloads)

            work = getattr(analytics, "ingest_batch", None) or analytics.ingest  # (before: sync `ingest`)

            def endpoint(pl: Any) -> None:
                out = work(state, API_KEY, pl)
                if getattr(out, "accepted", None) != args.batch:
                    raise SystemExit(f"endpoint: {out!r}")

            db0 = _database_cpu(url)
            per_batch("endpoint", endpoint, payloads)
            if db0:  # PostgreSQL: its backends' CPU over the same batches (their mean, not a least)
                db1 = _database_cpu(url)
                figs["endpoint: database backends (mean)"] = 1000.0 * sum(
                    v - db0.get(pid, 0.0) for pid, v in db1.items()) / len(payloads)
            if args.phases:  # the endpoint's callees, each wrapped in a CPU timer
                spent = phases(analytics)
                for pl in [adapter.validate_python(json.loads(b))
                           for b in _bodies(served, args.batches, args.batch, "g", args.thermal)]:
                    endpoint(pl)
                for k, v in spent.items():
                    figs[f"  {k}"] = v / args.batches * 1000.0
            if args.profile:
                prof = cProfile.Profile(time.process_time)  # CPU, not the waits on the server
                more = [adapter.validate_python(json.loads(b))
                        for b in _bodies(served, args.batches, args.batch, "f", args.thermal)]
                prof.enable()
                for pl in more:
                    endpoint(pl)
                prof.disable()
                st = pstats.Stats(prof).sort_stats(args.sort)
                st.print_stats(args.profile)
                if args.callees:
                    st.print_callees(args.callees)
        print(f"ingest CPU per batch of {args.batch} ({args.thermal} thermal samples a report; {args.backend}, "
              f"the least of {args.rounds} rounds of "
              f"{(args.batches - 3) // args.rounds} batches, this process's CPU; the database's apart):")
        for k, v in figs.items():
            print(f"  {k:44s} {v:7.2f} ms")
            figure(f"{args.backend}: {k}, CPU per batch of {args.batch}", v, "ms")
        state.engine.dispose()
    finally:
        if name:
            drop_pg_database(name)
    return 0


if __name__ == "__main__":
    from bench import results  # the same run, and its figures as JSON with --json PATH

    sys.exit(results.run(main, __file__, takes_argv=True))
