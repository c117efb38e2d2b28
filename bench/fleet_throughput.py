"""Simulated device-frames per second: the vectorised engine against a pure-Python per-frame
loop of the same model, measured in the same run (the ratio is what matters on a shared machine).

The engine is vectorised across devices (numpy arrays of devices x frames per 0.5 s tick), every
frame sampled; the loop below steps one frame at a time in plain Python with the same cost table,
noise, vsync pacing, DVFS, power and thermal equations.
"""

from __future__ import annotations

import math
import random
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from bench.results import figure
from device_profiles import load_profiles
from device_profiles.store import DEFAULT_ID
from simulator import power
from simulator.engine import DVFS_UTIL, NOISE_SIGMA, SPIKE_MAX, SPIKE_MIN, SPIKE_P
from simulator.run import RunConfig, device_for, simulate_many

TARGET_FRAMES_PER_S = 2_000_000


def python_loop(profile_id: str, seconds: float, seed: int) -> int:
    """The same device model, one frame at a time, fixed tier capped at 30."""
    d = device_for(profile_id, "arena")
    r = random.Random(seed)
    tier = d.gpu_ms.shape[0] - 1
    budget = 1000.0 / 30.0
    vs = 1000.0 / d.refresh_hz
    th = d.thermal
    pw = d.profile.power
    soc = skin = 25.0
    cap = len(d.clocks_mhz) - 1
    last = -1e9
    t_ms = 0.0
    frames = 0
    while t_ms < seconds * 1000.0:
        need = next((s for s in range(len(d.clocks_mhz))
                     if d.gpu_ms[tier, s] <= DVFS_UTIL * budget), len(d.clocks_mhz) - 1)
        step = min(need, cap)
        gpu = d.gpu_ms[tier, step]
        cpu = d.cpu_ms[tier]
        mult = math.exp(NOISE_SIGMA * r.gauss(0.0, 1.0))
        if r.random() < SPIKE_P:
            mult *= SPIKE_MIN + (SPIKE_MAX - SPIKE_MIN) * r.random()
        work = max(gpu, cpu) * mult
        interval = max(math.ceil(work / vs - 1e-9) * vs, budget)
        dt = interval / 1000.0
        c = float(d.clock_fraction[step])
        v = float(d.volt[step])
        p_gpu = float(power.gpu_power(pw.gpu_peak_w.value, min(gpu * mult / interval, 1.0), c, v, soc))
        p_soc = p_gpu + float(power.cpu_power(pw.cpu_game_w, cpu / interval)) + pw.soc_idle_w
        q = (soc - skin) / th.r_sk
        soc += dt * (p_soc - q) / th.c_s
        skin += dt * (q + pw.display_w - (skin - 25.0) / th.r_ka) / th.c_k
        t_ms += interval
        if soc > th.throttle_c and t_ms - last >= 1000.0 and cap > 0:
            cap, last = cap - 1, t_ms
        elif soc < th.throttle_c - th.hysteresis_c and t_ms - last >= 2000.0 and cap < len(d.clocks_mhz) - 1:
            cap, last = cap + 1, t_ms
        frames += 1
    return frames


def main() -> None:
    profiles = [p for p in load_profiles() if p.id != DEFAULT_ID]
    cfg = RunConfig(governor="fidelity", minutes=20.0, seed=0)
    simulate_many(profiles[:2], RunConfig(minutes=0.5))  # warm caches and imports
    t0 = time.perf_counter()
    runs = simulate_many(profiles, cfg)
    vec_s = time.perf_counter() - t0
    vec_frames = sum(r.frames for r in runs)
    vec_rate = vec_frames / vec_s

    t0 = time.perf_counter()
    py_frames = python_loop("adreno-530", 120.0, 0)
    py_s = time.perf_counter() - t0
    py_rate = py_frames / py_s

    print(f"fleet: {len(profiles)} devices x {cfg.minutes:.0f} simulated minutes, governor {cfg.governor}")
    print(f"vectorised engine : {vec_frames:>10,} frames in {vec_s:6.2f} s = {vec_rate / 1e6:6.2f} M frames/s")
    print(f"pure-Python loop  : {py_frames:>10,} frames in {py_s:6.2f} s = {py_rate / 1e6:6.3f} M frames/s"
          " (one device, fixed tier, no governor)")
    print(f"speed-up          : {vec_rate / py_rate:6.1f} x")
    figure("simulator speed-up over a per-frame Python loop", vec_rate / py_rate, "x", "same model, same run")
    figure("simulated device-frames per second", vec_rate / 1e6, "M/s", f"{len(profiles)} devices, vectorised")
    verdict = "meets" if vec_rate >= TARGET_FRAMES_PER_S else "MISSES"
    print(f"target {TARGET_FRAMES_PER_S / 1e6:.0f} M frames/s: {verdict} ({vec_rate / 1e6:.2f} M)")


if __name__ == "__main__":
    import sys
    from pathlib import Path

    sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
    from bench import results  # the same run, and its figures as JSON with --json PATH

    sys.exit(results.run(main, __file__))
