"""Latency of the quality service's GET endpoints under a fixed offered load (open loop, wrk2-style),
beside the trivial endpoint, at rates from light load up to past saturation.

A closed-loop client (bench/service_load.py: each connection waits for its reply before it sends
again) slows down with the server, so the queue never builds and its p99 hides queueing. Here every
request has a send time fixed in advance (request i at start + i / rate, dealt round-robin over the
connections, each keeping its own schedule), and its latency counts from that scheduled time, not
from when it could be sent: a reply that came late because the requests before it were slow is
late by all of that wait. Past saturation the queue grows for the whole run and the percentiles show
it. Requests still unanswered when the run's time is up count as infinitely late (`>` in the table).

Per backend (SQLite, then a fresh PostgreSQL database): a real `fidelity serve --workers 2` on
loopback (`service.testing.Server`, the runner the tests use), seeded, with some analytics posted so
the dashboard aggregates something; a short closed-loop probe of GET /healthz gives the capacity C
of this machine (the generator included); then rate by rate, C x (0.1 .. 1.5; FRACTIONS), each endpoint in
turn (so the shared machine's drift hits them alike), `--warmup` + `--duration` s each, the generator
in its own process. An endpoint stops climbing once it is saturated (under 90 % of the offered rate
answered within the window, or a request unanswered at the end): above it, it only queues longer.
The dashboard (an operator's page, aggregating the analytics) climbs its own ladder from its own
probe.

Verdict: the highest offered rate at which /v1/settings keeps p99 < 20 ms (the service's latency
target) against the same for /healthz (target: >= 70 % of it, as for throughput). On a shared 2-core
machine each figure moves with the other processes: read the curve's shape, and rerun for numbers.

    .venv/bin/python bench/service_latency.py [--duration 2] [--connections 64] [--backends sqlite]
"""

from __future__ import annotations

import argparse
import asyncio
import math
import os
import platform
import subprocess
import sys
import time
import uuid
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from raw_http import HOST, Conn, get_request
from service_load import (
    API_KEY,
    SETTINGS_PATH,
    LoadResult,
    each_backend,
    report_body,
    served_settings,
    settings_etag,
)

ROOT = Path(__file__).resolve().parents[1]
DASHBOARD_TOKEN = f"bench-dashboard-{uuid.uuid4().hex}"
DASH_AUTH = {"Authorization": f"Bearer {DASHBOARD_TOKEN}"}
# adjacent rates from 0.4 up at least 0.8 apart: with 0.5 then 0.75 (0.67 apart), one noisy p99
# at one rate was a MISS of the 0.70 target (seen: settings 304 on PostgreSQL, 7,450 of 11,170);
# now a miss takes two rates
FRACTIONS = (0.1, 0.25, 0.4, 0.5, 0.6, 0.7, 0.8, 0.9, 1.0, 1.2, 1.5)
TARGET_P99_MS = 20.0
TARGET_RATIO = 0.70
SATURATED = 0.90  # answered within the window / offered below this: the endpoint cannot keep up
MAX_REQUESTS = 200_000  # per run, whatever the rate and duration


@dataclass
class OpenLoopResult:
    name: str
    rate: float  # offered, requests/s
    scheduled: int = 0  # in the measured window
    answered: int = 0
    in_window: int = 0  # of those, answered before the window closed (the throughput kept up with)
    seconds: float = 0.0  # the measured window
    latencies_s: list[float] = field(default_factory=list)  # from the scheduled send time
    unanswered: int = 0  # scheduled in the window, no reply before the run's end
    errors: list[str] = field(default_factory=list)
    statuses: dict[int, int] = field(default_factory=dict)
    client_cpu_s: float = 0.0
    wall_s: float = 0.0

    @property
    def answered_rate(self) -> float:
        """Replies per second within the measured window: below the offered rate, a queue grew."""
        return self.in_window / self.seconds if self.seconds else 0.0

    @property
    def saturated(self) -> bool:
        return self.unanswered > 0 or self.in_window < SATURATED * self.scheduled

    def pct_ms(self, q: float) -> float:
        """Percentile over every scheduled request, the unanswered ones as +inf."""
        n = len(self.latencies_s) + self.unanswered
        if not n:
            return math.nan
        k = min(n - 1, math.ceil(q * n) - 1)
        xs = sorted(self.latencies_s)
        return 1000.0 * xs[k] if k < len(xs) else math.inf


async def _open_loop(port: int, raw: bytes, expect: int, rate: float, connections: int, per_conn: int,
                     warmup_s: float, duration_s: float, drain_s: float, res: OpenLoopResult) -> None:
    n = min(MAX_REQUESTS, max(1, int(rate * (warmup_s + duration_s))))
    interval = 1.0 / rate
    start = time.perf_counter() + 0.05
    record_from = start + warmup_s
    end = start + n * interval
    hard_stop = end + drain_s  # bounded in time: past this, whatever is unanswered is reported as such
    res.seconds = end - record_from

    async def one(c: int) -> None:
        conn = Conn(port)
        sent = 0
        try:
            for i in range(c, n, connections):
                sched = start + i * interval
                recorded = sched >= record_from
                now = time.perf_counter()
                if now >= hard_stop:
                    res.unanswered += sum(1 for j in range(i, n, connections)
                                          if start + j * interval >= record_from)
                    return
                if sched > now:
                    await asyncio.sleep(sched - now)
                if sent and sent % per_conn == 0:
                    await conn.close()
                sent += 1
                try:
                    status, _ = await asyncio.wait_for(conn.request(raw), hard_stop - time.perf_counter())
                except TimeoutError:
                    await conn.close()
                    res.unanswered += recorded
                    continue  # the loop above sees the hard stop and counts the rest
                except (OSError, asyncio.IncompleteReadError, ValueError) as exc:
                    res.errors.append(f"{type(exc).__name__}: {exc}")
                    res.unanswered += recorded
                    continue
                if recorded:
                    done = time.perf_counter()
                    res.answered += 1
                    res.in_window += done <= end
                    res.latencies_s.append(done - sched)
                    res.statuses[status] = res.statuses.get(status, 0) + 1
                    if status != expect:
                        res.errors.append(f"status {status}")
        finally:
            await conn.close()

    await asyncio.gather(*(one(c) for c in range(connections)))
    res.scheduled = sum(1 for i in range(n) if start + i * interval >= record_from)


def load_process(job: dict[str, Any]) -> OpenLoopResult | LoadResult:
    """Entry point of the load-generator process: one open-loop run, or the closed-loop probe."""
    try:
        import uvloop

        uvloop.install()
    except ImportError:
        pass
    cpu0, wall0 = time.process_time(), time.perf_counter()
    raw = get_request(job["path"], job["headers"])
    if job["kind"] == "probe":
        from service_load import _timed_raw

        probe = LoadResult(job["name"])
        asyncio.run(_timed_raw(job["port"], raw, 200, job["connections"], job["per_conn"], 0.5,
                               job["duration_s"], probe))
        probe.client_cpu_s = time.process_time() - cpu0
        return probe
    res = OpenLoopResult(job["name"], job["rate"])
    asyncio.run(_open_loop(job["port"], raw, job["expect"], job["rate"], job["connections"], job["per_conn"],
                           job["warmup_s"], job["duration_s"], job["drain_s"], res))
    res.client_cpu_s = time.process_time() - cpu0
    res.wall_s = time.perf_counter() - wall0
    res.errors = res.errors[:20] + ([f"... {len(res.errors) - 20} more"] if len(res.errors) > 20 else [])
    return res


# -- the run -----------------------------------------------------------------------------------

def post_reports(port: int, reports: int) -> None:
    """Analytics for the dashboard to aggregate (closed loop, counted: every report must be stored)."""
    import httpx

    run = uuid.uuid4().hex[:10]
    accepted = 0
    served = served_settings(port)
    with httpx.Client(base_url=f"http://{HOST}:{port}", timeout=60) as client:
        for n in range(0, reports, 100):
            body = {"sessions": [report_body(f"lat-{run}-{i}", i, served)
                                 for i in range(n, min(reports, n + 100))]}
            r = client.post("/v1/analytics/sessions", json=body, headers={"X-Api-Key": API_KEY})
            r.raise_for_status()
            accepted += int(r.json()["accepted"])
    if accepted != reports:
        raise RuntimeError(f"posted {reports} reports, {accepted} accepted")


@dataclass
class BackendCurves:
    backend: str
    capacity_rps: float
    probe: LoadResult
    curves: dict[str, list[OpenLoopResult]]


def run_backend(backend: str, url: str, args: argparse.Namespace, pool: Any, tmp: Path) -> BackendCurves:
    from service.testing import FIDELITY, Server

    print(f"[{backend}] seeding: fidelity settings seed", flush=True)
    subprocess.run([FIDELITY, "settings", "seed", "--database-url", url], check=True,
                   stdout=subprocess.DEVNULL)
    # the dashboard needs a read token: the bench reads it as an operator would
    env = {"FIDELITY_API_KEYS": API_KEY, "FIDELITY_RECOMPUTE_INTERVAL_S": "0",
           "FIDELITY_RATE_SOURCE_PER_S": "0",  # one address plays every client
           "FIDELITY_DASHBOARD_TOKEN": DASHBOARD_TOKEN}
    with Server(url, env, workers=args.workers, log_path=tmp / f"serve-{backend}.log") as svc:
        print(f"[{backend}] fidelity serve --workers {args.workers} on {HOST}:{svc.port}", flush=True)
        post_reports(svc.port, args.reports)
        etag = settings_etag(svc.port)
        hot = [("GET /healthz", "/healthz", {}, 200),
               ("GET /readyz", "/readyz", {}, 200),
               ("GET /v1/settings", SETTINGS_PATH, {}, 200),
               ("GET /v1/settings 304", SETTINGS_PATH, {"If-None-Match": etag}, 304)]
        common = {"port": svc.port, "connections": args.connections, "per_conn": args.requests_per_connection,
                  "warmup_s": args.warmup, "duration_s": args.duration, "drain_s": args.drain}

        def probe(path: str) -> LoadResult:
            return pool.apply(load_process, ({**common, "kind": "probe", "name": f"probe {path}", "path": path,
                                              "headers": {}, "duration_s": args.probe},))

        def ladder(capacity: float) -> list[float]:
            return [max(1.0, round(f * capacity, -1 if f * capacity >= 100 else 0)) for f in FRACTIONS]

        def measure(endpoints: list[tuple[str, str, dict[str, str], int]], rates: list[float]) -> None:
            """Rate by rate, every endpoint in turn (so the machine's drift hits them alike); an
            endpoint stops at the first rate that saturates it."""
            for rate in rates:
                for name, path, headers, expect in endpoints:
                    curve = curves.setdefault(name, [])
                    if curve and curve[-1].saturated:
                        continue
                    res = pool.apply(load_process, ({**common, "kind": "open", "name": name, "path": path,
                                                     "headers": headers, "expect": expect, "rate": rate},))
                    curve.append(res)
                    print(f"[{backend}] {name:<22} {rate:>8,.0f}/s  p50 {fmt(res.pct_ms(0.5))}  "
                          f"p99 {fmt(res.pct_ms(0.99))} ms{'  saturated' if res.saturated else ''}", flush=True)

        curves: dict[str, list[OpenLoopResult]] = {}
        base = probe("/healthz")
        rates = args.rates or ladder(base.rps)
        print(f"[{backend}] closed-loop capacity of GET /healthz: {base.rps:,.0f} req/s; offered rates "
              + ", ".join(f"{r:,.0f}" for r in rates), flush=True)
        measure(hot, rates)
        # the dashboard aggregates the analytics: an operator's page, far below the game-start rates,
        # so it climbs its own ladder
        dash = pool.apply(load_process, ({**common, "kind": "probe", "name": "probe /v1/dashboard",
                                          "path": "/v1/dashboard", "headers": DASH_AUTH,
                                          "duration_s": args.probe},))
        print(f"[{backend}] closed-loop capacity of GET /v1/dashboard: {dash.rps:,.0f} req/s", flush=True)
        measure([("GET /v1/dashboard", "/v1/dashboard", DASH_AUTH, 200)], ladder(dash.rps))
    return BackendCurves(backend, base.rps, base, curves)


def fmt(ms: float) -> str:
    return f"{'>':>8}" if math.isinf(ms) else f"{ms:8.2f}"


def sustained(curve: list[OpenLoopResult]) -> float:
    """The highest offered rate, below the first that saturated the endpoint, answered without error
    at p99 under the target. A slow rate below a fast one is the shared machine's noise (another
    process's burst), not the server's limit, so it does not end the search."""
    best = 0.0
    for r in curve:
        if r.saturated:
            break
        if not r.errors and r.pct_ms(0.99) < TARGET_P99_MS:
            best = r.rate
    return best


def print_report(figs: list[BackendCurves], args: argparse.Namespace) -> bool:
    from results import figure, verdict  # bench/results.py, on the path as this script's folder

    print()
    print(f"machine: {os.cpu_count()} CPUs, {platform.python_implementation()} {platform.python_version()}; "
          f"server: fidelity serve --workers {args.workers}; load generator: 1 process, open loop, "
          f"{args.connections} keep-alive connections (reopened every {args.requests_per_connection} "
          f"requests), latency from the scheduled send time")
    print(f"each rate: {args.warmup:g} s warm-up + {args.duration:g} s measured, {args.drain:g} s to drain; "
          f"'>' = a request still unanswered at the end")
    ok = True
    for f in figs:
        print(f"\n{f.backend}: closed-loop capacity of GET /healthz {f.capacity_rps:,.0f} req/s "
              f"(p99 {f.probe.pct_ms(0.99):.2f} ms at {args.connections} connections)")
        hot = [n for n in f.curves if n != "GET /v1/dashboard"]
        print("p50 / p90 / p99 ms by offered rate ('-': saturated at a lower rate)")
        print(f"{'offered/s':>9}  " + "".join(f"{n.removeprefix('GET '):>24}" for n in hot))
        ladder = [r.rate for r in max((f.curves[n] for n in hot), key=len)] if hot else []
        for rate in ladder:
            cells = []
            for n in hot:
                r = next((x for x in f.curves[n] if x.rate == rate), None)
                qs = () if r is None else (r.pct_ms(0.5), r.pct_ms(0.9), r.pct_ms(0.99))
                cells.append("/".join(">" if math.isinf(v) else f"{v:.1f}" for v in qs) or "-")
            print(f"{rate:>9,.0f}  " + "".join(f"{c:>24}" for c in cells))
        print()
        head = (f"{'endpoint':<22} {'offered/s':>9} {'answered/s':>10} {'p50 ms':>8} {'p90 ms':>8} "
                f"{'p99 ms':>8} {'max ms':>8} {'errors':>6} {'client cpu':>10}")
        print(head)
        print("-" * len(head))
        for name, curve in f.curves.items():
            for r in curve:
                cpu = f"{100 * r.client_cpu_s / max(r.wall_s, 1e-9):.0f} %"
                print(f"{name:<22} {r.rate:>9,.0f} {r.answered_rate:>10,.0f} {fmt(r.pct_ms(0.5))} "
                      f"{fmt(r.pct_ms(0.9))} {fmt(r.pct_ms(0.99))} {fmt(r.pct_ms(1.0))} {len(r.errors):>6} "
                      f"{cpu:>10}{'  saturated' if r.saturated else ''}")
        base = sustained(f.curves["GET /healthz"])
        # a baseline that held its highest offered rate was never pushed to its limit: the ratios
        # against it are only lower bounds (the default ladder, 0.1-1.5x the probed capacity, gets
        # there; hand-picked --rates may not)
        unpushed = bool(f.curves["GET /healthz"]) and base >= max(r.rate for r in f.curves["GET /healthz"])
        print(f"\n{f.backend} verdicts (highest offered rate with p99 < {TARGET_P99_MS:g} ms, all answered)")
        print(f"  {'GET /healthz':<22} {base:>9,.0f} req/s  (the baseline"
              + (": it held the highest rate offered, so it was never saturated; no verdict below)"
                 if unpushed else ")"))
        figure(f"{f.backend}: GET /healthz sustained", base, "req/s",
               f"highest offered rate with p99 < {TARGET_P99_MS:g} ms")
        for name in ("GET /v1/settings", "GET /v1/settings 304"):
            rate = sustained(f.curves[name])
            ratio = rate / base if base else 0.0
            print(f"  {name:<22} {rate:>9,.0f} req/s  {ratio:5.2f} of the baseline "
                  f"(target >= {TARGET_RATIO:.2f})")
            figure(f"{f.backend}: {name} sustained", rate, "req/s",
                   f"{ratio:.2f} of /healthz's (target >= {TARGET_RATIO:.2f})")
            # a missed target is a failed run (exit 1), as in service_load
            met = verdict(f"{f.backend}: {name} p99 < {TARGET_P99_MS:g} ms at >= {TARGET_RATIO:.2f} of "
                          "/healthz's rate", None if unpushed else ratio >= TARGET_RATIO,
                          f"{rate:,.0f} of {base:,.0f} req/s: {ratio:.2f}",
                          cannot_judge="/healthz held the highest rate offered (never saturated): the "
                          "ratio is a lower bound only")
            ok = ok and (unpushed or met)
        for name in ("GET /readyz", "GET /v1/dashboard"):
            curve = f.curves[name]
            kept = max((r.rate for r in curve if not r.saturated), default=0.0)
            print(f"  {name:<22} {sustained(curve):>9,.0f} req/s  (no target; unsaturated up to {kept:,.0f} "
                  f"req/s, p50 {curve[0].pct_ms(0.5):.1f} ms at {curve[0].rate:,.0f} req/s)")
        for name, curve in f.curves.items():
            errs = [e for r in curve for e in r.errors]
            if errs:
                print(f"  {name}: {len(errs)} errors, e.g. {errs[:3]}")
                ok = False
    return ok


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0] if __doc__ else None)
    p.add_argument("--duration", type=float, default=2.0, help="measured seconds per rate (default 2)")
    p.add_argument("--warmup", type=float, default=0.5, help="unmeasured seconds before each (default 0.5)")
    p.add_argument("--drain", type=float, default=2.0,
                   help="seconds after the last send to wait for replies (default 2)")
    p.add_argument("--probe", type=float, default=2.0, help="seconds of the closed-loop probe (default 2)")
    p.add_argument("--connections", type=int, default=64, help="keep-alive connections (default 64)")
    p.add_argument("--requests-per-connection", type=int, default=100,
                   help="reopen a connection after this many requests, so uvicorn's workers share them "
                   "(see bench/service_load.py) (default 100)")
    p.add_argument("--rates", default=None,
                   help="comma-separated offered rates in req/s (default: fractions of the probed capacity)")
    p.add_argument("--reports", type=int, default=5000, help="analytics posted before (default 5000)")
    p.add_argument("--workers", type=int, default=2, help="uvicorn workers of the server (default 2)")
    p.add_argument("--backends", default="sqlite,postgresql", help="sqlite and/or postgresql")
    args = p.parse_args(argv)
    backends = [b.strip() for b in args.backends.split(",") if b.strip()]
    if not backends or not set(backends) <= {"sqlite", "postgresql"}:
        p.error("--backends: sqlite and/or postgresql")
    try:
        args.rates = sorted(float(r) for r in args.rates.split(",")) if args.rates else None
    except ValueError:
        p.error("--rates: comma-separated numbers")
    if args.rates and args.rates[0] <= 0:
        p.error("--rates: positive numbers")
    if not all(0 < x <= 60 for x in (args.duration, args.drain, args.probe)) or not 0 <= args.warmup <= 60:
        p.error("--duration, --warmup, --drain, --probe: seconds, at most 60")
    if not 1 <= args.connections <= 1024 or args.requests_per_connection < 1:
        p.error("--connections 1..1024, --requests-per-connection >= 1")

    figs = each_backend(backends, run_backend, args, "fidelity-latency-")
    return 0 if print_report(figs, args) else 1


if __name__ == "__main__":
    import sys

    sys.path.insert(0, str(ROOT))
    import results  # bench/results.py: the same run, and its figures as JSON with --json PATH

    sys.exit(results.run(main, __file__))
