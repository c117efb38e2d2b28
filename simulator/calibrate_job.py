"""`fidelity calibrate`: fit, anchor the profiles without usable specs, then write the global
parameters and each profile's calibration."""

from __future__ import annotations

import math

import numpy as np

from device_profiles.model import Calibration, Figure, GpuProfile
from device_profiles.store import DEFAULT_ID, load_profiles, save_profile
from simulator.calibration import BENCHMARKS, FitReport, calibrate
from simulator.cost_model import CostParams, benchmark_fps, save_params
from simulator.workload import reference_workloads


def anchor_target(profile: GpuProfile, params: CostParams) -> float:
    """The review-equivalent FPS of the anchor benchmark: the published results (weighted by
    entries) divided by their source's fitted factor."""
    assert profile.anchor is not None
    # a median pooling configurations (no core count) is the fleet mix's, not this profile's level
    rows = [r for r in profile.benchmarks if r.benchmark == profile.anchor.benchmark and not r.pools]
    if not rows:
        raise ValueError(f"{profile.id}: anchored on {profile.anchor.benchmark} without a result of it")
    w = np.array([(r.samples or 1) * max(r.weight, 1e-3) for r in rows])
    factors = [params.source_factor.get(r.source_kind, 1.0) for r in rows]
    logs = np.log([r.fps / f for r, f in zip(rows, factors, strict=True)])
    return float(np.exp(np.sum(w * logs) / np.sum(w)))


def _scaled(profile: GpuProfile, scale: float, target: float) -> GpuProfile:
    a = profile.anchor
    assert a is not None
    how = (f"anchored: {scale:.4f} x the shape rate ({a.shape}) so that the calibrated model "
           f"predicts {target:.2f} fps in {a.benchmark} at review level (the published median over "
           f"the fitted aggregate source factor); {a.reason}")

    def fig(value: float, unit: str) -> Figure:
        return Figure(value=round(value, 3), unit=unit, source="derived",
                      source_type="derived (arithmetic on the cited figures)", derivation=how)

    return profile.model_copy(update={
        "fp32_gflops": fig(a.shape_fp32_gflops * scale, "GFLOPS"),
        "texel_rate_gtexels": fig(a.shape_texel_rate_gtexels * scale, "GTexel/s"),
        "bandwidth_gbs": fig(a.shape_bandwidth_gbs * scale, "GB/s"),
        "anchor": a.model_copy(update={"scale": round(scale, 4)}),
    })


def anchor(profile: GpuProfile, params: CostParams) -> GpuProfile:
    """Scale the shape rates until the model predicts the anchor result (bisection on log scale;
    FPS rises monotonically with a common scale of every rate)."""
    assert profile.anchor is not None
    target = anchor_target(profile, params)
    ref = reference_workloads()[profile.anchor.benchmark]
    lo, hi = math.log(1e-3), math.log(1e3)
    for _ in range(80):
        mid = 0.5 * (lo + hi)
        fps = benchmark_fps(_scaled(profile, math.exp(mid), target), ref, params)
        lo, hi = (mid, hi) if fps < target else (lo, mid)
    return _scaled(profile, math.exp(0.5 * (lo + hi)), target)


def calibrate_and_write(write: bool = True, loo: bool = True) -> FitReport:
    profiles = [p for p in load_profiles() if p.id != DEFAULT_ID]
    report = calibrate(profiles, loo=loo)
    if not write:
        return report
    refs = reference_workloads()
    save_params(report.params, report.as_dict())
    fitted: dict[str, list[str]] = {}
    for r in report.rows:
        fitted.setdefault(str(r["device"]), [])
        if str(r["benchmark"]) not in fitted[str(r["device"])]:
            fitted[str(r["device"])].append(str(r["benchmark"]))
    for p in load_profiles():
        if p.anchor is not None:
            p = anchor(p, report.params)
        cal = Calibration(
            efficiency=round(report.params.efficiency_of(p), 4),
            arch_key=p.series,
            predicted_fps={
                b: round(benchmark_fps(p, refs[b], report.params), 2) for b in BENCHMARKS
            },
            fitted_benchmarks=sorted(fitted.get(p.id, [])),
        )
        save_profile(p.model_copy(update={"calibration": cal}))
    from simulator import run

    run.clear_caches()
    return report
