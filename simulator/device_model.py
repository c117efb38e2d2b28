"""Everything static about one simulated device: cost tables, power constants, thermal network."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from contracts.workload import Workload
from device_profiles.model import GpuProfile
from simulator import power, thermal
from simulator.cost_model import CostParams, cpu_frame_ms, tier_table_ms
from simulator.workload import reference_workloads

# The published sustained-performance figures were measured under heavy, GPU-bound loads (GFXBench
# long-term runs, demanding games), so the thermal network is fitted under such a load, whatever the
# game costs: a light game then simply stays cool instead of bending the physics to its weight.
THERMAL_REFERENCE = "manhattan31"


@dataclass(frozen=True)
class DeviceModel:
    profile: GpuProfile
    clocks_mhz: np.ndarray  # (S,)
    clock_fraction: np.ndarray  # (S,)
    volt: np.ndarray  # (S,)
    gpu_ms: np.ndarray  # (tiers, S) GPU time of a frame of each tier at each step
    cpu_ms: np.ndarray  # (tiers,)
    thermal: thermal.ThermalParams
    battery_wh: float
    refresh_hz: int

    @property
    def id(self) -> str:
        return self.profile.id


def _continuous_ms(gpu_ms: np.ndarray, cfrac: np.ndarray, c: float) -> float:
    # work time between DVFS steps: interpolate in log-log space (compute-bound work ~ 1/c)
    return float(np.exp(np.interp(np.log(c), np.log(cfrac), np.log(gpu_ms))))


def sustained_clock(gpu_ms: np.ndarray, cpu_ms: float, cfrac: np.ndarray, ratio: float) -> float:
    """Clock fraction at which the top tier runs at `ratio` x its peak FPS."""
    peak = 1000.0 / max(gpu_ms[-1], cpu_ms)
    lo, hi = float(cfrac[0]), 1.0
    if 1000.0 / max(_continuous_ms(gpu_ms, cfrac, lo), cpu_ms) >= ratio * peak:
        return lo
    for _ in range(60):
        mid = 0.5 * (lo + hi)
        fps = 1000.0 / max(_continuous_ms(gpu_ms, cfrac, mid), cpu_ms)
        lo, hi = (lo, mid) if fps >= ratio * peak else (mid, hi)
    return hi


def build(profile: GpuProfile, workload: Workload, params: CostParams) -> DeviceModel:
    clocks = np.asarray(profile.dvfs_mhz, dtype=float)
    cfrac = clocks / clocks[-1]
    volt = power.voltage(cfrac)
    gpu_ms = tier_table_ms(profile, workload, params)
    cpu_ms = np.array([cpu_frame_ms(profile, t, workload.cpu_scale) for t in workload.tiers])

    ratio, basis = thermal.sustained_target(profile)
    load = reference_workloads()[THERMAL_REFERENCE]
    load_gpu_ms = tier_table_ms(profile, load, params)[-1]
    load_cpu_ms = cpu_frame_ms(profile, load.tiers[-1], load.cpu_scale)
    throttled = ratio < 0.999
    c = sustained_clock(load_gpu_ms, load_cpu_ms, cfrac, ratio) if throttled else 1.0
    v = float(np.interp(c, cfrac, volt))
    g_ms = _continuous_ms(load_gpu_ms, cfrac, c)
    frame_ms = max(g_ms, load_cpu_ms)
    t = profile.thermal
    pw = profile.power
    p_gpu = power.gpu_power(
        np.array(pw.gpu_peak_w.value), np.array(g_ms / frame_ms), np.array(c), np.array(v),
        np.array(t.throttle_c),
    )
    p_cpu = power.cpu_power(np.array(pw.cpu_game_w), np.array(load_cpu_ms / frame_ms))
    p_soc = float(p_gpu + p_cpu) + pw.soc_idle_w
    r_total = thermal.fit_resistance(t.throttle_c, t.hysteresis_c, p_soc, pw.display_w, throttled)
    return DeviceModel(
        profile=profile,
        clocks_mhz=clocks,
        clock_fraction=cfrac,
        volt=volt,
        gpu_ms=gpu_ms,
        cpu_ms=cpu_ms,
        thermal=thermal.make_params(profile, r_total, ratio, basis),
        battery_wh=profile.device.battery_wh.value,
        refresh_hz=profile.device.refresh_hz,
    )
