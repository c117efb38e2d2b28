"""Every governor on the player-weighted fleet (simulator/data/fleet_default.toml: every GPU that
can run the game), 20 simulated minutes, 3 seeds, on the measured arena
(contracts/data/arena_workload.toml) and on the default game (simulator.workload.DEFAULT_GAME, the
arena weighted as the talk's game). Two tables of the same runs: per GPU model (every model counts
once) and weighted by players (the fleet's weights, a proxy: GFXBench device entries), then the tier
each GPU settles on.

`fidelity` runs twice: as a first session (no prior) and as a returning session that starts from
the per-GPU prior a server would hand out, learned here from a first session on another seed.
The last lines judge the fidelity governor's claims against the others on both tables, one verdict
each (PASS or MISS; exit 1 on a miss). `--what-if X` adds the same tables for a game with X times the pixel
work (simulator.workload.with_pixel_work).

`choice_of_game` (the default game): on the measured arena and on the default game, the
share of the fleet on each tier (the tier rule, `simulator.tier_rule`: the talk's margin on the
settled FPS; and what the fidelity governor chose) and the on-target % of `fixed` (top tier,
uncapped) next to `fidelity`, per GPU model and by players: a game where `fixed` is as good as
`fidelity` leaves the governors nothing to decide (`--choice-of-game` prints only this table).
"""

from __future__ import annotations

import argparse
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from bench.results import verdict
from governors import Prior
from simulator.fleet import load_fleet, tier_spread
from simulator.run import RunConfig, simulate_many, summarize
from simulator.workload import DEFAULT_GAME, game_workload, save_workload, with_pixel_work

SEEDS = (0, 1, 2)
MINUTES = 20.0
GOVERNORS = ("fixed", "fixed-capped", "feedback", "headroom", "talk", "fidelity", "fidelity+prior")
METRICS = ("on_target_pct", "p99_frame_ms", "mean_quality", "battery_drain_pct_per_h",
           "max_temp_c", "quality_changes")


def priors_from_first_session(profiles: list, seed: int, workload: str) -> dict[str, Prior]:
    w = game_workload(workload)
    cfg = RunConfig(governor="fidelity", minutes=MINUTES, seed=seed, workload=workload)
    out = {}
    for r in simulate_many(profiles, cfg):
        s = summarize(r, cfg)
        out[r.device.id] = Prior(w.tier_index(str(s["chosen_tier"])), int(s["target_fps"]))
    return out


def run_bench(workload: str) -> None:
    fleet = load_fleet("default")
    profiles = fleet.profiles()
    shares = fleet.shares()
    ids = [p.id for p in profiles]
    w = np.array([shares[i] for i in ids])
    # per governor: metric -> per device (mean over seeds)
    per_dev: dict[str, dict[str, np.ndarray]] = {}
    tiers: dict[str, dict[str, str]] = {}
    t0 = time.perf_counter()
    for gov in GOVERNORS:
        acc = {m: np.zeros(len(ids)) for m in METRICS}
        for seed in SEEDS:
            name = "fidelity" if gov == "fidelity+prior" else gov
            priors = (priors_from_first_session(profiles, 1000 + seed, workload)
                      if gov == "fidelity+prior" else None)
            cfg = RunConfig(governor=name, minutes=MINUTES, seed=seed, workload=workload)
            runs = [summarize(r, cfg) for r in simulate_many(profiles, cfg, priors)]
            for i, r in enumerate(runs):
                for m in METRICS:
                    acc[m][i] += float(r["summary"][m]) / len(SEEDS)  # type: ignore[index]
            if seed == SEEDS[0]:
                tiers[gov] = {str(r["device"]): str(r["chosen_tier"]) for r in runs}
        per_dev[gov] = acc
    elapsed = time.perf_counter() - t0

    print(f"{len(profiles)} GPU models of fleet {fleet.name!r} (weights: {fleet.unit}"
          f"{', a proxy for players' if fleet.proxy else ''}) x {len(SEEDS)} seeds x "
          f"{MINUTES:.0f} simulated minutes (fixed governors: top tier, target 30); {elapsed:.0f} s wall")
    tables = {
        "per GPU model": {g: {m: float(v.mean()) for m, v in d.items()} for g, d in per_dev.items()},
        "weighted by players": {g: {m: float((v * w).sum() / w.sum()) for m, v in d.items()}
                                for g, d in per_dev.items()},
    }
    for label, table in tables.items():
        print(f"\n-- {label}")
        print(f"{'governor':16} {'on-target %':>11} {'p99 ms':>7} {'quality':>7} {'batt %/h':>8} "
              f"{'max C':>6} {'changes':>7}")
        for gov, m in table.items():
            print(f"{gov:16} {m['on_target_pct']:11.2f} {m['p99_frame_ms']:7.1f} "
                  f"{m['mean_quality']:7.3f} {m['battery_drain_pct_per_h']:8.2f} "
                  f"{m['max_temp_c']:6.1f} {m['quality_changes']:7.2f}")
    order = [t.name for t in game_workload(workload).tiers]
    print("\n-- tier settled on (seed 0): GPU models / % of players")
    for gov in ("talk", "fidelity"):
        spread = tier_spread(tiers[gov], shares, order)
        print(f"{gov:16} " + "  ".join(f"{t} {v['models']:3d} / {v['players_pct']:5.1f} %"
                                       for t, v in spread.items()))
    print()
    game = Path(workload).stem if workload.endswith(".toml") else workload
    for label, table in tables.items():
        check(f"{game}, {label}", table)


def check(label: str, table: dict[str, dict[str, float]]) -> None:
    """The fidelity governor's claims against the others, one verdict each (bench/results.py)."""
    talk = table["talk"]
    for fid in ("fidelity", "fidelity+prior"):
        f = table[fid]
        others = [g for g in GOVERNORS if not g.startswith("fidelity")]
        best_other = max(others, key=lambda g: table[g]["on_target_pct"])
        checks = {
            "on-target >= every other governor": (
                f["on_target_pct"] >= table[best_other]["on_target_pct"],
                f"best other: {best_other} {table[best_other]['on_target_pct']:.2f}, "
                f"{fid} {f['on_target_pct']:.2f}"),
            "battery <= talk": (
                f["battery_drain_pct_per_h"] <= talk["battery_drain_pct_per_h"],
                f"{f['battery_drain_pct_per_h']:.2f} vs {talk['battery_drain_pct_per_h']:.2f} %/h"),
            "quality changes <= talk": (f["quality_changes"] <= talk["quality_changes"],
                                        f"{f['quality_changes']:.2f} vs {talk['quality_changes']:.2f}"),
            "better than talk on at least one": (
                f["on_target_pct"] > talk["on_target_pct"]
                or f["battery_drain_pct_per_h"] < talk["battery_drain_pct_per_h"]
                or f["quality_changes"] < talk["quality_changes"], ""),
        }
        for text, (ok, detail) in checks.items():
            verdict(f"{label}, {fid}: {text}", ok, detail)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--what-if", type=float, default=None, metavar="X",
                    help="also run a game with X times the arena's pixel work")
    ap.add_argument("--choice-of-game", action="store_true",
                    help="only the choice-of-game table (a minute or two instead of the whole bench)")
    args = ap.parse_args()
    if args.choice_of_game:
        choice_of_game(("arena", DEFAULT_GAME))
        return
    print("== measured arena")
    run_bench("arena")
    print(f"\n== the default game ({DEFAULT_GAME})")
    run_bench(DEFAULT_GAME)
    if args.what_if:
        with tempfile.TemporaryDirectory() as tmp:
            heavy = save_workload(with_pixel_work(game_workload(), args.what_if),
                                  Path(tmp) / f"arena-x{args.what_if:g}.toml")
            print(f"\n== what-if: arena x{args.what_if:g} pixel work")
            run_bench(str(heavy))
    print()
    choice_of_game(("arena", DEFAULT_GAME))


def choice_of_game(workloads: tuple[str, ...]) -> None:
    from simulator.fit.fleet import tier_share
    from simulator.fit.report import player_share
    from simulator.run import params
    from simulator.tier_rule import choose_tiers

    fleet = load_fleet("default")
    profiles = fleet.profiles()
    shares = fleet.shares()
    names = [t.name for t in game_workload(workloads[0]).tiers]
    print(f"== the choice of game: {len(profiles)} profiles, {len(SEEDS)} seeds x {MINUTES:.0f} min; "
          f"per GPU model, then by players (fleet {fleet.name!r}: {fleet.unit}"
          f"{', a proxy' if fleet.proxy else ''})")
    print(f"{'game':16} {'tiers by':9} {'count':7} " + " ".join(f"{n:>8}" for n in names)
          + f" {'@60 FPS':>7} {'fixed on-target %':>17} {'fidelity on-target %':>20}")
    for workload in workloads:
        w = game_workload(workload)
        preds = choose_tiers(w, profiles, params())
        rule = {"per model": tier_share(w, preds),
                "by players": player_share(w, preds)["tier_share_players"]}
        chosen = {"per model": np.zeros(len(w.tiers)), "by players": np.zeros(len(w.tiers))}
        on: dict[str, dict[str, list[float]]] = {"fixed": {}, "fidelity": {}}
        at60 = {"per model": 0.0, "by players": 0.0}
        for gov in on:
            for seed in SEEDS:
                cfg = RunConfig(governor=gov, minutes=MINUTES, seed=seed, workload=workload)
                for r in simulate_many(profiles, cfg):
                    s = summarize(r, cfg)
                    dev = str(s["device"])
                    on[gov].setdefault(dev, []).append(
                        float(s["summary"]["on_target_pct"]))  # type: ignore[index]
                    if gov == "fidelity":
                        k = w.tier_index(str(s["chosen_tier"]))
                        for how, weight in (("per model", 1.0), ("by players", shares[dev])):
                            chosen[how][k] += weight
                            at60[how] += weight * (s["target_fps"] == 60)
        label = Path(workload).stem if workload.endswith(".toml") else workload
        for how in ("per model", "by players"):
            weight = {d: 1.0 if how == "per model" else shares[d] for d in on["fixed"]}
            total = sum(weight.values())
            fixed, fid = (sum(weight[d] * float(np.mean(v)) for d, v in on[g].items()) / total
                          for g in ("fixed", "fidelity"))
            first = how == "per model"
            print(f"{label if first else '':16} {'tier rule':9} {how.split()[-1]:7} "
                  + " ".join(f"{100 * rule[how][n]:7.0f}%" for n in names))
            c = chosen[how]
            print(f"{'':16} {'fidelity':9} {how.split()[-1]:7} "
                  + " ".join(f"{100 * v / c.sum():7.0f}%" for v in c)
                  + f" {100 * at60[how] / c.sum():6.0f}% {fixed:17.2f} {fid:20.2f}")


if __name__ == "__main__":
    import sys

    import results  # bench/results.py: the same run, and its figures as JSON with --json PATH

    sys.exit(results.run(main, __file__))
