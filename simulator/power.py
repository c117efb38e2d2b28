"""Power model: static leakage (rising with temperature) plus dynamic C*V^2*f power.

GPU: P = u * P_dyn * c * v(c)^2 + P_leak * v(c) * 2^((T - 60) / 20), with c = f / f_max and the
voltage v(c) falling linearly to 60 % of nominal at the lowest DVFS step. The profile's published
peak figure is the total at u = 1, c = 1, T = 60 C; 15 % of it is leakage at that temperature.
CPU: the game's share scales with how busy the render thread is. Display and the rest of the
device draw a constant.
"""

from __future__ import annotations

import numpy as np

LEAK_SHARE = 0.15
LEAK_REF_C = 60.0
LEAK_DOUBLING_C = 20.0
V_MIN = 0.6
CPU_BASE_W = 0.25
# The leakage law is a fit over the operating range (up to the throttle points, 80-100 C). A real die
# shuts down long before 150 C (junction limits are 105-125 C), so past it the law is held at its
# 150 C value (2^4.5 x the reference leakage): a thermal runaway (a fitted profile whose network
# cannot shed its own leakage) then heats without bound but stays finite, where the unclamped law
# overflowed exp2 to inf and the thermal step turned inf - inf into NaN temperatures.
LEAK_MAX_C = 150.0


def voltage(clock_fraction: np.ndarray) -> np.ndarray:
    c = np.asarray(clock_fraction, dtype=float)
    lo = float(c.min()) if c.size else 0.0
    span = max(1.0 - lo, 1e-9)
    return V_MIN + (1.0 - V_MIN) * (c - lo) / span


def gpu_power(
    peak_w: np.ndarray, util: np.ndarray, c: np.ndarray, v: np.ndarray, temp_c: np.ndarray
) -> np.ndarray:
    dyn = (1.0 - LEAK_SHARE) * peak_w * util * c * v * v
    leak = LEAK_SHARE * peak_w * v * np.exp2((np.minimum(temp_c, LEAK_MAX_C) - LEAK_REF_C) / LEAK_DOUBLING_C)
    return dyn + leak


def cpu_power(cpu_game_w: np.ndarray, cpu_busy: np.ndarray) -> np.ndarray:
    return CPU_BASE_W + cpu_game_w * np.minimum(np.maximum(cpu_busy, 0.0), 1.0)
