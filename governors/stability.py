"""The stable-state test shared by `talk` and `fidelity`.

A device is stable when its per-second series (FPS, or work time) over the last WINDOW_S seconds
has a least-squares slope below MAX_SLOPE_PCT_PER_MIN of its mean per minute and a coefficient of
variation below MAX_CV. Thermal drift shows up as slope; DVFS flapping between two steps as
variance. A device that never settles is declared stable after MAX_WAIT_S.

`StabilityRule` carries these constants (the simulator always uses `DEFAULT`); `StabilityRule.
with_window` keeps the test's shape on a shorter clock (waits in proportion, the slope limit the
same share of the mean over the window), for a live demo or test that cannot wait 90 s.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

WINDOW_S = 60
MIN_WAIT_S = 90.0
MAX_WAIT_S = 600.0
MAX_SLOPE_PCT_PER_MIN = 1.5
MAX_CV = 0.10
MIN_WINDOW_S = 3  # a slope needs three samples


@dataclass(frozen=True)
class StabilityRule:
    window_s: int = WINDOW_S
    min_wait_s: float = MIN_WAIT_S
    max_wait_s: float = MAX_WAIT_S
    max_slope_pct_per_min: float = MAX_SLOPE_PCT_PER_MIN
    max_cv: float = MAX_CV

    @classmethod
    def with_window(cls, window_s: int) -> StabilityRule:
        if window_s < MIN_WINDOW_S:
            raise ValueError(f"the stability window needs at least {MIN_WINDOW_S} s, got {window_s}")
        k = window_s / WINDOW_S
        return cls(window_s, MIN_WAIT_S * k, MAX_WAIT_S * k, MAX_SLOPE_PCT_PER_MIN / k, MAX_CV)

    @property
    def time_scale(self) -> float:
        """This rule's clock against the default's (1.0 for the default)."""
        return self.window_s / WINDOW_S


DEFAULT = StabilityRule()


def slope_per_min(values: list[float], window_s: int = WINDOW_S) -> float:
    """Least-squares slope of the last `window_s` per-second samples, per minute (absolute)."""
    v = np.asarray(values[-window_s:], dtype=float)
    if len(v) < 3:
        return float("inf")
    return float(abs(np.polyfit(np.arange(len(v), dtype=float), v, 1)[0]) * 60.0)


def slope_pct_per_min(values: list[float], window_s: int = WINDOW_S) -> float:
    mean = float(np.mean(values[-window_s:])) if values else 0.0
    return slope_per_min(values, window_s) / mean * 100.0 if mean > 0 else float("inf")


def is_stable(values: list[float], waited_s: float, rule: StabilityRule = DEFAULT) -> bool:
    if waited_s >= rule.max_wait_s:
        return True
    if waited_s < rule.min_wait_s or len(values) < rule.window_s:
        return False
    v = np.asarray(values[-rule.window_s:], dtype=float)
    cv = float(v.std() / v.mean()) if v.mean() > 0 else float("inf")
    return slope_pct_per_min(values, rule.window_s) < rule.max_slope_pct_per_min and cv < rule.max_cv
