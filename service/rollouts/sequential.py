"""Group-sequential boundaries by alpha spending (Lan & DeMets 1983), one-sided.

A rollout is looked at repeatedly (every policy run), and a test repeated at a fixed level would
reject far more often than its level. The plan fixes an error budget `alpha` and a spending
function alpha(t) of the information fraction t in (0, 1]; at the k-th look, taken at fraction t_k,
the boundary b_k is the z value such that

    P(Z_1 < b_1, ..., Z_{k-1} < b_{k-1}, Z_k >= b_k) = alpha(t_k) - alpha(t_{k-1})

under the null, where Z_k = W(t_k) / sqrt(t_k) for a standard Brownian motion W (the canonical joint
distribution of a sequence of z statistics on accumulating data). The probability is computed by
numerical integration of the density of W over the continuation region, look by look (Armitage,
McPherson & Rowe 1969; Jennison & Turnbull, "Group Sequential Methods", ch. 19). The looks need not
be planned ahead: the fractions are those actually observed, so a skipped look costs nothing, and
the final look (the plan's horizon or deadline) spends whatever is left.

Spending functions: O'Brien-Fleming type, alpha(t) = 2 - 2 Phi(z_{1-alpha/2} / sqrt(t)) (spends
almost nothing early: stopping early needs overwhelming evidence), and Pocock type,
alpha(t) = alpha ln(1 + (e - 1) t) (spends evenly: earlier stops, a higher final boundary).
"""

from __future__ import annotations

import itertools
import math
from collections.abc import Sequence
from functools import lru_cache
from typing import Literal

import numpy as np

# scipy.special's normal functions (what scipy.stats.norm calls) and brentq imported where used:
# scipy.stats and scipy.optimize cost every server worker and CLI call 0.8 s of import otherwise
from scipy.special import ndtr, ndtri

Spending = Literal["obrien-fleming", "pocock"]
NO_BOUNDARY = math.inf  # a look that spends nothing cannot reject
_GRID = 481  # points per look: within 1e-3 of the published tables (tests/test_rollouts_core.py)
_SQRT_2PI = math.sqrt(2.0 * math.pi)
_LOW_SD = 8.0  # the continuation region is cut at -8 standard deviations (mass < 1e-15)


def spent(t: float, alpha: float, kind: Spending) -> float:
    """Cumulative alpha spent by information fraction `t` (clipped to [0, 1])."""
    t = min(max(t, 0.0), 1.0)
    if t <= 0.0:
        return 0.0
    if kind == "obrien-fleming":
        return float(2.0 - 2.0 * ndtr(ndtri(1.0 - alpha / 2.0) / math.sqrt(t)))
    if kind == "pocock":
        return float(alpha * math.log(1.0 + (math.e - 1.0) * t))
    raise ValueError(f"unknown spending function {kind!r}")


def boundaries(fractions: Sequence[float], alpha: float, kind: Spending = "obrien-fleming",
               final: bool = False) -> list[float]:
    """The z boundary of each look taken at `fractions` (increasing, in (0, 1]). With `final`, the
    last look spends everything left of `alpha` (a deadline reached before the horizon)."""
    return list(_boundaries(tuple(round(float(t), 9) for t in fractions), float(alpha), kind, final))


@lru_cache(maxsize=512)
def _boundaries(ts: tuple[float, ...], alpha: float, kind: Spending, final: bool) -> tuple[float, ...]:
    from scipy.optimize import brentq

    if not 0.0 < alpha < 1.0:
        raise ValueError(f"alpha must be in (0, 1), got {alpha}")
    if any(not 0.0 < t <= 1.0 for t in ts) or any(b <= a for a, b in itertools.pairwise(ts)):
        raise ValueError(f"information fractions must increase within (0, 1], got {list(ts)}")
    out: list[float] = []
    grid: np.ndarray | None = None  # W values of the continuation region at the previous look
    dens: np.ndarray | None = None  # density of W there, times the quadrature weights
    t_prev, a_prev = 0.0, 0.0
    for k, t in enumerate(ts):
        a_now = alpha if (final and k == len(ts) - 1) else spent(t, alpha, kind)
        step = a_now - a_prev
        sd_t, sd_step = math.sqrt(t), math.sqrt(t - t_prev)

        def cross(b: float, grid: np.ndarray | None = grid, dens: np.ndarray | None = dens,
                  sd_t: float = sd_t, sd_step: float = sd_step) -> float:
            if grid is None or dens is None:
                return float(ndtr(-b))
            return float(np.sum(dens * ndtr((grid - b * sd_t) / sd_step)))

        if step <= 1e-15:
            b = NO_BOUNDARY
        else:
            b = float(brentq(lambda x, step=step: cross(x) - step, -10.0, 40.0, xtol=1e-7))
        out.append(b)
        # the density of W(t) on the continuation region {W(t) < b sqrt(t)}
        hi = min(b, 12.0) * sd_t
        new = np.linspace(-_LOW_SD * sd_t, hi, _GRID)
        w = np.full(_GRID, new[1] - new[0])
        w[0] = w[-1] = w[0] / 2.0  # trapezoid weights
        if grid is None or dens is None:
            f = _pdf(new / sd_t) / sd_t
        else:
            f = _pdf((new[:, None] - grid[None, :]) / sd_step) @ dens / sd_step
        grid, dens = new, f * w
        t_prev, a_prev = t, a_now
    return tuple(out)


def _pdf(x: np.ndarray) -> np.ndarray:
    return np.exp(-0.5 * x * x) / _SQRT_2PI


def nominal_p(z: float) -> float:
    """One-sided fixed-sample p-value of `z` (reported beside the boundary, not used to decide)."""
    return float(ndtr(-z))
