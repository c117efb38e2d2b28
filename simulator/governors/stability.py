"""The stable-state test shared by `talk` and `fidelity`.

A device is stable when its per-second series (FPS, or work time) over the last WINDOW_S seconds
has a least-squares slope below MAX_SLOPE_PCT_PER_MIN of its mean per minute and a coefficient of
variation below MAX_CV. Thermal drift shows up as slope; DVFS flapping between two steps as
variance. A device that never settles is declared stable after MAX_WAIT_S.
"""

from __future__ import annotations

import numpy as np

WINDOW_S = 60
MIN_WAIT_S = 90.0
MAX_WAIT_S = 600.0
MAX_SLOPE_PCT_PER_MIN = 1.5
MAX_CV = 0.10


def slope_per_min(values: list[float]) -> float:
    """Least-squares slope of the last WINDOW_S per-second samples, per minute (absolute)."""
    v = np.asarray(values[-WINDOW_S:], dtype=float)
    if len(v) < 3:
        return float("inf")
    return float(abs(np.polyfit(np.arange(len(v), dtype=float), v, 1)[0]) * 60.0)


def slope_pct_per_min(values: list[float]) -> float:
    mean = float(np.mean(values[-WINDOW_S:])) if values else 0.0
    return slope_per_min(values) / mean * 100.0 if mean > 0 else float("inf")


def is_stable(values: list[float], waited_s: float) -> bool:
    if waited_s >= MAX_WAIT_S:
        return True
    if waited_s < MIN_WAIT_S or len(values) < WINDOW_S:
        return False
    v = np.asarray(values[-WINDOW_S:], dtype=float)
    cv = float(v.std() / v.mean()) if v.mean() > 0 else float("inf")
    return slope_pct_per_min(values) < MAX_SLOPE_PCT_PER_MIN and cv < MAX_CV
