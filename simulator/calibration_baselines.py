"""The naive predictors a calibrated cost model must beat, on the calibration's own fitting points,
left one point out as the model is (`calibration.calibrate`):

- `gflops`: FPS proportional to the GPU's peak FP32 GFLOPS, one scale per benchmark and one
  factor for the aggregator source (log FPS = log GFLOPS + c_benchmark + d_source);
- `loglinear`: log FPS linear in the logs of the three peak rates (FP32 GFLOPS, texel rate, DRAM
  bandwidth), one intercept per benchmark and one per source.

Both are ordinary least squares on log FPS, every point weighing the same (the guess a user would
try first; `weighted=True` uses the model's point weights instead: 19.6 / 84.6 % and 14.6 / 66.3 %
median / max today, against 19.9 / 91.6 and 14.5 / 70.2 unweighted), refitted without each point to
predict it.
"""

from __future__ import annotations

import numpy as np

from simulator.calibration import BENCHMARKS, SOURCES, Point

NAMES = ("gflops", "loglinear")
LABELS = {"gflops": "FPS proportional to FP32 GFLOPS (a scale per benchmark and source)",
          "loglinear": "log-linear on the three peak rates (GFLOPS, texel rate, bandwidth)"}


def _design(points: list[Point], rates: bool) -> tuple[np.ndarray, np.ndarray]:
    """(X, offset): intercept columns per benchmark and for the aggregate source, and (loglinear)
    the three log rates; the offset is log GFLOPS for `gflops`."""
    n = len(points)
    cols = [np.array([pt.benchmark == b for pt in points], dtype=float) for b in BENCHMARKS]
    cols.append(np.array([pt.source == SOURCES[1] for pt in points], dtype=float))
    logs = np.log([[pt.profile.fp32_gflops.value, pt.profile.texel_rate_gtexels.value,
                    pt.profile.bandwidth_gbs.value] for pt in points]).reshape(n, 3)
    if rates:
        cols += [logs[:, 0], logs[:, 1], logs[:, 2]]
        return np.stack(cols, axis=1), np.zeros(n)
    return np.stack(cols, axis=1), logs[:, 0]


def _fit_predict(x: np.ndarray, off: np.ndarray, y: np.ndarray, w: np.ndarray,
                 train: np.ndarray, test: np.ndarray) -> np.ndarray:
    sw = np.sqrt(w[train])[:, None]
    beta, *_ = np.linalg.lstsq(x[train] * sw, (y[train] - off[train]) * sw[:, 0], rcond=None)
    return x[test] @ beta + off[test]


def leave_one_out(points: list[Point], name: str, weighted: bool = False) -> np.ndarray:
    """Each point's predicted FPS by the baseline refitted without it."""
    x, off = _design(points, rates=name == "loglinear")
    y = np.log([pt.fps for pt in points])
    w = np.array([pt.weight if weighted else 1.0 for pt in points])
    every = np.arange(len(points))
    out = np.empty(len(points))
    for i in every:
        out[i] = float(np.exp(_fit_predict(x, off, y, w, np.delete(every, i), np.array([i]))[0]))
    return out


def summary(points: list[Point], preds: np.ndarray) -> dict[str, float]:
    errs = np.abs(preds / np.array([pt.fps for pt in points]) - 1.0) * 100.0
    return {"median_abs_err_pct": round(float(np.median(errs)), 1),
            "max_abs_err_pct": round(float(np.max(errs)), 1)}
