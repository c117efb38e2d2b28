"""`fidelity calibrate`: fit, then write the global parameters and each profile's calibration."""

from __future__ import annotations

from device_profiles.model import Calibration
from device_profiles.store import DEFAULT_ID, load_profiles, save_profile
from simulator.calibration import BENCHMARKS, FitReport, calibrate
from simulator.cost_model import benchmark_fps, save_params
from simulator.workload import reference_workloads


def calibrate_and_write(write: bool = True, loo: bool = True) -> FitReport:
    profiles = [p for p in load_profiles() if p.id != DEFAULT_ID]
    report = calibrate(profiles, loo=loo)
    if not write:
        return report
    refs = reference_workloads()
    save_params(report.params, report.as_dict())
    fitted: dict[str, list[str]] = {}
    for r in report.rows:
        fitted.setdefault(str(r["device"]), []).append(str(r["benchmark"]))
    for p in load_profiles():
        cal = Calibration(
            efficiency=round(report.params.series_efficiency(p.series), 4),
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
