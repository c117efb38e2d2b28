"""The fit on real games: every game of the shared table of published frame rates
(`../shared/data/game_fps.csv`) with uncensored rows on at least 4 profiled GPUs, fitted as
`fidelity workload fit --game NAME --nested` does (every candidate: the nested models and the naive
guesses, each left one GPU out), beside the naive baselines left out the same way (the constant,
the nearest measured phone and the geometric mean over the phones, both scaled by the predicted
reference-benchmark ratio). The guesses being candidates, the chosen model's own leave-one-GPU-out
error is the criterion it was chosen on; the verdict is on the selection itself left one GPU out
(`job.nested_loo`: each GPU predicted by the candidate a selection without it chose), so the
figure that judges never helped choose. The selection is the one-standard-error rule
(`job.choose`), fixed a priori. Prints one table; exits 1 unless, for every game, that median
|error| is within TOLERANCE_POINTS of the best baseline's or better. A game that misses says
plainly, in the text and the JSON, that no model could be chosen reliably from so few GPUs and that
the best baseline's error is the one to trust.

    python bench/real_games.py [--games "Genshin Impact,PUBG Mobile"] [--json PATH]
"""

from __future__ import annotations

import argparse
import csv
import sys
import time
from collections import Counter
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from bench.results import figure, verdict
from contracts.cli import UsageError
from simulator.fit.job import RELIABLE_WITHIN_POINTS, select
from simulator.fit.measurements import read_measurements
from simulator.fit.model import MODELS
from simulator.fit.report import summary
from simulator.run import params
from simulator.workload import game_workload

TABLE = Path(__file__).resolve().parents[2] / "shared" / "data" / "game_fps.csv"
MIN_GPUS = 4
TOLERANCE_POINTS = RELIABLE_WITHIN_POINTS
# the table's most consistent set, fitted on its own as the README's first real example is
SETS = (("Genshin Impact", "Highest graphics settings"),)


def games(table: Path) -> list[tuple[str, str | None]]:
    with table.open(newline="", encoding="utf-8") as fh:
        names = sorted({r["game"] for r in csv.DictReader(fh)})
    return list(SETS) + [(g, None) for g in names]


def run_one(table: Path, game: str, setting: str | None) -> dict[str, object] | None:
    base = game_workload()
    try:
        ms = read_measurements(table, base, game=game, setting=setting)
    except UsageError:
        return None
    gpus = {m.profile.id for m in ms.rows if not m.censored}
    if len(gpus) < MIN_GPUS:
        return None
    t0 = time.perf_counter()
    sel = select(ms.rows, base, params(), bootstrap=0, nested=True)
    rows = sel.fit.rows
    base_med = {k: summary(v, rows)["median_abs_pct"] for k, v in sel.baselines.items()}
    own = summary(sel.fit.loo_fps, rows)
    assert sel.nested_fps is not None and sel.nested_chosen is not None
    chosen = summary(sel.nested_fps, rows)
    best = min(base_med, key=lambda k: float(base_med[k]))  # type: ignore[arg-type]
    ok = sel.reliable
    assert ok == (float(chosen["median_abs_pct"]) <=  # type: ignore[arg-type]
                  float(base_med[best]) + TOLERANCE_POINTS)  # type: ignore[arg-type]
    return {
        "game": game, "setting": setting, "figures": len(rows),
        "uncensored": int(chosen["rows"]), "gpus": len(ms.gpus), "skipped": len(ms.skipped),  # type: ignore[call-overload]
        "baselines": base_med, "best_baseline": best,
        "models": {k: summary(f.loo_fps, rows)["median_abs_pct"] for k, f in sel.fits.items()},
        "chosen": sel.chosen, "chosen_own_median_abs_pct": own["median_abs_pct"],
        "selection_median_abs_pct": chosen["median_abs_pct"],
        "selection_max_abs_pct": chosen["max_abs_pct"],
        "chosen_without": dict(sorted(Counter(sel.nested_chosen.values()).items())),
        "chosen_standard_error": sel.se[sel.chosen], "reason": sel.reason, "ok": ok,
        "trust": "selection" if ok else "best_baseline",
        "seconds": round(time.perf_counter() - t0, 1),
    }


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--games", help="comma-separated game names (default: every game that qualifies)")
    ap.add_argument("--table", type=Path, default=TABLE)
    args = ap.parse_args(argv)
    todo = games(args.table)
    if args.games:
        want = {g.strip() for g in args.games.split(",")}
        todo = [(g, s) for g, s in todo if g in want]
    found = [r for g, s in todo if (r := run_one(args.table, g, s)) is not None]
    print(f"leave-one-GPU-out median |error| %, every game of {args.table.name} with uncensored "
          f"rows on >= {MIN_GPUS} profiled GPUs (the guesses are candidates too, each with its "
          "baseline's figure; chosen: on every GPU; selection: the whole selection rerun without "
          "each GPU, predicting it. OK: the selection within "
          f"{TOLERANCE_POINTS:g} point of the best baseline, or better)")
    models = [m.name for m in MODELS]
    print("| game | figures (uncensored) | GPUs | constant | nearest x ratio | mean x ratio | "
          + " | ".join(models) + " | chosen | chosen | selection, median / max | chosen without "
          "each GPU | verdict |")
    print("| --- | ---: | ---: | ---: | ---: | ---: | " + "---: | " * len(models)
          + "--- | ---: | ---: | --- | --- |")
    for r in found:
        b, m = r["baselines"], r["models"]
        name = r["game"] + (f" ({r['setting']})" if r["setting"] else "")
        print(f"| {name} | {r['figures']} ({r['uncensored']}) | {r['gpus']} | "
              f"{b['constant']:.1f} | {b['nearest_ratio']:.1f} | {b['mean_ratio']:.1f} | "  # type: ignore[index]
              + " | ".join(f"{m[k]:.1f}" for k in models)  # type: ignore[index]
              + f" | {r['chosen']} | {r['chosen_own_median_abs_pct']:.1f} | "
              f"{r['selection_median_abs_pct']:.1f} / {r['selection_max_abs_pct']:.1f} | "
              + ", ".join(f"{k} {n}" for k, n in r["chosen_without"].items())  # type: ignore[attr-defined]
              + f" | {'OK' if r['ok'] else 'FAIL: trust the baseline'} |")
    for r in found:
        name = r["game"] + (f" ({r['setting']})" if r["setting"] else "")
        print(f"{name}: {r['reason']}")
        if not r["ok"]:
            r["plainly"] = (f"no model could be chosen reliably from {r['gpus']} GPUs: the "
                            f"selection, left one GPU out, is {r['selection_median_abs_pct']:.1f} %; "
                            f"the printed baseline error, {r['best_baseline']} "
                            f"{r['baselines'][r['best_baseline']]:.1f} %, is the one to trust")  # type: ignore[index]
            print(f"{name}: UNRELIABLE: {r['plainly']}")
        trusted = r["selection_median_abs_pct"] if r["ok"] else \
            r["baselines"][r["best_baseline"]]  # type: ignore[index]
        figure(f"{name}: the error to trust, leave-one-GPU-out median |error|", trusted, "%",  # type: ignore[arg-type]
               f"the selection ({r['chosen']} on every GPU)" if r["ok"] else
               f"the best baseline, {r['best_baseline']}: {r['plainly']}")
        figure(f"{name}: the selection, leave-one-GPU-out median |error|",
               r["selection_median_abs_pct"], "%", f"chosen on every GPU: {r['chosen']} "  # type: ignore[arg-type]
               f"({r['chosen_own_median_abs_pct']:.1f} %); best baseline "
               f"{r['best_baseline']} {r['baselines'][r['best_baseline']]:.1f} %")  # type: ignore[index]
    for r in found:
        name = r["game"] + (f" ({r['setting']})" if r["setting"] else "")
        verdict(f"{name}: the selection, left one GPU out, within {TOLERANCE_POINTS:g} point of the "
                "best baseline or better", bool(r["ok"]),
                f"{r['selection_median_abs_pct']:.1f} % against {r['best_baseline']} "
                f"{r['baselines'][r['best_baseline']]:.1f} %")  # type: ignore[index]
    bad = [r["game"] for r in found if not r["ok"]]
    if bad:
        print(f"FAIL: the selection is more than {TOLERANCE_POINTS:g} point worse than the best "
              f"baseline on {', '.join(map(str, bad))}", file=sys.stderr)
        return 1
    return 0


if __name__ == "__main__":
    from bench import results  # the same run, and its figures as JSON with --json PATH

    sys.exit(results.run(main, __file__, takes_argv=True))
