"""Two-sample statistics on per-install values (each install is one unit, however much it plays).

- `proportions`: the difference of two shares of installs. The test statistic uses the pooled
  standard error (the null says the arms share one rate, and it stays finite when both arms are at
  0 % or 100 %); the interval uses the Agresti-Caffo standard error (one success and one failure
  added to each arm), which keeps its coverage near 0 % and 100 % where the Wald interval collapses.
- `trimmed`: Yuen's test of the difference of 20 % trimmed means with the Welch-style standard error
  from winsorized variances (Yuen 1974; Wilcox, "Introduction to Robust Estimation", 5.3). Robust
  to outliers: the top and bottom `trim` of each arm are cut, so a few absurd installs cannot move
  it, and it still estimates a location shift (which a rank test does not, on skewed data). Its
  statistic is t-distributed with Welch-Satterthwaite degrees of freedom; `Difference.z` maps it to
  the normal scale (the z with the same tail probability), so that a sequential boundary, which is a
  normal quantile, is not crossed more often than planned by small arms.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

# scipy.special's normal and Student t functions, which scipy.stats' norm and t call (the same
# numbers): importing scipy.stats cost every server worker and CLI call 0.4 s before its first
# rollout statistic
from scipy.special import ndtr, ndtri, stdtr, stdtrit


@dataclass(frozen=True)
class Difference:
    """canary - control, with its standard error for intervals and, under the null of no
    difference, for tests (`se_null`)."""

    control: float
    canary: float
    effect: float
    se: float
    se_null: float
    df: float = math.inf  # degrees of freedom of (effect - shift) / se; inf: normal

    def z(self, shift: float = 0.0, null_se: bool = False) -> float:
        """(effect - shift) / se on the normal scale; +-inf when there is no spread and the effect
        is not the shift."""
        se = self.se_null if null_se else self.se
        d = self.effect - shift
        if se <= 0.0:
            return 0.0 if abs(d) < 1e-12 else math.copysign(math.inf, d)
        t = d / se
        if math.isinf(self.df):
            return t
        # the normal quantile of the same tail (the smaller tail, for precision far out)
        return float(ndtri(stdtr(self.df, t)) if t < 0 else -ndtri(stdtr(self.df, -t)))

    def t_quantile(self, z: float) -> float:
        """The multiple of `se` with the tail probability of normal `z` (for intervals)."""
        if math.isinf(self.df) or not math.isfinite(z):
            return z
        return float(-stdtrit(self.df, ndtr(-z)))


def proportions(k_control: int, n_control: int, k_canary: int, n_canary: int) -> Difference:
    if n_control <= 0 or n_canary <= 0:
        raise ValueError("both arms need installs")
    p0, p1 = k_control / n_control, k_canary / n_canary
    pooled = (k_control + k_canary) / (n_control + n_canary)
    se_null = math.sqrt(pooled * (1.0 - pooled) * (1.0 / n_control + 1.0 / n_canary))
    a0, a1 = (k_control + 1) / (n_control + 2), (k_canary + 1) / (n_canary + 2)
    se = math.sqrt(a0 * (1.0 - a0) / (n_control + 2) + a1 * (1.0 - a1) / (n_canary + 2))
    return Difference(p0, p1, p1 - p0, se, se_null)


def trimmed_mean(x: np.ndarray, trim: float = 0.2) -> float:
    xs = np.sort(np.asarray(x, dtype=float))
    g = math.floor(trim * len(xs))
    return float(xs[g:len(xs) - g].mean())


def _yuen_part(x: np.ndarray, trim: float) -> tuple[float, float, int]:
    """(trimmed mean, squared standard error, values left after trimming) of one arm."""
    xs = np.sort(np.asarray(x, dtype=float))
    n = len(xs)
    g = math.floor(trim * n)
    h = n - 2 * g
    if h < 2:
        raise ValueError(f"{n} values leave fewer than 2 after trimming {trim:.0%} at each end")
    tm = float(xs[g:n - g].mean())
    w = np.clip(xs, xs[g], xs[n - g - 1])  # winsorized
    return tm, float(np.var(w, ddof=1) * (n - 1) / (h * (h - 1))), h


def trimmed(control: np.ndarray, canary: np.ndarray, trim: float = 0.2) -> Difference:
    """Yuen's difference of trimmed means (canary - control); NaNs (no value) are left out."""
    c0 = np.asarray(control, dtype=float)
    c1 = np.asarray(canary, dtype=float)
    c0, c1 = c0[~np.isnan(c0)], c1[~np.isnan(c1)]
    m0, v0, h0 = _yuen_part(c0, trim)
    m1, v1, h1 = _yuen_part(c1, trim)
    se = math.sqrt(v0 + v1)
    den = v0 * v0 / (h0 - 1) + v1 * v1 / (h1 - 1)
    df = (v0 + v1) ** 2 / den if den > 0 else math.inf
    return Difference(m0, m1, m1 - m0, se, se, df)
