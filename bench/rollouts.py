"""Staged rollouts judged by the server's own code, on simulated fleets: A/A rollouts (both arms on
the same tier), rollouts of a tier one step too high, and two subtler bad changes that only a
guardrail can see: a canary that drains the battery faster at the same frame rate, and one that
adds slow frames (hitches) at the same average frame rate. Prints the false-revert and
false-promote rates of the A/A runs, the detection rate of each bad kind, the effect at which
detection reaches 90 % for the two guardrails, and the installs and simulated days to a decision.

The server's functions, not a re-coding of them: the arm of each install is `assign.evidence_arm`
and its point `assign.position` (the hash the settings answer and ingest use); each session is
`evidence.session_outcome` and is added with `InstallEvidence.add` (the per-install cap of
sessions); each arm's sample is the `RolloutPlan.evidence_cap` installs with the lowest points,
as `service.store.rollouts.arm_evidence` reads them, made into an `ArmSample.of`; the decision is
`evaluate.evaluate`, with the stage's days as `lifecycle` counts them.

The clients: a per-install model *derived from* the simulator, not the full simulator per session
(1000+ rollouts x thousands of installs x 14 days would be hours of simulation):
- per GPU and tier, a pool of real simulated sessions (simulator.run.simulate_many with the
  `fidelity` governor starting from that tier as its server prior, as client/fleet.py plays them),
  at several ambient temperatures and seeds, each reduced to what a report says
  (service.rollouts.evidence.session_outcome: on target at the served tier, slow frames, drain, the
  frame-time histogram in the fixed layout);
- an install has a fixed ambient level (its climate and case: some installs throttle, some do not)
  and draws its sessions from that level's pool; it plays on a day with probability 0.5, a second
  session with probability 0.3;
- drain gets what the simulator holds fixed: a per-install offset N(0, 3 %/h) (screen brightness,
  background load, battery age), per-session noise N(0, 1.5 %/h), and 2 % of installs that report
  2-4 x their drain (charging misreported, fabricated) to exercise the robust test. These three are
  assumptions of this bench, not measurements;
- the guardrail cases are the right tier's pool with each session's drain raised by a shift
  (%/h), or with a share of its frames moved to the 50 ms bucket (counted as slow frames, the
  average frame rate left as it was): changes a frame-rate test cannot see;
- one policy run a day.

A/A runs are judged twice on the same seeds: as a step up (a revert is false) and as a step down
(a promotion is false: quality given up for nothing). Every bad change is a step up; detecting it
means reverting it.

The GPUs above hold their right tier in every session, so the primary test (held the tier served)
sees two arms at 100 % and can never revert an A/A rollout. The last part therefore runs A/A on
GPUs that hold their right tier in only part of their sessions (IMPERFECT_GPUS, 60-90 %, checked
as the run's premise): the same workload over a wider climate (14-38 C), each install at its own
climate step and each session up to CLIMATE_JITTER steps from it (a hot day, a case), so installs
differ and so do one install's sessions; the simulator drops the tier in the hottest sessions.
Every daily policy run that is due a look takes it (continuous monitoring, the plan's boundaries),
and the bench prints, with Wilson 95 % intervals, the false-revert rate (A/A step up) and the
false-promotion rate (A/A step down) of the rollout and of each test apart (the rollouts in which
that test crossed its boundary at a look the rollout reached), each judged against 5 %; then the
primary test's power: step ups whose canary leaves the tier in HELD_DROPS more of its sessions
(the frame rate, drain and frames as before: the client's governor steps down to keep the frame
rate), reverted in what share. Rates are judged on the point estimate; the interval says how far
the run's size lets one trust it. Deterministic per --seed.

    python bench/rollouts.py [--rollouts 100] [--sweep 30] [--imperfect 200] [--power 30] [--seed 0]
    python bench/rollouts.py --quick   # seconds: a smoke test, too small to judge a rate
"""

from __future__ import annotations

import argparse
import math
import sys
import tempfile
import time
from collections import Counter
from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from bench.results import figure, verdict
from contracts.frame_histogram import FRAME_TIME_EDGES_MS, rebin
from device_profiles import get_profile
from governors import Prior
from service.rollouts import assign
from service.rollouts.evaluate import GUARDRAILS, IMPROVEMENTS, RolloutDecision, evaluate
from service.rollouts.evidence import ArmSample, InstallEvidence, SessionOutcome, session_outcome
from service.rollouts.plan import Direction, RolloutPlan
from simulator.engine import HIST_BIN_MS
from simulator.run import RunConfig, simulate_many, summarize
from simulator.workload import game_workload, save_workload, with_pixel_work

GPUS = ("adreno-302", "adreno-330", "mali-t604", "generic-gles3-low")
FLEETS = (400, 1500, 6000)  # installs of the GPU
AMBIENT_C = (18.0, 24.0, 30.0, 35.0)
PIXEL_WORK = 3.0  # the measured arena puts nearly every GPU at its top tier: nothing is "too high"
P_PLAY, P_SECOND = 0.5, 0.3
DRAIN_INSTALL_SD, DRAIN_SESSION_SD, OUTLIER_SHARE = 3.0, 1.5, 0.02
SIM_EDGES = [i * HIST_BIN_MS for i in range(1600)]  # the simulator's 0.25 ms bins refine the layout
DRAIN_SHIFT, SLOW_SHIFT = 6.0, 0.02  # the headline guardrail cases: twice the default tolerances
DRAIN_SWEEP = (3.0, 4.0, 5.0, 6.0, 8.0)  # %/h more than control (tolerance 3)
SLOW_SWEEP = (0.01, 0.015, 0.02, 0.03, 0.05)  # share of frames moved to slow (tolerance 0.01)
HITCH_BUCKET = FRAME_TIME_EDGES_MS.index(50.0)  # a 50-60 ms frame: slow at every target
# A/A where the primary test has something to judge: GPUs whose right tier is held in only part of
# their sessions. On the same workload, over a wider climate (14-38 C in 2 C steps), these two drop
# their tier in the hottest sessions (about 77 % and 85 % of sessions held, printed by the run)
IMPERFECT_GPUS = ("adreno-305", "adreno-330")
CLIMATE_C = tuple(float(c) for c in range(14, 40, 2))
CLIMATE_JITTER = 2  # a session plays up to 2 climate steps (4 C) from its install's own level
HELD_DROPS = (0.05, 0.10, 0.15, 0.20)  # the primary test's power: the canary holds the tier this much less


@dataclass(frozen=True)
class Pool:
    """Simulated sessions of one GPU on one served tier, by ambient level."""

    levels: tuple[tuple[SessionOutcome, ...], ...]

    @property
    def sessions(self) -> list[SessionOutcome]:
        return [o for lv in self.levels for o in lv]

    @property
    def held(self) -> float:
        """Share of the sessions that held the tier served (the rollouts' primary metric)."""
        return float(np.mean([o.held_tier for o in self.sessions]))

    @property
    def drain(self) -> float:
        return float(np.mean([o.drain_pct_per_h for o in self.sessions if o.drain_pct_per_h is not None]))

    @property
    def slow_share(self) -> float:
        return sum(o.slow_frames for o in self.sessions) / max(sum(o.frames for o in self.sessions), 1)

    def map(self, f) -> Pool:  # type: ignore[no-untyped-def]
        return Pool(tuple(tuple(f(o) for o in lv) for lv in self.levels))


def hotter(pool: Pool, shift: float) -> Pool:
    """The same sessions draining `shift` %/h more."""
    return pool.map(lambda o: o if o.drain_pct_per_h is None
                    else replace(o, drain_pct_per_h=o.drain_pct_per_h + shift))


def hitchier(pool: Pool, share: float) -> Pool:
    """The same sessions with `share` of their frames moved from their commonest bucket to 50 ms."""
    def f(o: SessionOutcome) -> SessionOutcome:
        h = list(o.histogram)
        top = int(np.argmax(h))
        moved = min(round(share * o.frames), h[top])
        h[top] -= moved
        h[HITCH_BUCKET] += moved
        return replace(o, slow_frames=o.slow_frames + moved, histogram=tuple(h))
    return pool.map(f)


@dataclass(frozen=True)
class GpuCase:
    gpu: str
    target_fps: int
    right: str
    too_high: str
    pools: dict[str, Pool]


def build_cases(gpus: tuple[str, ...], seeds: int, minutes: float, levels: tuple[float, ...],
                seed: int = 0, log: object = print) -> list[GpuCase]:
    with tempfile.TemporaryDirectory() as tmp:
        workload = str(save_workload(with_pixel_work(game_workload(), PIXEL_WORK),
                                     Path(tmp) / f"arena-x{PIXEL_WORK:g}.toml"))
        w = game_workload(workload)
        tiers = [t.name for t in w.tiers]
        profiles = [get_profile(g) for g in gpus]
        first = RunConfig(governor="fidelity", minutes=20.0, seed=seed, workload=workload)
        right = {r.device.id: summarize(r, first) for r in simulate_many(profiles, first)}
        cases = []
        runs: dict[tuple[str, int], list[list[SessionOutcome]]] = {}
        for off in (0, 1):
            for li, amb in enumerate(levels):
                for k in range(seeds):
                    cfg = RunConfig(governor="fidelity", minutes=minutes, seed=seed + 7919 * (li + 1) + k,
                                    ambient_c=amb, workload=workload)
                    priors = {g: Prior(min(tiers.index(str(right[g]["chosen_tier"])) + off, len(tiers) - 1),
                                       int(right[g]["target_fps"])) for g in gpus}  # type: ignore[call-overload]
                    for r in simulate_many(profiles, cfg, priors):
                        s = summarize(r, cfg)
                        served = tiers[priors[r.device.id].tier]
                        o = session_outcome(float(s["summary"]["avg_fps"]),  # type: ignore[index]
                                            priors[r.device.id].target_fps, served, str(s["chosen_tier"]),
                                            tiers, rebin(SIM_EDGES, r.hist.tolist()),
                                            float(s["summary"]["battery_drain_pct_per_h"]))  # type: ignore[index]
                        runs.setdefault((r.device.id, off), [[] for _ in levels])[li].append(o)
        for g in gpus:
            i = tiers.index(str(right[g]["chosen_tier"]))
            if i + 1 >= len(tiers):
                log(f"  {g}: already at the top tier, no tier is too high; left out")  # type: ignore[operator]
                continue
            pools = {tiers[i + off]: Pool(tuple(tuple(lv) for lv in runs[(g, off)])) for off in (0, 1)}
            cases.append(GpuCase(g, int(right[g]["target_fps"]), tiers[i], tiers[i + 1], pools))  # type: ignore[call-overload]
    return cases


@dataclass(frozen=True)
class Outcome:
    action: str  # promote | revert | undecided
    day: int
    installs_control: int
    installs_canary: int
    decision: RolloutDecision
    # the tests whose boundary was crossed at a look the rollout reached (continuous monitoring:
    # every policy run that took a look): the harm test, and the promotion test
    harmed: frozenset[str] = frozenset()
    promoted_by: frozenset[str] = frozenset()


def simulate_rollout(control: Pool, canary: Pool, n: int, direction: Direction, plan: RolloutPlan,
                     rng: np.random.Generator, gpu: str = "bench-gpu", rollout_id: int = 1,
                     jitter: int = 0, held_drop: float = 0.0) -> Outcome:
    """One rollout, a policy run a day. `jitter`: each session plays up to this many ambient levels
    from its install's own (0: always its own); `held_drop`: the canary's sessions that held the tier
    are made to leave it with the probability that lowers its held share by this much (its frame
    rate as it was: the client's governor stepping down restores it)."""
    ids = [f"install-{k}" for k in range(n)]
    u = np.array([assign.position(i, gpu, rollout_id) for i in ids])  # the settings answer's hash
    order = np.argsort(u, kind="stable")  # arm_evidence reads each arm's lowest points
    level = rng.integers(len(control.levels), size=n)
    offset = rng.normal(0.0, DRAIN_INSTALL_SD, n)
    factor = np.where(rng.random(n) < OUTLIER_SHARE, rng.uniform(2.0, 4.0, n), 1.0)
    pools = {"control": control, "canary": canary}
    evidence: dict[str, dict[int, InstallEvidence]] = {"control": {}, "canary": {}}
    cap, max_sessions = plan.evidence_cap, plan.max_sessions_per_install
    share, stage_start = plan.canary_share, 0
    arms: list[str | None] = []
    arms_share = -1.0
    looks: list[float] = []
    last: RolloutDecision | None = None
    harmed: set[str] = set()
    promoted_by: set[str] = set()
    flip = held_drop / canary.held if held_drop > 0 else 0.0
    for day in range(1, math.ceil(plan.max_days) + 1):
        if share != arms_share:
            arms = [assign.evidence_arm(i, gpu, rollout_id, share, plan.control_evidence_share) for i in ids]
            arms_share = share
        plays = (rng.random(n) < P_PLAY).astype(int) * (1 + (rng.random(n) < P_SECOND))
        # an arm full to its cap admits a newcomer only below its highest kept point (the store's
        # rule, service.store.rollouts): the bar of the day's start, as the store's of a batch
        bar = {a: (math.inf if len(ev) < cap else float(np.sort(u[list(ev)])[cap - 1]))
               for a, ev in evidence.items()}
        for j in (1, 2):
            for k in np.flatnonzero(plays >= j):
                arm = arms[k]
                if arm is None:
                    continue
                ev = evidence[arm]
                if k not in ev and u[k] >= bar[arm]:
                    continue
                at = level[k]
                if jitter:
                    at = min(max(at + int(rng.integers(-jitter, jitter + 1)), 0), len(control.levels) - 1)
                lv = pools[arm].levels[at]
                o = lv[rng.integers(len(lv))]
                if flip and arm == "canary" and o.held_tier and rng.random() < flip:
                    o = replace(o, held_tier=False)
                if o.drain_pct_per_h is not None:
                    d = (o.drain_pct_per_h + offset[k] + rng.normal(0.0, DRAIN_SESSION_SD)) * factor[k]
                    o = replace(o, drain_pct_per_h=float(d))
                ev[k] = ev.get(k, InstallEvidence()).add(o, max_sessions)

        def sample(arm: str) -> ArmSample:
            ev = evidence[arm]
            return ArmSample.of([ev[k] for k in order if k in ev][:cap])

        c_arm, k_arm = sample("control"), sample("canary")
        last = evaluate(plan, direction, share, c_arm, k_arm, looks, float(day), float(day - stage_start))
        if last.look is not None:
            looks.append(last.look.info_fraction)
            harmed |= {m.name for m in last.metrics if m.harmful}
            promoted_by |= {m.name for m in last.metrics if m.promotes}
        if last.action == "revert" or (last.action == "promote" and last.share_to >= 1.0):
            return Outcome(last.action, day, c_arm.n, k_arm.n, last, frozenset(harmed), frozenset(promoted_by))
        if last.action == "promote":
            share, stage_start = last.share_to, day
    assert last is not None
    return Outcome("undecided", math.ceil(plan.max_days), 0, 0, last, frozenset(harmed), frozenset(promoted_by))


@dataclass
class Tally:
    outcomes: list[Outcome]

    def rate(self, action: str) -> float:
        return sum(o.action == action for o in self.outcomes) / len(self.outcomes)

    def median(self, attr: str) -> float:
        return float(np.median([getattr(o, attr) for o in self.outcomes]))


KINDS = ("aa_up", "aa_down", "bad", "drain", "slow")
LABELS = {"aa_up": "A/A step up", "aa_down": "A/A step down", "bad": "too high",
          "drain": f"drain +{DRAIN_SHIFT:g}%/h", "slow": f"slow +{SLOW_SHIFT:.0%}"}


def _canary(case: GpuCase, kind: str, effect: float | None = None) -> tuple[Pool, Direction]:
    right = case.pools[case.right]
    if kind in ("aa_up", "aa_down"):
        return right, "up" if kind == "aa_up" else "down"
    if kind == "bad":
        return case.pools[case.too_high], "up"
    if kind == "drain":
        return hotter(right, DRAIN_SHIFT if effect is None else effect), "up"
    return hitchier(right, SLOW_SHIFT if effect is None else effect), "up"


def run(cases: list[GpuCase], fleets: tuple[int, ...], rollouts: int, plan: RolloutPlan,
        seed: int, kinds: tuple[str, ...] = KINDS, jitter: int = 0) -> dict[str, Tally]:
    """`rollouts` of each kind (the A/A ones judged as a step up and as a step down on the same
    seeds), spread round-robin over the GPU x fleet scenarios; `jitter` as in `simulate_rollout`."""
    scenarios = [(c, n) for c in cases for n in fleets]
    out: dict[str, Tally] = {k: Tally([]) for k in kinds}
    canaries = {(c.gpu, k): _canary(c, k) for c in cases for k in kinds}
    for r in range(rollouts):
        case, n = scenarios[r % len(scenarios)]
        for key in kinds:
            canary, direction = canaries[(case.gpu, key)]
            rng = np.random.default_rng([seed, r, 0 if key.startswith("aa") else KINDS.index(key)])
            out[key].outcomes.append(simulate_rollout(case.pools[case.right], canary, n, direction, plan, rng,
                                                      case.gpu, r + 1, jitter))
    return out


def held_sweep(cases: list[GpuCase], fleets: tuple[int, ...], rollouts: int, plan: RolloutPlan, seed: int,
               drops: tuple[float, ...], jitter: int = 0) -> dict[float, Tally]:
    """Step-up rollouts whose canary holds the tier `drop` less often (same frame rate, drain and
    frames): the primary test's power at each effect."""
    scenarios = [(c, n) for c in cases for n in fleets]
    out: dict[float, Tally] = {}
    for d in drops:
        t = out[d] = Tally([])
        for r in range(rollouts):
            case, n = scenarios[r % len(scenarios)]
            right = case.pools[case.right]
            rng = np.random.default_rng([seed, r, 99, round(d * 1000)])
            t.outcomes.append(simulate_rollout(right, right, n, "up", plan, rng, case.gpu, r + 1, jitter, d))
    return out


# the tests of `evaluate`, by the metric each judges (service/rollouts/evaluate.py)
TESTS = ("held_tier_share", "on_target_share", "slow_frame_share", "slow_session_share", "drain_pct_per_h")


def ci(k: int, n: int) -> str:
    lo, hi = wilson(k, n)
    return f"{100 * k / n:5.1f} % (Wilson 95 % CI {100 * lo:.1f}-{100 * hi:.1f})"


def per_test(res: dict[str, Tally]) -> list[tuple[str, str, int, int, bool]]:
    """(direction, test, rollouts in which it crossed its boundary, rollouts, judged at all): the
    harm test of each metric in A/A step ups (a false revert), the promotion test in A/A step
    downs (a false promotion); `judged`: the metric was tested at some look (a metric without
    evidence, or without a promotion test for the step, never was)."""
    out = []
    for key, side in (("aa_up", "harmed"), ("aa_down", "promoted_by")):
        if key not in res:
            continue
        outs = res[key].outcomes
        seen = {m.name for o in outs for m in o.decision.metrics
                if side == "harmed" or not math.isnan(m.z_promote)}
        for name in TESTS:
            out.append((key, name, sum(name in getattr(o, side) for o in outs), len(outs), name in seen))
    return out


def imperfect_report(res: dict[str, Tally], plan: RolloutPlan) -> list[str]:
    lines = []
    for key, word, action in (("aa_up", "false revert ", "revert"), ("aa_down", "false promote", "promote")):
        if key in res:
            t = res[key]
            k = sum(o.action == action for o in t.outcomes)
            lines.append(f"A/A {LABELS[key][4:]:10} ({len(t.outcomes)}), any test: {word} "
                         f"{ci(k, len(t.outcomes))}")
    for key, name, k, n, judged in per_test(res):
        what = "false revert " if key == "aa_up" else "false promote"
        share = (plan.alpha / 2 if name == "held_tier_share" else plan.alpha / (2 * GUARDRAILS)) \
            if key == "aa_up" else plan.alpha / IMPROVEMENTS
        lines.append(f"  {LABELS[key][4:]:10} {name:19} {what} " + (
            f"{ci(k, n)}   [its alpha share {share:.2%}]" if judged
            else "  not judged (no evidence, or no such test for the step)"))
    return lines


def held_report(res: dict[float, Tally]) -> list[str]:
    return [f"  held the tier {100 * d:.0f} points less often: reverted "
            f"{ci(sum(o.action == 'revert' for o in t.outcomes), len(t.outcomes))}, "
            f"median {t.median('day'):.1f} days" for d, t in sorted(res.items())]


def sweep(cases: list[GpuCase], fleets: tuple[int, ...], rollouts: int, plan: RolloutPlan, seed: int,
          kind: str, effects: tuple[float, ...]) -> dict[float, Tally]:
    """Guardrail rollouts of `kind` (drain or slow) at each effect size."""
    scenarios = [(c, n) for c in cases for n in fleets]
    out: dict[float, Tally] = {}
    for e in effects:
        canaries = {c.gpu: _canary(c, kind, e)[0] for c in cases}
        t = out[e] = Tally([])
        for r in range(rollouts):
            case, n = scenarios[r % len(scenarios)]
            rng = np.random.default_rng([seed, r, KINDS.index(kind), round(e * 1000)])
            t.outcomes.append(simulate_rollout(case.pools[case.right], canaries[case.gpu], n, "up", plan, rng,
                                               case.gpu, r + 1))
    return out


def at_90(res: dict[float, Tally]) -> float | None:
    """The smallest effect detected (reverted) in at least 90 % of its rollouts."""
    return next((e for e, t in sorted(res.items()) if t.rate("revert") >= 0.9), None)


def wilson(k: int, n: int, z: float = 1.96) -> tuple[float, float]:
    p = k / n
    c = (p + z * z / (2 * n)) / (1 + z * z / n)
    h = z * math.sqrt(p * (1 - p) / n + z * z / (4 * n * n)) / (1 + z * z / n)
    return max(c - h, 0.0), min(c + h, 1.0)


def report(res: dict[str, Tally], plan: RolloutPlan) -> list[str]:
    lines = []

    def pct(t: Tally, action: str) -> str:
        k = sum(o.action == action for o in t.outcomes)
        lo, hi = wilson(k, len(t.outcomes))
        return f"{100 * k / len(t.outcomes):5.1f} % (95 % CI {100 * lo:.1f}-{100 * hi:.1f})"

    a = plan.alpha
    if "aa_up" in res:
        aa_up = res["aa_up"]
        lines.append(f"A/A as a step up   ({len(aa_up.outcomes)}): false revert  {pct(aa_up, 'revert')}"
                     f"   [target <= {a:.0%}]")
        inconclusive = sum("inconclusive" in o.decision.reason for o in aa_up.outcomes)
        lines.append(f"    of which inconclusive at the deadline: {inconclusive}; "
                     f"promoted {pct(aa_up, 'promote')}")
    if "aa_down" in res:
        aa_down = res["aa_down"]
        lines.append(f"A/A as a step down ({len(aa_down.outcomes)}): false promote {pct(aa_down, 'promote')}"
                     f"   [target <= {a:.0%}]")
    for key in ("bad", "drain", "slow"):
        if key in res:
            t = res[key]
            lines.append(f"{LABELS[key]:18} ({len(t.outcomes)}): detected      {pct(t, 'revert')}"
                         f"   [target >= 90%]; promoted {pct(t, 'promote')}")
    for key, t in res.items():
        lines.append(f"to a decision, {LABELS[key]:15}: median {t.median('day'):4.1f} days, "
                     f"{t.median('installs_canary'):6.0f} canary + {t.median('installs_control'):6.0f} "
                     "control installs")
    return lines


def judge(res: dict[str, Tally], plan: RolloutPlan) -> None:
    """The targets, one verdict each (bench/results.py): the A/A error rates at most alpha, every
    bad kind detected (reverted) in at least 90 % of its rollouts."""
    if "aa_up" in res:
        verdict(f"A/A as a step up, GPUs that hold their tier: false reverts <= {plan.alpha:.0%}",
                res["aa_up"].rate("revert") <= plan.alpha,
                f"{100 * res['aa_up'].rate('revert'):.1f} % of {len(res['aa_up'].outcomes)}")
    if "aa_down" in res:
        verdict(f"A/A as a step down, GPUs that hold their tier: false promotions <= {plan.alpha:.0%}",
                res["aa_down"].rate("promote") <= plan.alpha,
                f"{100 * res['aa_down'].rate('promote'):.1f} % of {len(res['aa_down'].outcomes)}")
    for key in ("bad", "drain", "slow"):
        if key in res:
            verdict(f"{LABELS[key]}: detected >= 90 %", res[key].rate("revert") >= 0.9,
                    f"{100 * res[key].rate('revert'):.1f} % of {len(res[key].outcomes)}")


def sweep_report(name: str, unit: str, res: dict[float, Tally], tolerance: float) -> list[str]:
    cells = ", ".join(f"+{e:g}{unit}: {100 * t.rate('revert'):.0f} %" for e, t in sorted(res.items()))
    e90 = at_90(res)
    return [f"{name} (tolerance {tolerance:g}{unit}), detected by effect: {cells}",
            f"    detection reaches 90 % at +{e90:g}{unit}" if e90 is not None
            else f"    detection stays under 90 % up to +{max(res):g}{unit}"]


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--rollouts", type=int, default=100, help="rollouts of each kind (default 100)")
    ap.add_argument("--sweep", type=int, default=30, help="rollouts per effect size of the guardrail sweeps")
    ap.add_argument("--imperfect", type=int, default=200,
                    help="A/A rollouts of each direction on the GPUs that hold their tier in part of their "
                         "sessions (default 200)")
    ap.add_argument("--power", type=int, default=30,
                    help="rollouts per effect of the primary test's power on those GPUs (default 30)")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--seeds-per-level", type=int, default=6)
    ap.add_argument("--spending", choices=("obrien-fleming", "pocock"), default=RolloutPlan().spending)
    ap.add_argument("--looks", default=None, help="information fractions, comma-separated")
    ap.add_argument("--quick", action="store_true", help="a small run (seconds, for a smoke test): its "
                    "rates are too coarse to judge, every count a tenth or less")
    args = ap.parse_args()
    if args.quick:
        args.rollouts, args.sweep, args.imperfect, args.power, args.seeds_per_level = 12, 3, 24, 6, 1
    plan = RolloutPlan(spending=args.spending, **(
        {"looks": tuple(float(x) for x in args.looks.split(","))} if args.looks else {}))
    t0 = time.perf_counter()
    print(f"session pools: {len(GPUS)} GPUs x 2 tiers x {len(AMBIENT_C)} ambient levels x "
          f"{args.seeds_per_level} seeds, 10 simulated minutes each (arena x{PIXEL_WORK:g} pixel work)")
    cases = build_cases(GPUS, args.seeds_per_level, 10.0, AMBIENT_C, args.seed)
    t1 = time.perf_counter()
    print(f"  {t1 - t0:.0f} s")
    print(f"{'gpu':18} {'target':>6} {'right':>8} {'too high':>8}  held the tier served: right / too high;"
          " drain %/h; slow frames")
    for c in cases:
        r, h = c.pools[c.right], c.pools[c.too_high]
        print(f"{c.gpu:18} {c.target_fps:6} {c.right:>8} {c.too_high:>8}  {r.held:.2f} / {h.held:.2f};"
              f" {r.drain:.1f} / {h.drain:.1f}; {r.slow_share:.4f} / {h.slow_share:.4f}")
    print(f"plan: {plan.model_dump_json()}")
    res = run(cases, FLEETS, args.rollouts, plan, args.seed)
    t2 = time.perf_counter()
    print(f"{args.rollouts} rollouts x {len(KINDS)} kinds on {len(cases)} GPUs x fleets {FLEETS}: "
          f"{t2 - t1:.0f} s")
    for line in report(res, plan):
        print(line)
    judge(res, plan)
    print("per scenario (A/A up revert, A/A down promote, too-high / drain / slow revert; "
          "median days too-high):")
    scen = [(c.gpu, n) for c in cases for n in FLEETS]
    for i, (g, n) in enumerate(scen):
        picks = {k: [o for j, o in enumerate(t.outcomes) if j % len(scen) == i] for k, t in res.items()}
        cnt = {k: Counter(o.action for o in v) for k, v in picks.items()}
        m = len(picks["bad"])
        print(f"  {g:18} {n:5} installs: {cnt['aa_up']['revert']:2}/{m}  {cnt['aa_down']['promote']:2}/{m}"
              f"  {cnt['bad']['revert']:2}/{m} {cnt['drain']['revert']:2}/{m} {cnt['slow']['revert']:2}/{m}"
              f"  {np.median([o.day for o in picks['bad']]):4.1f} d")
    if args.sweep:
        drain = sweep(cases, FLEETS, args.sweep, plan, args.seed, "drain", DRAIN_SWEEP)
        for line in sweep_report("drain, same frame rate", " %/h", drain, plan.drain_tolerance_pct_per_h):
            print(line)
        slow = sweep(cases, FLEETS, args.sweep, plan, args.seed, "slow", SLOW_SWEEP)
        for line in sweep_report("slow frames, same average FPS", "", slow, plan.slow_frames_tolerance):
            print(line)
        print(f"sweeps ({args.sweep} rollouts per effect): {time.perf_counter() - t2:.0f} s")
    if args.imperfect:
        imperfect(args, plan)


def imperfect(args: argparse.Namespace, plan: RolloutPlan) -> None:
    """A/A on GPUs that hold their right tier in only part of their sessions, each test's error
    rates apart, and the primary test's power at stated effects."""
    t0 = time.perf_counter()
    seeds = max(1, args.seeds_per_level // 3)
    print(f"\nA/A on GPUs that hold their tier in part of their sessions: {len(IMPERFECT_GPUS)} GPUs, "
          f"climate {CLIMATE_C[0]:g}-{CLIMATE_C[-1]:g} C in {len(CLIMATE_C)} steps x {seeds} seeds, each "
          f"install at its own step, each session up to {CLIMATE_JITTER} steps from it")
    cases = build_cases(IMPERFECT_GPUS, seeds, 10.0, CLIMATE_C, args.seed)
    for c in cases:
        p = c.pools[c.right]
        per = " ".join(f"{np.mean([o.held_tier for o in lv]):.1f}" for lv in p.levels)
        print(f"  {c.gpu:18} {c.right:>8}: held the tier in {p.held:.0%} of sessions (by climate step: {per}); "
              f"on target {np.mean([o.on_target for o in p.sessions]):.0%}")
        verdict(f"{c.gpu} holds its tier in 60-90 % of sessions (the A/A's premise)", 0.6 <= p.held <= 0.9,
                f"{p.held:.1%}")
    res = run(cases, FLEETS, args.imperfect, plan, args.seed + 1, ("aa_up", "aa_down"), CLIMATE_JITTER)
    print(f"{args.imperfect} A/A rollouts of each direction on {len(cases)} GPUs x fleets {FLEETS}, a look at "
          f"every policy run due one (daily), each test's boundary at every look "
          f"({time.perf_counter() - t0:.0f} s):")
    for line in imperfect_report(res, plan):
        print(line)
    for key, action, word in (("aa_up", "revert", "reverts"), ("aa_down", "promote", "promotions")):
        t = res[key]
        figure(f"A/A on imperfect GPUs, {LABELS[key][4:]}: false {word}", 100 * t.rate(action), "%",
               f"{len(t.outcomes)} rollouts, any test")
        verdict(f"A/A {LABELS[key][4:]} on imperfect GPUs: false {word} (any test) <= {plan.alpha:.0%}",
                t.rate(action) <= plan.alpha,
                ci(sum(o.action == action for o in t.outcomes), len(t.outcomes)).strip())
    for key, name, k, n, judged in per_test(res):
        if judged:
            word = "false reverts" if key == "aa_up" else "false promotions"
            verdict(f"A/A {LABELS[key][4:]} on imperfect GPUs: {name} test's {word} <= {plan.alpha:.0%}",
                    k / n <= plan.alpha, ci(k, n).strip())
    held = held_sweep(cases, FLEETS, args.power, plan, args.seed + 2, HELD_DROPS, CLIMATE_JITTER)
    print(f"the primary test's power on these GPUs: step ups whose canary holds the tier less often, its "
          f"frame rate, drain and frames as before ({args.power} rollouts per effect):")
    for line in held_report(held):
        print(line)
    print(f"  ({time.perf_counter() - t0:.0f} s in all)")


if __name__ == "__main__":
    import sys

    import results  # bench/results.py: the same run, and its figures as JSON with --json PATH

    sys.exit(results.run(main, __file__))
