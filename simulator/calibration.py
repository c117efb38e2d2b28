"""Calibration of the cost model against published GFXBench results.

Model: predicted FPS of benchmark b on GPU g = 1 / (s_b * T_b(g; u_alu, u_tex, u_bw, d, e_series(g))),
where T_b is the roofline time of b's reference workload (simulator/data/reference_workloads.toml).
Fitted by weighted least squares on log FPS: four global parameters (ALU, texture and bandwidth
utilisation, per-draw overhead), one scale per benchmark, and one efficiency per architecture
series. Weak log-normal priors keep unidentified parameters (a series with no benchmark) at their
prior, so every profile with specs still gets a prediction.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from scipy.optimize import least_squares

from device_profiles.model import GpuProfile
from simulator.cost_model import CostParams, benchmark_fps
from simulator.workload import reference_workloads

BENCHMARKS = ("manhattan30", "manhattan31", "trex")
# prior centre and log-sigma of each global parameter
_GLOBAL_PRIORS = {
    "alu_util": (0.6, 0.5),
    "tex_util": (0.7, 0.5),
    "bw_util": (0.7, 0.5),
    "draw_us": (1.0, 1.0),
}
_SCALE_PRIOR_SIGMA = 0.7
_EFF_PRIOR_SIGMA = 2.0  # weak: a series with data is fitted by its data


@dataclass(frozen=True)
class Point:
    profile: GpuProfile
    benchmark: str
    fps: float  # weighted geometric mean of the profile's published results
    weight: float
    rows: int


def dataset(profiles: list[GpuProfile]) -> list[Point]:
    points = []
    for p in profiles:
        for b in BENCHMARKS:
            rows = [r for r in p.benchmarks if r.benchmark == b and r.weight > 0]
            if not rows:
                continue
            w = np.array([r.weight for r in rows])
            logs = np.log([r.fps for r in rows])
            fps = float(np.exp(np.sum(w * logs) / np.sum(w)))
            points.append(Point(p, b, fps, float(w.max()), len(rows)))
    return points


class _Layout:
    def __init__(self, series: list[str]) -> None:
        self.globals = list(_GLOBAL_PRIORS)
        self.series = series
        self.n = len(self.globals) + len(BENCHMARKS) + len(series)

    def params(self, theta: np.ndarray) -> CostParams:
        g = dict(zip(self.globals, np.exp(theta[: len(self.globals)]), strict=True))
        o = len(self.globals)
        scale = dict(zip(BENCHMARKS, np.exp(theta[o : o + len(BENCHMARKS)]), strict=True))
        o += len(BENCHMARKS)
        eff = dict(zip(self.series, np.exp(theta[o:]), strict=True))
        return CostParams(
            alu_util=float(g["alu_util"]),
            tex_util=float(g["tex_util"]),
            bw_util=float(g["bw_util"]),
            draw_us=float(g["draw_us"]),
            efficiency={k: float(v) for k, v in eff.items()},
            bench_scale={k: float(v) for k, v in scale.items()},
        )

    def theta0(self) -> np.ndarray:
        g = [math.log(c) for c, _ in _GLOBAL_PRIORS.values()]
        return np.array(g + [0.0] * (len(BENCHMARKS) + len(self.series)))

    def prior_residuals(self, theta: np.ndarray) -> np.ndarray:
        sig = [s for _, s in _GLOBAL_PRIORS.values()]
        sig += [_SCALE_PRIOR_SIGMA] * len(BENCHMARKS) + [_EFF_PRIOR_SIGMA] * len(self.series)
        return (theta - self.theta0()) / np.array(sig)


def fit(points: list[Point], series: list[str]) -> CostParams:
    layout = _Layout(series)
    refs = reference_workloads()

    def residuals(theta: np.ndarray) -> np.ndarray:
        params = layout.params(theta)
        r = [
            math.sqrt(pt.weight)
            * (math.log(benchmark_fps(pt.profile, refs[pt.benchmark], params)) - math.log(pt.fps))
            for pt in points
        ]
        return np.concatenate([np.array(r), layout.prior_residuals(theta)])

    sol = least_squares(residuals, layout.theta0(), method="trf", x_scale=1.0, xtol=1e-10)
    return layout.params(sol.x)


@dataclass(frozen=True)
class FitReport:
    params: CostParams
    rows: list[dict[str, object]]  # per point: device, benchmark, published, predicted, errors
    median_abs_err: float
    median_abs_err_loo: float

    def as_dict(self) -> dict[str, object]:
        return {
            "median_abs_err_pct": round(self.median_abs_err * 100, 2),
            "median_abs_err_loo_pct": round(self.median_abs_err_loo * 100, 2),
            "points": len(self.rows),
        }


def calibrate(profiles: list[GpuProfile], loo: bool = True) -> FitReport:
    """Fit on every published point; with `loo`, refit once per point without it."""
    points = dataset(profiles)
    series = sorted({p.series for p in profiles})
    params = fit(points, series)
    refs = reference_workloads()
    rows: list[dict[str, object]] = []
    errs, loo_errs = [], []
    for i, pt in enumerate(points):
        pred = benchmark_fps(pt.profile, refs[pt.benchmark], params)
        err = pred / pt.fps - 1.0
        row: dict[str, object] = {
            "device": pt.profile.id,
            "benchmark": pt.benchmark,
            "published_fps": round(pt.fps, 2),
            "predicted_fps": round(pred, 2),
            "error_pct": round(err * 100, 1),
            "results": pt.rows,
        }
        errs.append(abs(err))
        if loo:
            held = fit(points[:i] + points[i + 1 :], series)
            pred_loo = benchmark_fps(pt.profile, refs[pt.benchmark], held)
            e_loo = pred_loo / pt.fps - 1.0
            row["loo_predicted_fps"] = round(pred_loo, 2)
            row["loo_error_pct"] = round(e_loo * 100, 1)
            loo_errs.append(abs(e_loo))
        rows.append(row)
    return FitReport(
        params=params,
        rows=rows,
        median_abs_err=float(np.median(errs)) if errs else float("nan"),
        median_abs_err_loo=float(np.median(loo_errs)) if loo_errs else float("nan"),
    )
