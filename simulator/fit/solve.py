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
from dataclasses import dataclass, field

import numpy as np
from scipy.optimize import least_squares

from simulator.fit.model import FACTORS, FULL, GPU_FACTORS, Design, Model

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
# ... and of the CPU factor: where the CPU binds no row its residuals are flat in it, so a search
# started at the base's CPU (x1) never finds a CPU-heavy game (a game at x3 came out x1.0, its
# CPU-bound rows absorbed by the ALU factor)
# (x0.5-32: a SoC-costed row's CPU time is the reference SoC's x its single-core ratio, down to
# x0.2 on a flagship, so a game CPU-bound there is x5-x20 of the reference's default)
_CPU_GRID = np.log(np.geomspace(0.5, 32.0, 7))
_LOCAL_SEARCHES = 3


@dataclass(frozen=True)
class Solution:
    x: np.ndarray  # log factors
    cost: float
    posterior_sd: np.ndarray  # of the log factors
    prior_sd: np.ndarray
    binds: np.ndarray  # (4,) uncensored rows each factor binds at the optimum
    # (4,) the factors the model moves
    free: np.ndarray = field(default_factory=lambda: np.ones(len(FACTORS), dtype=bool))

    @property
    def identified(self) -> np.ndarray:
        """Binds at least one uncensored row and is known to better than half its prior's width
        (for a GPU factor: the shape prior, its width next to the others with no data on it). A
        factor that binds nowhere is only bounded: any value under its kink fits as well. A
        factor the model holds at the base is not identified: nothing was fitted."""
        return self.free & (self.binds > 0) & (self.posterior_sd < IDENTIFIED_BELOW * self.prior_sd)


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
              counts: np.ndarray, model: Model = FULL) -> Callable[[np.ndarray], np.ndarray]:
    """Residuals as a function of the model's free parameters z (x = model.expand @ z)."""
    def f(z: np.ndarray) -> np.ndarray:
        x = model.expand @ z
        return np.concatenate([_data_residuals(d, weights, log_fps, censored, counts, x),
                               _prior_rows(x)])
    return f


def _gpu_starts(model: Model) -> np.ndarray:
    if model.free[:GPU_FACTORS].all() and np.linalg.matrix_rank(model.expand[:GPU_FACTORS]) > 1:
        return _STARTS
    return np.array([[v, v, v, 0.0] for v in _GRID])  # one level: the grid's diagonal


def _grid(d: Design, weights: np.ndarray, log_fps: np.ndarray, censored: np.ndarray,
          counts: np.ndarray, model: Model = FULL) -> tuple[np.ndarray, np.ndarray]:
    """Every start of the GPU grid x the CPU grid, (K * C, 4), and its cost. The GPU times are
    costed once for the K GPU starts; each CPU value only changes the max() with them."""
    gpu_starts = _gpu_starts(model)
    gpu = d.gpu_ms(gpu_starts)  # (K, R, S)
    g = gpu_starts[:, :GPU_FACTORS]
    level = g.mean(axis=1, keepdims=True)
    prior = (((g - level) / SIGMA_SHAPE) ** 2).sum(axis=1) + (level[:, 0] / SIGMA_LEVEL) ** 2
    starts, costs = [], []
    for c in (_CPU_GRID if model.free[GPU_FACTORS] else np.zeros(1)):
        fps = 1000.0 / np.maximum(gpu, (np.exp(c) * d.cpu_ms)[None, :, None])
        pred = (weights * np.minimum(fps, d.cap[:, None])).sum(axis=-1)  # (K, R)
        r = (np.log(pred) - log_fps) / SIGMA_MEAS
        data = np.sqrt(counts) * np.where(censored, np.minimum(r, 0.0), r)
        x = gpu_starts.copy()
        x[:, GPU_FACTORS] = c
        starts.append(x)
        costs.append((data**2).sum(axis=1) + prior + (c / SIGMA_CPU) ** 2)
    return np.concatenate(starts), np.concatenate(costs)


def local_optima(d: Design, weights: np.ndarray, fps: np.ndarray, censored: np.ndarray,
                 counts: np.ndarray | None = None, x0: np.ndarray | None = None,
                 search: bool = True, model: Model = FULL) -> list[Solution]:
    """Every local search's optimum on the rows with nonzero `counts` (bootstrap multiplicities),
    the cheapest first: from the best grid points and from `x0`, or from `x0` alone when not
    `search`."""
    counts = np.ones(len(fps)) if counts is None else np.asarray(counts, dtype=float)
    keep = counts > 0
    sub = d.subset(keep)
    args = (sub, weights[keep], np.log(fps[keep]), censored[keep], counts[keep])
    res = residuals(*args, model=model)
    starts = [] if x0 is None else [np.asarray(x0, dtype=float)]
    if search or x0 is None:
        grid, costs = _grid(*args, model=model)
        # the best starts overall, and the best at each CPU value: the frame cap flattens the
        # cost of a CPU-bound row wherever its CPU time clears the cap, so a coarse grid point a
        # bit off in the GPU factors can rank a CPU value far from the optimum first
        best = set(np.argsort(costs)[:_LOCAL_SEARCHES].tolist())
        per_cpu = len(_gpu_starts(model))
        best |= {c * per_cpu + int(np.argmin(costs[c * per_cpu:(c + 1) * per_cpu]))
                 for c in range(len(grid) // per_cpu)}
        starts += [grid[i] for i in sorted(best)]
    # each start as the model's parameters (the least-squares projection onto its subspace)
    pinv = np.linalg.pinv(model.expand)
    found = sorted((least_squares(res, pinv @ s0, bounds=_LOG_BOUNDS, method="trf",
                                  diff_step=1e-4) for s0 in starts), key=lambda o: o.cost)
    out = []
    for o in found:
        x = model.expand @ o.x
        if any(np.allclose(x, s.x, atol=1e-3) for s in out):
            continue  # two starts, one optimum
        jtj = o.jac.T @ o.jac
        try:
            cov_z = np.linalg.inv(jtj)
        except np.linalg.LinAlgError:
            cov_z = np.linalg.pinv(jtj)
        cov = model.expand @ cov_z @ model.expand.T
        binds = sub.binding_rows(x, weights[keep])[~censored[keep]].sum(axis=0)
        out.append(Solution(x, float(2.0 * o.cost), np.sqrt(np.abs(np.diag(cov))), _prior_sd(),
                            binds, model.free))
    return out


def solve(d: Design, weights: np.ndarray, fps: np.ndarray, censored: np.ndarray,
          counts: np.ndarray | None = None, x0: np.ndarray | None = None,
          search: bool = True, model: Model = FULL) -> Solution:
    """The cheapest of `local_optima`."""
    return local_optima(d, weights, fps, censored, counts, x0, search, model)[0]


@dataclass(frozen=True)
class Bootstrap:
    x: np.ndarray  # (B, 4) log factors of each refit
    identified: np.ndarray  # (B, 4) whether each refit's data identify each factor
    gpus: np.ndarray  # (B,) distinct GPUs each resample holds


def bootstrap(d: Design, weights: np.ndarray, fps: np.ndarray, censored: np.ndarray,
              groups: np.ndarray, x0: np.ndarray, samples: int, seed: int,
              progress: Callable[[int], None] | None = None, model: Model = FULL) -> Bootstrap:
    """Refits on `samples` resamplings of the GPUs (with replacement), each drawn GPU bringing all
    its rows: a cluster bootstrap. A GPU's rows share its profile's error (one set of rates for
    every phone and figure on it), so they are not independent draws; resampling rows one by one
    would count one GPU's several figures as that many confirmations and give intervals far too
    narrow (Genshin: texture [17.0, 19.0] by rows, where refitting without one GPU gives x6.2).
    `groups` (R,) is each row's GPU index."""
    rng = np.random.default_rng(seed)
    groups = np.asarray(groups)
    n_groups = int(groups.max()) + 1 if len(groups) else 0
    xs, ids, n_gpus = [], [], []
    for _ in range(samples):
        drawn = np.bincount(rng.integers(0, n_groups, n_groups), minlength=n_groups)
        counts = drawn[groups].astype(float)
        s = solve(d, weights, fps, censored, counts, x0=x0, model=model)
        xs.append(s.x)
        ids.append(s.identified)
        n_gpus.append(int((drawn > 0).sum()))
        if progress is not None:
            progress(1)
    shape = (samples, len(FACTORS))
    return Bootstrap(np.array(xs).reshape(shape), np.array(ids, dtype=bool).reshape(shape),
                     np.array(n_gpus, dtype=int))
