"""The tier rule (`simulator.tier_rule`) against the seed a studio would try first: the tier and
target the `fidelity` governor settles on in one simulated 20-minute first session without a prior
(what `settings seed` served before the rule), and the talk's algorithm played once (the `talk`
governor). On the default game and every GPU that can run it, measured the same way in one run:

- *agree*: GPUs on which each way gives the rule's tier and target;
- *flips*: GPUs whose answer changes between seeds 0..N-1 (a seed should not decide a tier);
- *served*: each way's answers served as the prior of a 15-minute `fidelity` session (as a
  returning install starts from the server's settings), on another seed: the GPUs whose governor
  had to step below the served tier (served too high) and those it stepped above (too low);
- *time*: the wall time of answering for the whole fleet, as a ratio to the rule's.

One target (a verdict, exit 1 on a miss): the rule's answers do not change between the seeds.

`--seeds N` (default 3).
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from bench.results import verdict
from governors import Prior
from simulator.fit.gpu import fleet_profiles
from simulator.run import RunConfig, params, simulate_many, summarize
from simulator.tier_rule import choose_tiers
from simulator.workload import DEFAULT_GAME, game_workload

SERVED_MINUTES = 15.0


def answers(way: str, seed: int) -> dict[str, tuple[str, int]]:
    w = game_workload(DEFAULT_GAME)
    profiles = fleet_profiles()
    if way == "tier rule":
        return {p.profile.id: (w.tiers[p.tier].name, p.target_fps)
                for p in choose_tiers(w, profiles, params(), seed)}
    gov = "fidelity" if way.startswith("fidelity") else "talk"
    cfg = RunConfig(governor=gov, minutes=20.0, seed=seed, workload=DEFAULT_GAME)
    out = {}
    for r in simulate_many(profiles, cfg):
        s = summarize(r, cfg)
        out[r.device.id] = (str(s["chosen_tier"]), int(s["target_fps"]))  # type: ignore[call-overload]
    return out


def served(ans: dict[str, tuple[str, int]], seed: int) -> tuple[int, int]:
    """(stepped down, stepped up): GPUs whose session, started on `ans`, ended below / above it."""
    w = game_workload(DEFAULT_GAME)
    profiles = fleet_profiles()
    priors = {pid: Prior(w.tier_index(t), target) for pid, (t, target) in ans.items()}
    cfg = RunConfig(governor="fidelity", minutes=SERVED_MINUTES, seed=seed, workload=DEFAULT_GAME)
    down = up = 0
    for r in simulate_many(profiles, cfg, priors):
        end = w.tier_index(str(summarize(r, cfg)["chosen_tier"]))
        down += end < priors[r.device.id].tier
        up += end > priors[r.device.id].tier
    return down, up


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--seeds", type=int, default=3, help="seeds compared (default 3)")
    args = ap.parse_args()
    ways = ("tier rule", "fidelity governor, 20 min", "talk governor, 20 min")
    n = len(fleet_profiles())
    print(f"== the tier rule vs a seed from one simulated session: {DEFAULT_GAME}, {n} GPUs, "
          f"seeds 0..{args.seeds - 1}")
    runs: dict[str, list[dict[str, tuple[str, int]]]] = {}
    secs: dict[str, float] = {}
    for way in ways:
        t0 = time.perf_counter()
        runs[way] = [answers(way, s) for s in range(args.seeds)]
        secs[way] = (time.perf_counter() - t0) / args.seeds
    rule = runs["tier rule"][0]
    print(f"{'way':28} {'agree':>6} {'flips':>6} {'served: down':>12} {'up':>5} {'time x rule':>11}")
    flipped: dict[str, int] = {}
    for way in ways:
        agree = sum(runs[way][0][p] == rule[p] for p in rule)
        flips = flipped[way] = sum(len({r[p] for r in runs[way]}) > 1 for p in rule)
        down, up = served(runs[way][0], seed=args.seeds)  # a seed none of the answers used
        print(f"{way:28} {agree:6} {flips:6} {down:12} {up:5} {secs[way] / secs['tier rule']:11.2f}")
    print(f"(agree: of {n}, with the rule at seed 0; flips: answers that change over the seeds; served: "
          f"GPUs whose {SERVED_MINUTES:g}-min fidelity session from that answer ended below / above it; "
          f"the rule took {secs['tier rule']:.2f} s per fleet here)")
    # the rule's one claim over a played session: a seed does not decide a GPU's tier (the served
    # counts and the agreement are figures to read, not targets)
    verdict("the tier rule's answer does not depend on the seed", flipped["tier rule"] == 0,
            f"{flipped['tier rule']} of {n} GPUs change over seeds 0..{args.seeds - 1}")


if __name__ == "__main__":
    import sys
    from pathlib import Path

    sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
    from bench import results  # the same run, and its figures as JSON with --json PATH

    sys.exit(results.run(main, __file__))
