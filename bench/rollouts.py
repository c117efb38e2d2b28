"""Staged rollouts judged by the server's own statistics (service.rollouts.evaluate), on simulated
fleets: A/A rollouts (both arms on the same tier) and rollouts of a tier one step too high, on
several GPUs and fleet sizes. Prints the false-revert and false-promote rates of the A/A runs, the
detection rate of the bad changes, and the installs and simulated days to a decision.

The clients: a per-install model *derived from* the simulator, not the full simulator per session
(400+ rollouts x thousands of installs x 14 days would be hours of simulation):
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
- arms by the stable hash's distribution (uniform position per install), the server's evidence rule
  (canary below the share, control evidence above 1 - control_evidence_share), the server's cap
  on installs per arm (`RolloutPlan.evidence_cap`, first come), one policy run a day.

A/A runs are judged twice on the same seeds: as a step up (a revert is false) and as a step down
(a promotion is false: quality given up for nothing). A too-high change is a step up; detecting it
means reverting it.

    python bench/rollouts.py [--rollouts 200] [--seed 0]
"""

from __future__ import annotations

import argparse
import math
import sys
import tempfile
import time
from collections import Counter
from dataclasses import dataclass
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from contracts.frame_histogram import BUCKETS, rebin
from device_profiles import get_profile
from service.rollouts.evaluate import RolloutDecision, evaluate
from service.rollouts.evidence import ArmSample, session_outcome
from service.rollouts.plan import Direction, RolloutPlan
from simulator.engine import HIST_BIN_MS
from simulator.governors import Prior
from simulator.run import RunConfig, simulate_many, summarize
from simulator.workload import game_workload, save_workload, with_pixel_work

GPUS = ("adreno-302", "adreno-330", "mali-t604", "generic-gles3-low")
FLEETS = (400, 1500, 6000)  # installs of the GPU
AMBIENT_C = (18.0, 24.0, 30.0, 35.0)
PIXEL_WORK = 3.0  # the measured arena puts nearly every GPU at its top tier: nothing is "too high"
P_PLAY, P_SECOND = 0.5, 0.3
DRAIN_INSTALL_SD, DRAIN_SESSION_SD, OUTLIER_SHARE = 3.0, 1.5, 0.02
SIM_EDGES = [i * HIST_BIN_MS for i in range(1600)]  # the simulator's 0.25 ms bins refine the layout


@dataclass(frozen=True)
class Pool:
    """Simulated sessions of one GPU on one served tier, by ambient level: arrays (levels, sessions)."""

    on_target: np.ndarray
    slow: np.ndarray
    frames: np.ndarray
    drain: np.ndarray
    hist: np.ndarray  # (levels, sessions, BUCKETS) counts in the fixed layout

    @property
    def held(self) -> float:
        return float(self.on_target.mean())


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
        runs: dict[tuple[str, int], list[list]] = {}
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
            pools = {}
            for off in (0, 1):
                rows = runs[(g, off)]
                pools[tiers[i + off]] = Pool(
                    np.array([[o.on_target for o in lv] for lv in rows]),
                    np.array([[o.slow_frames for o in lv] for lv in rows]),
                    np.array([[o.frames for o in lv] for lv in rows]),
                    np.array([[o.drain_pct_per_h for o in lv] for lv in rows], dtype=float),
                    np.array([[o.histogram for o in lv] for lv in rows], dtype=float))
            cases.append(GpuCase(g, int(right[g]["target_fps"]), tiers[i], tiers[i + 1], pools))  # type: ignore[call-overload]
    return cases


@dataclass(frozen=True)
class Outcome:
    action: str  # promote | revert | undecided
    day: int
    installs_control: int
    installs_canary: int
    decision: RolloutDecision


def simulate_rollout(control: Pool, canary: Pool, n: int, direction: Direction, plan: RolloutPlan,
                     rng: np.random.Generator) -> Outcome:
    levels, sessions = control.on_target.shape
    u = rng.random(n)  # the hash position of each install in this rollout
    level = rng.integers(levels, size=n)
    offset = rng.normal(0.0, DRAIN_INSTALL_SD, n)
    factor = np.where(rng.random(n) < OUTLIER_SHARE, rng.uniform(2.0, 4.0, n), 1.0)
    cap = plan.max_sessions_per_install
    count = np.zeros(n, dtype=int)
    on = np.zeros(n, dtype=int)
    slow = np.zeros(n)
    frames = np.zeros(n)
    drains = np.full((n, cap), np.nan)
    hist = np.zeros((n, BUCKETS))
    ctrl_ev = u >= 1.0 - plan.control_evidence_share
    # the server's evidence cap per arm (plan.evidence_cap): first come, in random order within a day
    joined = np.zeros(n, dtype=bool)
    room = {"canary": plan.evidence_cap, "control": plan.evidence_cap}
    share = plan.canary_share
    looks: list[float] = []
    last: RolloutDecision | None = None
    for day in range(1, math.ceil(plan.max_days) + 1):
        plays = (rng.random(n) < P_PLAY).astype(int) * (1 + (rng.random(n) < P_SECOND))
        can = u < share
        for j in (1, 2):
            for arm, arm_mask, pool in (("canary", can, canary), ("control", ctrl_ev, control)):
                want = (plays >= j) & arm_mask & (count < cap)
                new = np.flatnonzero(want & ~joined)
                if new.size > room[arm]:  # only then a draw: the stream is the same below the cap
                    new = rng.permutation(new)[: room[arm]]
                joined[new] = True
                room[arm] -= new.size
                idx = np.flatnonzero(want & joined)
                if idx.size == 0:
                    continue
                pick = rng.integers(sessions, size=idx.size)
                lv = level[idx]
                on[idx] += pool.on_target[lv, pick]
                slow[idx] += pool.slow[lv, pick]
                frames[idx] += pool.frames[lv, pick]
                d = (pool.drain[lv, pick] + offset[idx]
                     + rng.normal(0.0, DRAIN_SESSION_SD, idx.size)) * factor[idx]
                drains[idx, count[idx]] = d
                hist[idx] += pool.hist[lv, pick]
                count[idx] += 1

        def sample(mask: np.ndarray) -> ArmSample:
            m = mask & (count > 0)
            f = frames[m]
            return ArmSample(2 * on[m] >= count[m], slow[m] / f, np.nanmedian(drains[m], axis=1),
                             (hist[m] / f[:, None]).sum(axis=0))

        c_arm, k_arm = sample(ctrl_ev), sample(can)
        last = evaluate(plan, direction, share, c_arm, k_arm, looks, float(day))
        if last.look is not None:
            looks.append(last.look.info_fraction)
        if last.action == "revert" or (last.action == "promote" and last.share_to >= 1.0):
            return Outcome(last.action, day, c_arm.n, k_arm.n, last)
        if last.action == "promote":
            share = last.share_to
    assert last is not None
    return Outcome("undecided", math.ceil(plan.max_days), 0, 0, last)


@dataclass
class Tally:
    outcomes: list[Outcome]

    def rate(self, action: str) -> float:
        return sum(o.action == action for o in self.outcomes) / len(self.outcomes)

    def median(self, attr: str) -> float:
        return float(np.median([getattr(o, attr) for o in self.outcomes]))


def run(cases: list[GpuCase], fleets: tuple[int, ...], rollouts: int, plan: RolloutPlan,
        seed: int) -> dict[str, Tally]:
    """`rollouts` A/A (judged as a step up and as a step down on the same seeds) and `rollouts` too-high
    step ups, spread round-robin over the GPU x fleet scenarios."""
    scenarios = [(c, n) for c in cases for n in fleets]
    out: dict[str, Tally] = {"aa_up": Tally([]), "aa_down": Tally([]), "bad": Tally([])}
    for r in range(rollouts):
        case, n = scenarios[r % len(scenarios)]
        right, high = case.pools[case.right], case.pools[case.too_high]
        for key, canary, direction in (("aa_up", right, "up"), ("aa_down", right, "down"), ("bad", high, "up")):
            rng = np.random.default_rng([seed, r, 0 if key.startswith("aa") else 1])
            out[key].outcomes.append(simulate_rollout(right, canary, n, direction, plan, rng))  # type: ignore[arg-type]
    return out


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

    aa_up, aa_down, bad = res["aa_up"], res["aa_down"], res["bad"]
    a = plan.alpha
    lines.append(f"A/A as a step up   ({len(aa_up.outcomes)}): false revert  {pct(aa_up, 'revert')}"
                 f"   [target <= {a:.0%}: {'OK' if aa_up.rate('revert') <= a else 'FAIL'}]")
    inconclusive = sum("inconclusive" in o.decision.reason for o in aa_up.outcomes)
    lines.append(f"    of which inconclusive at the deadline: {inconclusive}; promoted {pct(aa_up, 'promote')}")
    lines.append(f"A/A as a step down ({len(aa_down.outcomes)}): false promote {pct(aa_down, 'promote')}"
                 f"   [target <= {a:.0%}: {'OK' if aa_down.rate('promote') <= a else 'FAIL'}]")
    lines.append(f"one tier too high  ({len(bad.outcomes)}): detected      {pct(bad, 'revert')}"
                 f"   [target >= 90%: {'OK' if bad.rate('revert') >= 0.9 else 'FAIL'}]"
                 f"; promoted {pct(bad, 'promote')}")
    for label, t in (("A/A step up", aa_up), ("A/A step down", aa_down), ("too high", bad)):
        lines.append(f"to a decision, {label:13}: median {t.median('day'):4.1f} days, "
                     f"{t.median('installs_canary'):6.0f} canary + {t.median('installs_control'):6.0f} "
                     "control installs")
    return lines


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--rollouts", type=int, default=200)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--seeds-per-level", type=int, default=6)
    ap.add_argument("--spending", choices=("obrien-fleming", "pocock"), default=RolloutPlan().spending)
    ap.add_argument("--looks", default=None, help="information fractions, comma-separated")
    args = ap.parse_args()
    plan = RolloutPlan(spending=args.spending, **(
        {"looks": tuple(float(x) for x in args.looks.split(","))} if args.looks else {}))
    t0 = time.perf_counter()
    print(f"session pools: {len(GPUS)} GPUs x 2 tiers x {len(AMBIENT_C)} ambient levels x "
          f"{args.seeds_per_level} seeds, 10 simulated minutes each (arena x{PIXEL_WORK:g} pixel work)")
    cases = build_cases(GPUS, args.seeds_per_level, 10.0, AMBIENT_C, args.seed)
    t1 = time.perf_counter()
    print(f"  {t1 - t0:.0f} s")
    print(f"{'gpu':18} {'target':>6} {'right':>8} {'too high':>8}  on target at served tier: right / too high;"
          " drain %/h; slow frames")
    for c in cases:
        r, h = c.pools[c.right], c.pools[c.too_high]
        print(f"{c.gpu:18} {c.target_fps:6} {c.right:>8} {c.too_high:>8}  {r.held:.2f} / {h.held:.2f};"
              f" {np.nanmean(r.drain):.1f} / {np.nanmean(h.drain):.1f};"
              f" {r.slow.sum() / r.frames.sum():.4f} / {h.slow.sum() / h.frames.sum():.4f}")
    print(f"plan: {plan.model_dump_json()}")
    res = run(cases, FLEETS, args.rollouts, plan, args.seed)
    t2 = time.perf_counter()
    print(f"{args.rollouts} rollouts x 3 kinds on {len(cases)} GPUs x fleets {FLEETS}: {t2 - t1:.0f} s")
    for line in report(res, plan):
        print(line)
    print("per scenario (A/A up revert, A/A down promote, too-high revert; median days too-high):")
    scen = [(c.gpu, n) for c in cases for n in FLEETS]
    for i, (g, n) in enumerate(scen):
        picks = {k: [o for j, o in enumerate(t.outcomes) if j % len(scen) == i] for k, t in res.items()}
        cnt = {k: Counter(o.action for o in v) for k, v in picks.items()}
        m = len(picks["bad"])
        print(f"  {g:18} {n:5} installs: {cnt['aa_up']['revert']:2}/{m}  {cnt['aa_down']['promote']:2}/{m}"
              f"  {cnt['bad']['revert']:2}/{m}  {np.median([o.day for o in picks['bad']]):4.1f} d")


if __name__ == "__main__":
    main()
