"""The per-year trend's prior, chosen without the points that judge it.

The calibration's leave-one-out error judges the model on its fitting points; a prior chosen while
looking at that error is fitted to those points too (the trend's log-sigma 0.2 was, and with 0.5
the leave-one-out max breaks its 40 % target). So the prior is chosen by a rule, and the rule is
judged by nested cross-validation:

- the rule (`choose_trend_sigma`): an INNER_FOLDS-fold cross-validation on the points it is given
  (folds by point order, every INNER_FOLDS-th point) gives each of TREND_SIGMAS a median |error|;
  the tightest prior whose median is within the standard error of its difference from the best
  (points resampled, SE_SAMPLES times) is chosen: the one-standard-error rule, the parsimony rule
  `workload fit` chooses its models by (a tighter prior is the simpler model, and the medians of
  the looser ones differ by less than their noise);
- its honest error (`nested_loo`): each point held out, the rule applied to the other points only,
  the calibration refitted on them with the sigma it chose, the held-out point predicted.

The shipped fit uses the rule on every point (`simulator.calibration.TREND_PRIOR_SIGMA` must be
what it chooses: a test checks it); the nested figure, not the plain leave-one-out one, is the
error to expect of a point the prior never saw.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from device_profiles.model import GpuProfile
from simulator.calibration import _Design, _families, _Layout, _solve, dataset

TREND_SIGMAS = (1e-6, 0.1, 0.2, 0.5, 1.0)
INNER_FOLDS = 5
SE_SAMPLES = 500


@dataclass(frozen=True)
class _Problem:
    design: _Design
    layouts: dict[float, _Layout]
    fps: np.ndarray

    def predict(self, sigma: float, train: np.ndarray, test: np.ndarray) -> np.ndarray:
        lay = self.layouts[sigma]
        theta = _solve(self.design, lay, train, lay.theta0())
        return np.exp(self.design.log_pred(lay, theta, test))


def _problem(profiles: list[GpuProfile]) -> _Problem:
    points = dataset(profiles)
    series = sorted({p.series for p in profiles})
    fam = _families(profiles)
    return _Problem(_Design(points, series), {s: _Layout(series, fam, s) for s in TREND_SIGMAS},
                    np.array([pt.fps for pt in points]))


def _cv_errors(pb: _Problem, idx: np.ndarray) -> dict[float, np.ndarray]:
    """|error| % of each point of `idx` in the INNER_FOLDS-fold cross-validation on `idx`, per
    sigma (in the order of `idx`'s folds)."""
    folds = [idx[k::INNER_FOLDS] for k in range(INNER_FOLDS)]
    out = {}
    for s in TREND_SIGMAS:
        errs = []
        for f in folds:
            train = np.setdiff1d(idx, f)
            errs.append(np.abs(pb.predict(s, train, f) / pb.fps[f] - 1.0) * 100.0)
        out[s] = np.concatenate(errs)
    return out


def _pick(errs: dict[float, np.ndarray], seed: int = 0) -> float:
    """The one-standard-error rule (module doc) on paired CV errors."""
    med = {s: float(np.median(e)) for s, e in errs.items()}
    best = min(TREND_SIGMAS, key=lambda s: (med[s], s))
    rng = np.random.default_rng(seed)
    n = len(errs[best])
    draws = rng.integers(0, n, (SE_SAMPLES, n))
    for s in TREND_SIGMAS:  # tightest first
        if s == best:
            return s
        diff = np.median(errs[s][draws], axis=1) - np.median(errs[best][draws], axis=1)
        if med[s] - med[best] <= float(np.std(diff, ddof=1)):
            return s
    return best


def choose_trend_sigma(profiles: list[GpuProfile]) -> tuple[float, dict[float, float]]:
    """The rule on every fitting point: the sigma it chooses and each sigma's CV median |error| %."""
    pb = _problem(profiles)
    errs = _cv_errors(pb, np.arange(len(pb.fps)))
    return _pick(errs), {s: float(np.median(e)) for s, e in errs.items()}


@dataclass(frozen=True)
class NestedResult:
    predicted: np.ndarray  # (points,) each point by the calibration without it, at its chosen sigma
    chosen: np.ndarray  # (points,) the sigma the rule chose without it
    published: np.ndarray

    @property
    def errors_pct(self) -> np.ndarray:
        return (self.predicted / self.published - 1.0) * 100.0

    def summary(self) -> dict[str, object]:
        e = np.abs(self.errors_pct)
        values, counts = np.unique(self.chosen, return_counts=True)
        return {"points": len(e), "median_abs_err_pct": round(float(np.median(e)), 1),
                "max_abs_err_pct": round(float(e.max()), 1),
                "chosen_sigma": {f"{v:g}": int(c) for v, c in zip(values, counts, strict=True)}}


def nested_loo(profiles: list[GpuProfile]) -> NestedResult:
    """Outer leave-one-out around the rule (module doc): INNER_FOLDS x len(TREND_SIGMAS) + 1
    refits per point."""
    pb = _problem(profiles)
    every = np.arange(len(pb.fps))
    pred, chosen = np.empty(len(every)), np.empty(len(every))
    for i in every:
        rest = np.delete(every, i)
        s = _pick(_cv_errors(pb, rest))
        chosen[i] = s
        pred[i] = pb.predict(s, rest, np.array([i]))[0]
    return NestedResult(pred, chosen, pb.fps)
