"""The fit: regularised, censored least squares on log FPS, leave-one-GPU-out, and a bootstrap.

Residual of a measured row: (log predicted - log measured) / SIGMA_MEAS. A censored row (at its
frame cap) is a bound: only a prediction *below* it costs anything (a one-sided residual), so
"at least 60" never pulls the game toward exactly 60.

Priors (the regularisation toward the base, see `model`): each GPU factor's log-deviation from the
three's mean ~ N(0, SIGMA_SHAPE) (the base's balance of ALU, texture and DRAM work), their mean
~ N(0, SIGMA_LEVEL) (weak: how much heavier the game is, is the data's to say), log cpu ~
N(0, SIGMA_CPU). A factor counts as *identified* when it binds some uncensored row and the data
shrink its standard deviation under half its prior's (Gauss-Newton covariance at the optimum).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
from scipy.optimize import least_squares

from simulator.fit.model import FACTORS, GPU_FACTORS, Design

SIGMA_MEAS = 0.10  # per-row scatter in log FPS: same GPU, other phone, firmware, route (5-15 %)
SIGMA_SHAPE = 0.5
SIGMA_LEVEL = 3.0
SIGMA_CPU = 0.5
IDENTIFIED_BELOW = 0.5  # posterior sd / prior sd
_LOG_BOUNDS = (np.log(1e-3), np.log(1e4))
# starting points: every balance of the three GPU limits on a coarse log grid (the roofline's
# max() and the cap make the cost piecewise flat, so a local search alone stalls where it starts)
_GRID = np.log(np.geomspace(0.03, 300.0, 11))
_STARTS = np.array([[a, t, m, 0.0] for a in _GRID for t in _GRID for m in _GRID])
_LOCAL_SEARCHES = 3


@dataclass(frozen=True)
class Solution:
    x: np.ndarray  # log factors
    cost: float
    posterior_sd: np.ndarray  # of the log factors
    prior_sd: np.ndarray
    binds: np.ndarray  # (4,) uncensored rows each factor binds at the optimum

    @property
    def identified(self) -> np.ndarray:
        """Binds at least one uncensored row and is known to better than half its prior's width
        (for a GPU factor: the shape prior, its width next to the others with no data on it). A
        factor that binds nowhere is only bounded: any value under its kink fits as well."""
        return (self.binds > 0) & (self.posterior_sd < IDENTIFIED_BELOW * self.prior_sd)


def _prior_rows(x: np.ndarray) -> np.ndarray:
    g = x[:GPU_FACTORS]
    level = g.mean()
    return np.concatenate([(g - level) / SIGMA_SHAPE, [level / SIGMA_LEVEL],
                           [x[GPU_FACTORS] / SIGMA_CPU]])


def _prior_sd() -> np.ndarray:
    return np.array([SIGMA_SHAPE] * GPU_FACTORS + [SIGMA_CPU])


def _data_residuals(d: Design, weights: np.ndarray, log_fps: np.ndarray, censored: np.ndarray,
                    counts: np.ndarray, x: np.ndarray) -> np.ndarray:
    r = (np.log(d.predict(x, weights)) - log_fps) / SIGMA_MEAS
    return np.sqrt(counts) * np.where(censored, np.minimum(r, 0.0), r)


def residuals(d: Design, weights: np.ndarray, log_fps: np.ndarray, censored: np.ndarray,
              counts: np.ndarray) -> Callable[[np.ndarray], np.ndarray]:
    def f(x: np.ndarray) -> np.ndarray:
        return np.concatenate([_data_residuals(d, weights, log_fps, censored, counts, x),
                               _prior_rows(x)])
    return f


def _grid_costs(d: Design, weights: np.ndarray, log_fps: np.ndarray, censored: np.ndarray,
                counts: np.ndarray) -> np.ndarray:
    data = _data_residuals(d, weights, log_fps, censored, counts, _STARTS)  # (K, R)
    g = _STARTS[:, :GPU_FACTORS]
    level = g.mean(axis=1, keepdims=True)
    prior = (((g - level) / SIGMA_SHAPE) ** 2).sum(axis=1) + (level[:, 0] / SIGMA_LEVEL) ** 2
    return (data**2).sum(axis=1) + prior


def solve(d: Design, weights: np.ndarray, fps: np.ndarray, censored: np.ndarray,
          counts: np.ndarray | None = None, x0: np.ndarray | None = None,
          search: bool = True) -> Solution:
    """Fit the log factors to the rows with nonzero `counts` (bootstrap multiplicities): local
    searches from the best grid points and from `x0`, or from `x0` alone when not `search`."""
    counts = np.ones(len(fps)) if counts is None else np.asarray(counts, dtype=float)
    keep = counts > 0
    sub = d.subset(keep)
    args = (sub, weights[keep], np.log(fps[keep]), censored[keep], counts[keep])
    res = residuals(*args)
    starts = [] if x0 is None else [np.asarray(x0, dtype=float)]
    if search or x0 is None:
        starts += list(_STARTS[np.argsort(_grid_costs(*args))[:_LOCAL_SEARCHES]])
    out = min((least_squares(res, s0, bounds=_LOG_BOUNDS, method="trf", diff_step=1e-4)
               for s0 in starts), key=lambda o: o.cost)
    jtj = out.jac.T @ out.jac
    try:
        cov = np.linalg.inv(jtj)
    except np.linalg.LinAlgError:
        cov = np.linalg.pinv(jtj)
    binds = sub.binding_rows(out.x, weights[keep])[~censored[keep]].sum(axis=0)
    return Solution(out.x, float(2.0 * out.cost), np.sqrt(np.abs(np.diag(cov))), _prior_sd(),
                    binds)


def bootstrap(d: Design, weights: np.ndarray, fps: np.ndarray, censored: np.ndarray,
              x0: np.ndarray, samples: int, seed: int,
              progress: Callable[[int], None] | None = None) -> np.ndarray:
    """Log factors refitted on `samples` resamplings of the rows (with replacement), (B, 4)."""
    rng = np.random.default_rng(seed)
    n = len(fps)
    out = []
    for _ in range(samples):
        counts = np.bincount(rng.integers(0, n, n), minlength=n)
        out.append(solve(d, weights, fps, censored, counts, x0=x0).x)
        if progress is not None:
            progress(1)
    return np.array(out).reshape(samples, len(FACTORS))
