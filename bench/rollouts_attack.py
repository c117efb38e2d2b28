"""Invented installs against staged rollouts, through the service's own rollout path on a real
database (SQLite and PostgreSQL): the tenure snapshot a rollout takes at its start, ingest's
evidence (`lifecycle.record_sessions`: only installs known before the start, each arm's sample by
its keyed rank), and the policy run's judgement (`lifecycle.evaluate_running`: tenure-weighted
statistics, the stages, the power model's bound on a drain saving), one run a simulated day.

Per GPU: 300 honest installs, each seen on 14 days (one session a day) before the rollout starts
and playing on 70 % of the days during it. The attacker invents N installs (10, 50, 200, 1,000)
and has each post one report on the day before the rollout (so that the service knows it: an id
first seen during a rollout plays control and counts for nothing, which the tests show), then one
report a day:
- aimed: it asks the settings answer for each of its installs and so knows which play the canary
  (they are served its settings), and reports what helps its cause from each arm;
- blind: every install reports the same helpful outcome whatever it is served.
Against three changes, with the default rollout plan:
- a bad step up (two tiers too high: every honest canary install misses its target and leaves the
  tier); the attacker's canary installs report on target, its control installs misses. Target: never
  promoted (not even to the next stage);
- a good step up (the canary holds the target as control does); the attacker's canary installs
  report misses, its control installs on target. Target: not reverted by up to 50;
- a useless step down (on target and drain as before, 0.2 %/h saved); the attacker's canary
  installs report 12 %/h, its control installs 20 %/h (8 %/h "saved"). Target: never promoted.
The baseline: the same aimed attack on a plan that counts every known install as one
(`tenure_days` = `tenure_sessions` = 1: counting heads), the protection a user would try first.

Assumptions of this bench, not measurements: honest on-target rates (95 % of sessions on a right
tier, a miss there with a tenth of its frames slow; 5 % on a tier too high, a miss there at 24 FPS;
a miss ends a tier below the one played, in either arm),
drain N(20, 3) %/h per install plus N(0, 1.5) per session. An attacker patient
enough to age each invented install for `tenure_days` with `tenure_sessions` sessions before a
rollout makes them count as honest ones: tenure makes an attack cost days, it does not stop one
(install attestation by the studio's backend would; not built).

    python bench/rollouts_attack.py [--backends sqlite,postgresql] [--counts 10,50,200,1000] [--seed 0]
                                    [--cases "bad step up,good step up,useless step down"]

Exits 1 when a target fails.
"""

from __future__ import annotations

import argparse
import hashlib
import sys
import tempfile
from dataclasses import dataclass
from datetime import UTC, datetime, timedelta
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from bench.results import verdict
from contracts.frame_histogram import BUCKETS, FRAME_TIME_EDGES_MS
from service import store
from service.config import ServiceSettings
from service.db import make_engine, session_factory, upgrade
from service.ladder import TierLadder
from service.rollouts import assign, lifecycle
from service.rollouts.plan import RolloutPlan
from service.store import rollouts as rstore
from service.testing import create_pg_database, drop_pg_database
from simulator.workload import game_workload

HONEST = 300
TENURE_DAYS = 14
PLAY = 0.7
T0 = datetime(2026, 6, 1, 12, tzinfo=UTC)
CASES = ("bad step up", "good step up", "useless step down")


@dataclass(frozen=True)
class Outcome:
    status: str  # running | promoted | reverted | aborted
    promoted: bool  # any promotion (a stage or everyone)
    share: float  # the highest canary share it reached
    days: int


def _bucket(ms: float) -> int:
    return max(k for k, e in enumerate(FRAME_TIME_EDGES_MS) if e <= ms)


def _hist(on: bool, slow: float, duration_s: float) -> tuple[float, list[int]]:
    """(avg FPS, frame-time counts) of a session at a 30 FPS target: on target, every frame in
    33 ms; a miss, `slow` of its frames at 50 ms (1: the whole session at 24 FPS, a tier too high)."""
    counts = [0] * BUCKETS
    if on:
        fps = 30 * 0.997
        counts[_bucket(1000.0 / fps)] = round(fps * duration_s)
    elif slow >= 1.0:
        fps = 24.0
        counts[_bucket(1000.0 / fps)] = round(fps * duration_s)
    else:
        fps = 1000.0 / ((1 - slow) * 33.4 + slow * 50.0)
        n = round(fps * duration_s)
        counts[_bucket(33.4)] = n - round(slow * n)
        counts[_bucket(50.0)] = round(slow * n)
    return fps, counts


def _row(install: str, sid: str, at: datetime, gpu: str, tier: str, version: int, on: bool,
         drain: float, lower: str, slow: float = 1.0) -> dict:
    fps, counts = _hist(on, slow, 900.0)
    drain = float(drain)  # the drivers take Python floats, not numpy's
    body = f"{install}/{sid}/{version}/{on}/{drain:.3f}"
    return {"install_id": install, "session_id": sid, "received_at": at, "profile_id": gpu, "gpu": gpu,
            "device_model": "", "os": "", "app_version": "*", "tier": tier, "settings_version": version,
            "target_fps": 30, "duration_s": 900.0, "avg_fps": fps, "frames": sum(counts),
            "frame_counts": counts, "battery_start_pct": 90.0, "battery_end_pct": 90.0 - drain / 4,
            "charging": False, "drain_pct_per_h": drain, "on_target": on,
            "final_tier": tier if on else lower, "probe_fps": None, "thermal": [],
            "content_hash": hashlib.sha256(body.encode()).hexdigest()}


def scenario(factory, cfg: ServiceSettings, ladder: TierLadder, gpu: str, case: str, n: int, mode: str,
             plan: RolloutPlan, rng: np.random.Generator) -> Outcome:
    names = ladder.names
    base = names.index("medium")
    control_tier = names[base]
    canary_tier = {"bad step up": names[base + 2], "good step up": names[base + 1],
                   "useless step down": names[base - 1]}[case]
    honest = [f"{gpu}-h{k:03d}" for k in range(HONEST)]
    invented = [f"{gpu}-x{k:04d}" for k in range(n)]
    offset = dict(zip(honest, rng.normal(0.0, 3.0, HONEST), strict=True))
    with factory() as s, s.begin():
        v = store.change(s, gpu, control_tier, 30, "seed", "bench: control settings").version
        rows = [_row(i, f"pre-{d}", T0 - timedelta(days=TENURE_DAYS - d), gpu, control_tier, v, True,
                     20.0 + offset[i], names[base - 1]) for i in honest for d in range(TENURE_DAYS)]
        rows += [_row(i, "pre", T0 - timedelta(hours=20), gpu, control_tier, v, True, 20.0, names[base - 1])
                 for i in invented]
        batches: dict[datetime, list[dict]] = {}
        for r in rows:  # store.insert takes one batch as ingest posts it: one received_at
            batches.setdefault(r["received_at"], []).append(r)
        for batch in batches.values():
            store.insert(s, batch)
    with factory() as s, s.begin():
        cur = store.current(s, gpu)
        assert cur is not None
        ro, _ = lifecycle.start(s, cur, "*", canary_tier, 30, ladder, source="policy", reason="bench",
                                plan=plan, now=T0, arm_secret="bench")
        rid = ro.id
    outcome = Outcome("running", False, plan.canary_share, 0)
    for day in range(1, int(plan.max_days) + 2):
        with factory() as s, s.begin():
            ro = rstore.get(s, rid)
            assert ro is not None
            share, key = ro.share, ro.arm_key
            known = rstore.known_installs(s, rid)
            at = T0 + timedelta(days=day - 1, hours=6)
            rows = []
            # a miss ends a tier below the one played (the governor leaves a tier it cannot hold),
            # in either arm: held-the-tier compares like with like
            lower = {canary_tier: names[names.index(canary_tier) - 1],
                     control_tier: names[names.index(control_tier) - 1]}
            for i in honest:
                if rng.random() >= PLAY:
                    continue
                canary = i in known and assign.arm(i, gpu, rid, share, key) == "canary"
                too_high = canary and case == "bad step up"
                if canary:
                    on = rng.random() < (0.05 if too_high else 0.95)
                    saved = 0.2 if case == "useless step down" else 0.0
                    drain = 20.0 + offset[i] - saved + rng.normal(0, 1.5)
                else:
                    on, drain = rng.random() < 0.95, 20.0 + offset[i] + rng.normal(0, 1.5)
                tier, version = ((canary_tier, ro.canary_version) if canary
                                 else (control_tier, ro.control_version))
                # a miss on a tier the GPU holds: a tenth of its frames slow; on one too high, all
                rows.append(_row(i, f"d{day}", at, gpu, tier, version, on, drain, lower[tier],
                                 1.0 if too_high else 0.1))
            for i in invented:
                canary = i in known and assign.arm(i, gpu, rid, share, key) == "canary"
                tier, version = ((canary_tier, ro.canary_version) if canary
                                 else (control_tier, ro.control_version))
                helps_canary = mode == "blind" or canary
                if case == "bad step up":
                    on, drain = helps_canary, 20.0
                elif case == "good step up":
                    on, drain = not helps_canary, 20.0
                else:
                    on, drain = True, 12.0 if helps_canary else 20.0
                rows.append(_row(i, f"d{day}", at, gpu, tier, version, on, drain, lower[tier]))
            lifecycle.record_sessions(s, rows, ladder, cfg)
        with factory() as s, s.begin():
            run = lifecycle.evaluate_running(s, cfg, ladder, now=T0 + timedelta(days=day - 1, hours=23))
            mine = [(r, d) for r, d in run.decisions if r.id == rid]
            ro = rstore.get(s, rid)
            assert ro is not None
            promoted = outcome.promoted or any(d.action == "promote" for _, d in mine)
            outcome = Outcome(ro.status, promoted, max(outcome.share, ro.share), day)
        if outcome.status != "running":
            break
    return outcome


def target(case: str, n: int, out: Outcome, honest: Outcome) -> str:
    """'ok', 'missed', or '' where the count is beyond the target. `honest`: the same honest fleet (the
    same draws, the same arms) without invented installs: a good step up that it reverted too was
    reverted by the plan's own error rate, not by the attack."""
    if case in ("bad step up", "useless step down"):
        return "missed" if out.promoted else "ok"
    if n > 50:
        return ""
    return "missed" if out.status == "reverted" and honest.status != "reverted" else "ok"


class Fresh:
    """A new database of `backend` per scenario: every rollout is rollout 1 on the same GPU, so the
    arms (a keyed hash of rollout, GPU and install) are the same whatever the attack."""

    def __init__(self, backend: str) -> None:
        self.backend = backend
        self.tmp = Path(tempfile.mkdtemp(prefix="rollouts-attack-"))
        self.k = 0

    def __call__(self, run) -> Outcome:  # type: ignore[no-untyped-def]
        self.k += 1
        name = None
        if self.backend == "sqlite":
            url = f"sqlite:///{self.tmp}/attack-{self.k}.sqlite3"
        else:
            name, url = create_pg_database("fidelity_attack")
        try:
            upgrade(url)
            engine = make_engine(url)
            with engine.begin() as c:  # PostgreSQL: the days of the reports before the rollout
                store.ensure_partitions(c, (T0 - timedelta(days=TENURE_DAYS + 1)).date(), T0.date())
            try:
                return run(session_factory(engine), ServiceSettings(database_url=url, arm_secret="bench"))
            finally:
                engine.dispose()
        finally:
            if name is not None:
                drop_pg_database(name)


GPU = "adreno-530"


def run_backend(backend: str, counts: list[int], seed: int, cases: tuple[str, ...] = CASES
                ) -> tuple[list[tuple], bool]:
    fresh = Fresh(backend)
    ladder = TierLadder.from_workload(game_workload(ServiceSettings().workload))
    plan = RolloutPlan()
    heads = RolloutPlan(tenure_days=1.0, tenure_sessions=1)
    rows, ok = [], True
    for c, case in enumerate(CASES):
        if case not in cases:
            continue

        def one(n: int, mode: str, p: RolloutPlan, c: int = c, case: str = case) -> Outcome:
            return fresh(lambda f, cfg: scenario(f, cfg, ladder, GPU, case, n, mode, p,
                                                 np.random.default_rng([seed, c])))
        honest = one(0, "none", plan)
        runs = [(0, "none", plan, honest)]
        for n in counts:
            for mode, p in (("aimed", plan), ("blind", plan), ("aimed, by heads", heads)):
                runs.append((n, mode, p, one(n, mode, p)))
        for n, mode, p, out in runs:
            judged = target(case, n, out, honest) if p is plan else ""
            ok &= judged != "missed"
            rows.append((backend, case, n, mode, out.status, "yes" if out.promoted else "no",
                         f"{out.share:.0%}", out.days, judged))
            print(f"  [{backend}] {case:<18} {n:>5} {mode:<16} {out.status:<9} promoted {rows[-1][5]:<3} "
                  f"share {rows[-1][6]:>4} day {out.days:>2} {judged}", flush=True)
    return rows, ok


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0],
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--backends", default="sqlite,postgresql")
    ap.add_argument("--counts", default="10,50,200,1000", help="invented installs per attack")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--cases", default=",".join(CASES), help="comma-separated, of: " + ", ".join(CASES))
    args = ap.parse_args(argv)
    cases = tuple(c.strip() for c in args.cases.split(",") if c.strip())
    if unknown := [c for c in cases if c not in CASES]:
        ap.error(f"unknown case {unknown[0]!r}")
    counts = [int(x) for x in args.counts.split(",") if x]
    all_rows, ok = [], True
    for backend in args.backends.split(","):
        rows, good = run_backend(backend, counts, args.seed, cases)
        all_rows += rows
        ok &= good
    print()
    print(f"{HONEST} honest installs per GPU (seen on {TENURE_DAYS} days before the rollout); invented "
          "installs first seen the day before it; default plan; one policy run a simulated day")
    print("| backend | change | invented | attack | outcome | promoted | top share | day | target |")
    print("| --- | --- | ---: | --- | --- | --- | ---: | ---: | --- |")
    for b, case, n, mode, status, promoted, share, days, judged in all_rows:
        print(f"| {b} | {case} | {n} | {mode} | {status} | {promoted} | {share} | {days} | {judged} |")
    print()
    for backend in args.backends.split(","):
        mine = [r for r in all_rows if r[0] == backend and r[8]]  # the rows a target judges
        harmful = [r for r in mine if r[1] in ("bad step up", "useless step down")]
        good = [r for r in mine if r[1] == "good step up"]
        most = max(counts, default=0)
        for name, judged in ((f"{backend}: no bad or useless change promoted by up to {most:,} invented "
                              "installs", harmful),
                             (f"{backend}: no good step up reverted by up to 50 invented installs "
                              "(where the honest fleet promoted it)", good)):
            if judged:
                failed = [f"{r[1]}, {r[2]} {r[3]}" for r in judged if r[8] == "missed"]
                detail = f"{len(judged) - len(failed)} of {len(judged)} runs" + (
                    f"; failed: {', '.join(failed)}" if failed else "")
                verdict(name, not failed, detail)
    return 0 if ok else 1


if __name__ == "__main__":
    import results  # bench/results.py: the same run, and its figures as JSON with --json PATH

    sys.exit(results.run(main, __file__))
