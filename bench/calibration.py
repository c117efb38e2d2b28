"""Calibration of the cost model against both sources of GFXBench results (review measurements and
aggregator medians of user submissions): fitted and leave-one-out error over the fitting points,
per vendor family and per source, and held-out error over every published row (anchored rows from
their anchor shape), against the targets (median |error| <= 15 %, max <= 40 %), OK or FAIL.
Nothing is written (`fidelity calibrate` writes the fit)."""

from __future__ import annotations

import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from device_profiles import load_profiles
from device_profiles.store import DEFAULT_ID
from simulator.calibration import (
    MIN_SAMPLES,
    TARGET_MAX_PCT,
    TREND_PRIOR_SIGMA,
    calibrate,
    target_lines,
)

TARGET_MAX = TARGET_MAX_PCT


def main() -> None:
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
    e = report.every_row_summary()
    print(f"every published row ({e['rows']}: {e['kinds']}; {len(report.mixes)} medians that name no "
          "core count are cross-checks of the fleet mix, below): each held out, see "
          "simulator/calibration.py")
    for line in target_lines(report):
        print(line)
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

    print("\nsensitivity to the per-year trend's prior (log-sigma; the shipped fit uses "
          f"{TREND_PRIOR_SIGMA}):")
    for sigma in (1e-6, 0.1, TREND_PRIOR_SIGMA, 0.5, 1.0):
        alt = calibrate(profiles, loo=True, trend_sigma=sigma)
        a = alt.as_dict()
        print(f"  {sigma:8.2g}  trend {100 * (alt.params.year_trend - 1):+5.1f} %/year   leave-one-out "
              f"median {a['median_abs_err_loo_pct']:5.1f} % / max {a['max_abs_err_loo_pct']:5.1f} %")


if __name__ == "__main__":
    main()
