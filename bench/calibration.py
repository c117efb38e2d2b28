"""Calibration of the cost model against both sources of GFXBench results (review measurements and
aggregator medians of user submissions): fitted and leave-one-out error over the fitting points,
per vendor family and per source, and held-out error over every published row (anchored rows from
their anchor shape), against the targets (median |error| <= 15 %, max <= 40 %), PASS or MISS; the
two naive baselines on the same points (FPS proportional to GFLOPS, log-linear on the three peak
rates), and the per-year trend's prior as a rule chooses it without the judging points, with the
nested leave-one-out error of that rule (`--quick` skips it); every
published row as the resolver answers its GPU string, per match kind (exact, family, scaled,
default), the largest over-predictions first; the shared data's onscreen results against
`predict --onscreen`.
Nothing is written (`fidelity calibrate` writes the fit)."""

from __future__ import annotations

import csv
import os
import re
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from bench.results import figure, verdict
from device_profiles import load_profiles, match
from device_profiles.model import GpuProfile
from device_profiles.store import DEFAULT_ID
from simulator import calibration_baselines as naive
from simulator.calibration import (
    MIN_SAMPLES,
    TARGET_MAX_PCT,
    TARGET_MEDIAN_PCT,
    TREND_PRIOR_SIGMA,
    FitReport,
    calibrate,
    dataset,
)
from simulator.calibration_prior import INNER_FOLDS, choose_trend_sigma, nested_loo
from simulator.resolved_rows import (
    over_predictions,
    per_kind,
    profile_spread,
    resolved_rows,
    sibling_spread,
)

SHARED = Path(os.environ.get("FIDELITY_SHARED", Path(__file__).resolve().parents[2] / "shared"))

TARGET_MAX = TARGET_MAX_PCT


def main() -> None:
    quick = "--quick" in sys.argv[1:]  # without the nested cross-validation (a few minutes)
    profiles = [p for p in load_profiles() if p.id != DEFAULT_ID]
    t0 = time.perf_counter()
    report = calibrate(profiles, loo=True)
    elapsed = time.perf_counter() - t0
    s = report.as_dict()
    anchored = sum(1 for p in profiles if p.anchor is not None)
    print(f"{s['points']} points from {len({r['device'] for r in report.rows})} profiles "
          f"({anchored} anchored profiles are not fitting points for their anchor; "
          f"{len(report.cross_checks)} cross-checks: medians of < {MIN_SAMPLES} entries or weight 0); "
          f"fit + {s['points']} leave-one-out refits in {elapsed:.1f} s")
    print(f"source factor (aggregate median / review): {report.params.source_factor['aggregate']:.3f}; "
          f"efficiency trend {100 * (report.params.year_trend - 1):+.1f} % per year of release")
    for key in ("source", "family", "benchmark"):
        print(f"\nper {key:9}  points  fitted median/max |err| %   leave-one-out median/max |err| %")
        for name, g in report.groups(key).items():
            f, lo = g["fitted"], g["loo"]
            print(f"  {name:14} {g['points']:5}   {f['median_abs_err_pct']:6.1f} / {f['max_abs_err_pct']:5.1f}"
                  f"          {lo['median_abs_err_pct']:6.1f} / {lo['max_abs_err_pct']:5.1f}")
    worst = sorted(report.rows, key=lambda r: -abs(float(r["loo_error_pct"])))[:6]  # type: ignore[arg-type]
    print("\nlargest leave-one-out errors:")
    for r in worst:
        n = f"n={r['samples']}" if r["samples"] else "review"
        print(f"  {r['device']:18} {r['benchmark']:12} {n:8} published {r['published_fps']:7.1f}  "
              f"fitted {r['predicted_fps']:7.1f} ({r['error_pct']:+.1f} %)  "
              f"held out {r['loo_predicted_fps']:7.1f} ({r['loo_error_pct']:+.1f} %)")
    print(f"\nfitting points ({s['points']} of the published rows): fitted median "
          f"{s['median_abs_err_pct']:.1f} % / max {s['max_abs_err_pct']:.1f} %, leave-one-out median "
          f"{s['median_abs_err_loo_pct']:.1f} % / max {s['max_abs_err_loo_pct']:.1f} %")
    figure("cost model, leave-one-out median |error|", s["median_abs_err_loo_pct"], "%",
           f"{s['points']} GFXBench fitting points, each held out")
    figure("cost model, leave-one-out max |error|", s["max_abs_err_loo_pct"], "%", "the same points")
    points = dataset(profiles)
    print("naive baselines on the same points, left one point out the same way:")
    for name in naive.NAMES:
        b = naive.summary(points, naive.leave_one_out(points, name))
        print(f"  {name:10} median {b['median_abs_err_pct']:5.1f} % / max {b['max_abs_err_pct']:5.1f} %"
              f"  {naive.LABELS[name]}")
    e = report.every_row_summary()
    print(f"every published row ({e['rows']}: {e['kinds']}; {len(report.mixes)} medians that name no "
          "core count are cross-checks of the fleet mix, below): each held out, see "
          "simulator/calibration.py")
    judged = [("fitting points, leave-one-out", int(s["points"]),  # type: ignore[call-overload]
               float(s["median_abs_err_loo_pct"]), float(s["max_abs_err_loo_pct"]))]  # type: ignore[arg-type]
    for label, excl in (("every published row, held out", False), ("every row but the anchored ones", True)):
        er = report.every_row_summary(exclude_anchored=excl)
        if er["rows"]:
            judged.append((label, int(er["rows"]), float(er["median_abs_err_pct"]),  # type: ignore[arg-type]
                           float(er["max_abs_err_pct"])))  # type: ignore[arg-type]
    for label, n, med, mx in judged:
        verdict(f"median |error| <= {TARGET_MEDIAN_PCT:.0f} % over {label} ({n})", med <= TARGET_MEDIAN_PCT,
                f"{med:.1f} %")
        verdict(f"max |error| <= {TARGET_MAX_PCT:.0f} % over {label} ({n})", mx <= TARGET_MAX_PCT,
                f"{mx:.1f} %")
    over = [r for r in report.every_row if abs(float(r["held_out_error_pct"])) > TARGET_MAX]  # type: ignore[arg-type]
    if over:
        print(f"rows over {TARGET_MAX:.0f} % held out: " + ", ".join(
            f"{r['device']} {r['benchmark']} {r['kind']} {float(r['held_out_error_pct']):+.0f} %"  # type: ignore[arg-type]
            for r in sorted(over, key=lambda r: -abs(float(r["held_out_error_pct"])))))  # type: ignore[arg-type]
    print("\nmedians that name no core count against their configurations' predictions:")
    for m in report.mixes:
        print(f"  {m['holder']:14} n={m['samples']!s:4} published {m['published_fps']:6.1f}  predicted "
              f"{min(m['predicted'].values()):.1f}..{max(m['predicted'].values()):.1f}  even split "  # type: ignore[attr-defined]
              f"{m['even_split_error_pct']:+6.1f} %  {'in range' if m['in_range'] else 'OUT OF RANGE'}")

    if not quick:
        t1 = time.perf_counter()
        chosen, scores = choose_trend_sigma(profiles)
        nested = nested_loo(profiles).summary()
        print(f"\nthe per-year trend's prior chosen without the points that judge it "
              f"(simulator/calibration_prior.py): {INNER_FOLDS}-fold cross-validation on every point "
              f"picks log-sigma {chosen:g} (median |error| % by sigma: "
              + ", ".join(f"{k:g} {v:.1f}" for k, v in scores.items())
              + f"); the shipped fit uses {TREND_PRIOR_SIGMA:g}"
              + (" (the rule's choice)" if chosen == TREND_PRIOR_SIGMA else " (NOT the rule's choice)"))
        print(f"nested leave-one-out of that rule (each point held out, the sigma chosen on the others "
              f"alone): median {nested['median_abs_err_pct']:.1f} % / max {nested['max_abs_err_pct']:.1f} % "
              f"over {nested['points']} points; sigmas chosen {nested['chosen_sigma']} "
              f"({time.perf_counter() - t1:.0f} s)")
    print("\nsensitivity to the per-year trend's prior (log-sigma; the shipped fit uses "
          f"{TREND_PRIOR_SIGMA}):")
    for sigma in (1e-6, 0.1, TREND_PRIOR_SIGMA, 0.5, 1.0):
        alt = calibrate(profiles, loo=True, trend_sigma=sigma)
        a = alt.as_dict()
        print(f"  {sigma:8.2g}  trend {100 * (alt.params.year_trend - 1):+5.1f} %/year   leave-one-out "
              f"median {a['median_abs_err_loo_pct']:5.1f} % / max {a['max_abs_err_loo_pct']:5.1f} %")

    resolved_lines(report, profiles)
    spread_lines(report)
    sibling_lines(report, profiles)
    onscreen_lines()


def sibling_lines(report: FitReport, profiles: list[GpuProfile]) -> None:
    """Configurations of one model against their own rows (held out): does scaling by cores hold?"""
    print("\nconfigurations of one model against their own rows (held out, median error; - = no row):")
    for s in sibling_spread(report, profiles):
        cfg = ", ".join(f"{pid} ({c['cores'] or '?'} cores) "  # type: ignore[index]
                        + ("-" if c["median_error_pct"] is None else f"{c['median_error_pct']:+.1f} %")  # type: ignore[index]
                        for pid, c in s["configurations"].items())  # type: ignore[attr-defined]
        spread = "" if s["spread_pts"] is None else f"; {s['spread_pts']:.0f} points apart"
        print(f"  {s['model']:14} {cfg}{spread}")


def spread_lines(report: FitReport) -> None:
    """Profiles far off their own published rows (held out), or whose benchmarks disagree."""
    print("\nprofiles far off their own rows or whose benchmarks disagree (held out, median error "
          "per benchmark, > 25 % or > 25 points apart):")
    for s in profile_spread(report):
        errs = ", ".join(f"{b} {e:+.1f} %" for b, e in s["median_error_pct"].items())  # type: ignore[attr-defined]
        print(f"  {s['profile']:18} {errs}: {s['diagnosis']}")


def resolved_lines(report: FitReport, profiles: list[GpuProfile]) -> None:
    """Every published row as a phone reporting its GPU string would get it (the resolver, no device
    model), per match kind, and the largest over-predictions first."""
    rows = resolved_rows(report, profiles)
    print(f"\nevery published row through the resolver ({len(rows)} rows, the GPU string of the "
          "row's profile, no device model; held out where the string is the row's own profile, the "
          "fit's prediction of the answer otherwise; aggregate medians at the aggregate level; an "
          "anchored profile's own anchor rows left out, the profile is scaled to them):")
    print(f"  {'kind':8} {'rows':>4}  {'median |err| %':>14}  {'median err %':>12}  "
          f"{'max over %':>10}  {'max under %':>11}  {'within 30 %':>11}")
    for kind, g in per_kind(rows).items():
        left = f"  ({g['anchored_left_out']} anchor rows left out)" if g["anchored_left_out"] else ""
        if not g["rows"]:
            print(f"  {kind:8} {0:4}  (no published row resolves {kind}){left}")
            continue
        print(f"  {kind:8} {g['rows']:4}  {g['median_abs_err_pct']:14.1f}  {g['median_err_pct']:+12.1f}  "
              f"{g['max_over_pct']:+10.1f}  {g['max_under_pct']:+11.1f}  {g['within_30_pct']:10.1f}%{left}")
    print("largest over-predictions (a tier too high on every such phone):")
    for r in over_predictions(rows):
        n = f"n={r['samples']}" if r["samples"] else "review"
        pooled = " pooled" if r["pooled"] else ""
        print(f"  {r['error_pct']:+7.1f} %  {r['string']!r:24} -> {r['answer']:22} {r['kind']:7} "
              f"row of {r['profile']:16} {r['benchmark']:12} {n}{pooled}: published "
              f"{r['published_fps']:.1f}, predicted {r['predicted_fps']:.1f}")


# onscreen results in the shared data, with the resolution their metric names
_ONSCREEN = re.compile(r"GFXBench 3\.0 (Manhattan|T-Rex) onscreen \((\d+)p\)")
_BENCH = {"Manhattan": "manhattan30", "T-Rex": "trex"}
_SIZES = {1440: (2560, 1440), 1080: (1920, 1080), 720: (1280, 720)}


def onscreen_lines() -> None:
    """The shared data's onscreen results against `predict --onscreen` (native resolution, 60 Hz,
    both swap chains, GPU composition) and the naive baseline (offscreen x pixel ratio, capped)."""
    from simulator.present import Display, benchmark_onscreen
    from simulator.run import params
    from simulator.workload import reference_workloads

    path = SHARED / "data" / "gpu_figures.csv"
    if not path.is_file():
        print(f"\nonscreen rows: skipped ({path} is not there)")
        return
    refs = reference_workloads()
    print("\nonscreen rows of the shared data against predict --onscreen (60 Hz, GPU composition) and "
          "the naive baseline (the offscreen prediction x the pixel ratio, capped at the refresh):")
    with path.open(newline="") as fh:
        for no, row in enumerate(csv.DictReader(fh), start=2):
            m = _ONSCREEN.fullmatch(row["metric"])
            if not m or int(m.group(2)) not in _SIZES:
                continue
            hit = match(row["gpu"], row["device"])
            if hit.profile is None or not hit.supported:
                continue
            b, res = _BENCH[m.group(1)], _SIZES[int(m.group(2))]
            fps = float(row["value"].lstrip("~"))
            on = {buf: benchmark_onscreen(hit.profile, refs[b], params(), Display(res, 60.0, buf, "gpu"))
                  for buf in ("triple", "double")}
            got = {buf: o.fps for buf, o in on.items()} | {"naive": on["triple"].naive_fps}
            print(f"  line {no:3} {row['device'][:34]:34} {b:11} {res[0]}x{res[1]}: published {fps:5.1f}  "
                  + "  ".join(f"{k} {v:5.1f} ({(v / fps - 1) * 100:+5.1f} %)" for k, v in got.items())
                  + f"  [{hit.profile.id}]")


if __name__ == "__main__":
    import sys
    from pathlib import Path

    sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
    from bench import results  # the same run, and its figures as JSON with --json PATH

    sys.exit(results.run(main, __file__))
