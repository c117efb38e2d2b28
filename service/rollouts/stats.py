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

Both take per-install weights (a rollout's tenure weights): a share is then the weighted share
over Kish's effective number of installs, (sum w)^2 / sum w^2, and a trimmed mean trims `trim`
of each arm's weight at each end. Equal weights give the unweighted statistics exactly.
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


def proportions(k_control: float, n_control: float, k_canary: float, n_canary: float) -> Difference:
    """`k` of `n` in each arm; `k` may be fractional (a sum of per-install shares in [0, 1]: the
    binomial variance p(1 - p) bounds the variance of any values in [0, 1] with mean p, so the
    test stays valid, conservatively)."""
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


def _equal(w: np.ndarray | None) -> bool:
    return w is None or len(w) == 0 or bool(np.all(w == w[0]))


def kish(w: np.ndarray) -> float:
    """Effective number of units of weights `w` (n when they are equal)."""
    if _equal(w):
        return float(len(w))
    return float(w.sum()) ** 2 / float(np.square(w).sum())


def weighted_proportions(x0: np.ndarray, w0: np.ndarray | None, x1: np.ndarray, w1: np.ndarray | None
                         ) -> Difference:
    """`proportions` of per-install values in [0, 1] (booleans, or shares of sessions) with
    per-install weights (None: 1 each)."""
    if _equal(w0) and _equal(w1):
        return proportions(float(np.sum(x0)), len(x0), float(np.sum(x1)), len(x1))
    parts = []
    for x, w in ((x0, w0), (x1, w1)):
        ww = np.ones(len(x)) if w is None else np.asarray(w, dtype=float)
        n = kish(ww)
        parts += [float((ww * np.asarray(x, dtype=float)).sum() / ww.sum()) * n, n]
    return proportions(*parts)  # type: ignore[arg-type]


def _weighted_yuen_part(x: np.ndarray, w: np.ndarray, trim: float) -> tuple[float, float, float]:
    """`_yuen_part` with weights: `trim` of the arm's weight cut at each end, winsorized at the cut
    values, Kish's effective n in place of n."""
    order = np.argsort(x, kind="stable")
    xs, ws = x[order], w[order]
    total = float(ws.sum())
    n = kish(ws)
    h = n * (1.0 - 2.0 * trim)
    if h < 2:
        raise ValueError(f"{n:.1f} effective values leave fewer than 2 after trimming {trim:.0%} at each end")
    cum = np.cumsum(ws)
    lo, hi = trim * total, (1.0 - trim) * total
    mass = np.clip(np.minimum(cum, hi) - np.maximum(cum - ws, lo), 0.0, None)
    tm = float((mass * xs).sum() / mass.sum())
    lv = xs[int(np.searchsorted(cum, lo, side="right"))] if lo > 0 else xs[0]
    uv = xs[min(int(np.searchsorted(cum, hi, side="left")), len(xs) - 1)]
    win = np.clip(xs, lv, uv)
    mean = float((ws * win).sum() / total)
    var = float((ws * (win - mean) ** 2).sum() / total) * n / (n - 1)
    return tm, var * (n - 1) / (h * (h - 1)), h


def weighted_trimmed(control: np.ndarray, canary: np.ndarray, trim: float = 0.2,
                     w0: np.ndarray | None = None, w1: np.ndarray | None = None) -> Difference:
    """`trimmed` with per-install weights (None: 1 each); NaNs (no value) are left out."""
    c0, c1 = np.asarray(control, dtype=float), np.asarray(canary, dtype=float)
    v0 = np.ones(len(c0)) if w0 is None else np.asarray(w0, dtype=float)
    v1 = np.ones(len(c1)) if w1 is None else np.asarray(w1, dtype=float)
    k0, k1 = ~np.isnan(c0), ~np.isnan(c1)
    c0, v0, c1, v1 = c0[k0], v0[k0], c1[k1], v1[k1]
    if _equal(v0) and _equal(v1):
        return trimmed(c0, c1, trim)
    m0, s0, h0 = _weighted_yuen_part(c0, v0, trim)
    m1, s1, h1 = _weighted_yuen_part(c1, v1, trim)
    se = math.sqrt(s0 + s1)
    den = s0 * s0 / (h0 - 1) + s1 * s1 / (h1 - 1)
    df = (s0 + s1) ** 2 / den if den > 0 else math.inf
    return Difference(m0, m1, m1 - m0, se, se, df)
