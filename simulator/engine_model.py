"""The fleet engine's model constants and what a run gives back (`DeviceRun`, its `Timeline`): one
definition for the engine (`simulator.engine`), its compiled tick (`simulator.engine_tick`) and its
numpy reference (`simulator.engine_numpy`)."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from governors.base import CONTROL_TICK_S, Governor
from simulator.device_model import DeviceModel

TICK_S = CONTROL_TICK_S
THERMAL_SUBSTEPS = 2  # explicit Euler, dt = 0.5 s against a 12 s die time constant
DT_THERMAL = TICK_S / THERMAL_SUBSTEPS
NOISE_SIGMA = 0.04
SPIKE_P = 0.003
SPIKE_MIN, SPIKE_MAX = 1.6, 3.0
DVFS_UTIL = 0.85  # capped: the lowest step that keeps the GPU under 85 % busy
HEADROOM_SIGMA = 0.02
HEADROOM_BASE_C = 25.0
HIST_BIN_MS = 0.25
HIST_BINS = 1600  # 0 .. 400 ms, the last bin collects the rest


@dataclass
class Timeline:
    """Per-second series of one device (for plots and tests)."""

    t_s: np.ndarray
    fps: np.ndarray
    gpu_ms: np.ndarray
    clock_mhz: np.ndarray
    soc_c: np.ndarray
    skin_c: np.ndarray
    battery_pct: np.ndarray
    power_w: np.ndarray
    tier: np.ndarray
    headroom: np.ndarray


@dataclass
class DeviceRun:
    device: DeviceModel
    governor: Governor
    frames: int
    total_ms: float
    on_target_ms: float
    jank_frames: int
    hist: np.ndarray
    energy_j: float
    max_soc_c: float
    max_skin_c: float
    battery_end_pct: float
    timeline: Timeline
    minutes: float
    # the frames presented in the session's first minute, in `hist`'s bins (Android vitals judges
    # the frames after it: `contracts.session_metrics`); None where a run was made without it
    hist_first_minute: np.ndarray | None = None
