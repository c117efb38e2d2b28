"""The simulation loop, vectorised across devices.

Time advances in control ticks of 0.5 s. Within a tick every frame of every device is sampled
(numpy arrays of shape devices x frames): GPU work from the cost table at the DVFS step in force,
CPU work, sub-frame log-normal noise and rare spikes, then presentation on 60 Hz vsync intervals
when a cap is set. Per tick the thermal network, the OS thermal governor, DVFS, power and battery
advance, and each device's governor sees what a real game would (frame intervals, GPU/CPU work
time, thermal headroom) and decides the tier and cap for the next tick.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from simulator import power, rng
from simulator.device_model import DeviceModel
from simulator.governors.base import Decision, Governor, Observation
from simulator.thermal import THROTTLE_DOWN_S, THROTTLE_UP_S

TICK_S = 0.5
NOISE_SIGMA = 0.04
SPIKE_P = 0.003
SPIKE_MIN, SPIKE_MAX = 1.6, 3.0
DVFS_UTIL = 0.85  # capped: the lowest step that keeps the GPU under 85 % busy
HEADROOM_PERIOD_S = 1.0
HEADROOM_SIGMA = 0.02
HEADROOM_BASE_C = 25.0
HIST_BIN_MS = 0.25
HIST_BINS = 1600  # 0 .. 400 ms, the last bin collects the rest
ON_TARGET_SLACK = 1.02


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


def _p99(hist: np.ndarray) -> float:
    cum = np.cumsum(hist)
    if cum[-1] == 0:
        return 0.0
    idx = int(np.searchsorted(cum, 0.99 * cum[-1]))
    return (idx + 1) * HIST_BIN_MS


def run_batch(
    devices: list[DeviceModel],
    governors: list[Governor],
    minutes: float,
    seed: int,
    ambient_c: float = 25.0,
    start_c: float | None = None,
    battery_start_pct: float = 100.0,
    progress: Callable[[float], None] | None = None,
) -> list[DeviceRun]:
    n = len(devices)
    assert n == len(governors) and n > 0
    n_ticks = int(round(minutes * 60.0 / TICK_S))
    tick_ms = TICK_S * 1000.0
    n_sec = int(math.ceil(n_ticks * TICK_S))
    rows = np.arange(n)

    # static tables, DVFS padded at the low end so that the top step has one index for everyone
    s_max = max(len(d.clocks_mhz) for d in devices)
    t_max = max(d.gpu_ms.shape[0] for d in devices)

    def pad(a: np.ndarray) -> np.ndarray:
        extra = s_max - a.shape[-1]
        return np.concatenate([np.repeat(a[..., :1], extra, axis=-1), a], axis=-1) if extra else a

    gpu_tab = np.stack([pad(d.gpu_ms) for d in devices])  # (N, T, S)
    assert gpu_tab.shape[1] == t_max
    cpu_tab = np.stack([d.cpu_ms for d in devices])  # (N, T)
    clocks = np.stack([pad(d.clocks_mhz) for d in devices])
    cfrac = np.stack([pad(d.clock_fraction) for d in devices])
    volt = np.stack([pad(d.volt) for d in devices])
    th = [d.thermal for d in devices]
    r_sk = np.array([t.r_sk for t in th])
    r_ka = np.array([t.r_ka for t in th])
    c_s = np.array([t.c_s for t in th])
    c_k = np.array([t.c_k for t in th])
    thr = np.array([t.throttle_c for t in th])
    hyst = np.array([t.hysteresis_c for t in th])
    peak_w = np.array([d.profile.power.gpu_peak_w.value for d in devices])
    cpu_w = np.array([d.profile.power.cpu_game_w for d in devices])
    idle_w = np.array([d.profile.power.soc_idle_w for d in devices])
    disp_w = np.array([d.profile.power.display_w for d in devices])
    batt_j = np.array([d.battery_wh * 3600.0 for d in devices])
    vsync_ms = np.array([1000.0 / d.refresh_hz for d in devices])

    names = [d.id for d in devices]
    k_noise_a = np.array([rng.stream_key(seed, nm, "noise-a") for nm in names])[:, None]
    k_noise_b = np.array([rng.stream_key(seed, nm, "noise-b") for nm in names])[:, None]
    k_spike = np.array([rng.stream_key(seed, nm, "spike") for nm in names])[:, None]
    k_spike_size = np.array([rng.stream_key(seed, nm, "spike-size") for nm in names])[:, None]
    k_head_a = np.array([rng.stream_key(seed, nm, "headroom-a") for nm in names])
    k_head_b = np.array([rng.stream_key(seed, nm, "headroom-b") for nm in names])

    # state
    t0 = ambient_c if start_c is None else start_c
    soc_c = np.full(n, float(t0))
    skin_c = np.full(n, float(t0))
    cap_step = np.full(n, s_max - 1)
    last_throttle = np.full(n, -1e9)
    carry = np.zeros(n)
    frame_ctr = np.zeros(n, dtype=np.uint64)
    energy = np.zeros(n)
    headroom = np.clip((soc_c - HEADROOM_BASE_C) / (thr - HEADROOM_BASE_C), 0.0, None)
    next_headroom = HEADROOM_PERIOD_S

    decisions: list[Decision] = [g.begin() for g in governors]
    tier = np.array([d.tier for d in decisions])
    cap_fps = np.array([d.cap_fps or 0 for d in decisions], dtype=float)

    # accumulators
    frames_tot = np.zeros(n, dtype=np.int64)
    ms_tot = np.zeros(n)
    on_ms = np.zeros(n)
    jank = np.zeros(n, dtype=np.int64)
    hist = np.zeros(n * HIST_BINS, dtype=np.int64)
    max_soc = soc_c.copy()
    max_skin = skin_c.copy()
    tl = {k: np.zeros((n, n_sec)) for k in
          ("fps", "gpu_ms", "clock", "soc", "skin", "batt", "power", "tier", "headroom")}
    sec_frames = np.zeros(n)
    sec_ms = np.zeros(n)
    sec_gpu = np.zeros(n)
    k_frames = 16

    for tick in range(n_ticks):
        t_end = (tick + 1) * TICK_S
        capped = cap_fps > 0
        budget = np.where(capped, 1000.0 / np.where(capped, cap_fps, 1.0), np.inf)
        w_tier = gpu_tab[rows, tier]  # (N, S)
        ok = w_tier <= DVFS_UTIL * budget[:, None]
        need = np.where(ok.any(axis=1), ok.argmax(axis=1), s_max - 1)
        step = np.where(capped, np.minimum(need, cap_step), cap_step)
        gpu = w_tier[rows, step]
        cpu = cpu_tab[rows, tier]
        base = np.maximum(gpu, cpu)

        # frames of this tick
        est = np.where(capped, np.maximum(base, budget), base)
        avail = tick_ms + carry
        while True:
            need_k = int(np.max(np.ceil(avail / (est * 0.5)))) + 2
            k_frames = max(k_frames, min(need_k, 4096))
            ctr = frame_ctr[:, None] + np.arange(k_frames, dtype=np.uint64)[None, :]
            z = rng.normal(k_noise_a, k_noise_b, ctr)
            spike = rng.uniform(k_spike, ctr) < SPIKE_P
            size = SPIKE_MIN + (SPIKE_MAX - SPIKE_MIN) * rng.uniform(k_spike_size, ctr)
            mult = np.exp(NOISE_SIGMA * z) * np.where(spike, size, 1.0)
            work = base[:, None] * mult
            gpu_work = gpu[:, None] * mult
            vs = vsync_ms[:, None]
            paced = np.maximum(np.ceil(work / vs - 1e-9) * vs, budget[:, None])
            interval = np.where(capped[:, None], paced, work)
            cum = np.cumsum(interval, axis=1)
            mask = cum <= avail[:, None]
            if not mask[:, -1].any() or k_frames >= 4096:
                break
            k_frames *= 2
        nf = mask.sum(axis=1)
        used = np.where(mask, interval, 0.0)
        consumed = used.sum(axis=1)
        carry = avail - consumed
        frame_ctr = frame_ctr + nf.astype(np.uint64)
        gpu_sum = np.where(mask, gpu_work, 0.0).sum(axis=1)

        # the governor's own target decides what "on target" and "jank" mean
        tgt_ms = np.array([1000.0 / g.target_fps for g in governors])
        on_ms += np.where(mask & (interval <= tgt_ms[:, None] * ON_TARGET_SLACK), interval, 0.0).sum(1)
        jank += (mask & (interval > 2.0 * tgt_ms[:, None])).sum(axis=1)
        bins = np.minimum((interval / HIST_BIN_MS).astype(np.int64), HIST_BINS - 1)
        flat = (rows[:, None] * HIST_BINS + bins)[mask]
        hist += np.bincount(flat, minlength=n * HIST_BINS)
        frames_tot += nf
        ms_tot += consumed

        # power and heat
        util = np.clip(gpu_sum / tick_ms, 0.0, 1.0)
        c = cfrac[rows, step]
        v = volt[rows, step]
        p_gpu = power.gpu_power(peak_w, util, c, v, soc_c)
        p_cpu = power.cpu_power(cpu_w, np.clip(cpu * nf / tick_ms, 0.0, 1.0))
        p_soc = p_gpu + p_cpu + idle_w
        p_tot = p_soc + disp_w
        q_sk = (soc_c - skin_c) / r_sk
        soc_c = soc_c + TICK_S * (p_soc - q_sk) / c_s
        skin_c = skin_c + TICK_S * (q_sk + disp_w - (skin_c - ambient_c) / r_ka) / c_k
        energy += p_tot * TICK_S
        np.maximum(max_soc, soc_c, out=max_soc)
        np.maximum(max_skin, skin_c, out=max_skin)

        # OS thermal governor
        hot = (soc_c > thr) & (t_end - last_throttle >= THROTTLE_DOWN_S) & (cap_step > 0)
        cool = (soc_c < thr - hyst) & (t_end - last_throttle >= THROTTLE_UP_S) & (cap_step < s_max - 1)
        cap_step = cap_step - hot + cool
        last_throttle = np.where(hot | cool, t_end, last_throttle)

        if t_end + 1e-9 >= next_headroom:
            hc = np.full(n, np.uint64(int(next_headroom)))
            noise = rng.normal(k_head_a, k_head_b, hc) * HEADROOM_SIGMA
            headroom = np.clip((soc_c - HEADROOM_BASE_C) / (thr - HEADROOM_BASE_C) + noise, 0.0, None)
            next_headroom += HEADROOM_PERIOD_S

        # per-second timeline
        sec_frames += nf
        sec_ms += consumed
        sec_gpu += gpu_sum
        sec = int(t_end - 1e-9)
        if abs(t_end - round(t_end)) < 1e-9:
            fps_s = np.where(sec_ms > 0, sec_frames * 1000.0 / np.maximum(sec_ms, 1e-9), 0.0)
            tl["fps"][:, sec] = fps_s
            tl["gpu_ms"][:, sec] = np.where(sec_frames > 0, sec_gpu / np.maximum(sec_frames, 1), 0.0)
            tl["clock"][:, sec] = clocks[rows, step]
            tl["soc"][:, sec] = soc_c
            tl["skin"][:, sec] = skin_c
            tl["batt"][:, sec] = battery_start_pct - 100.0 * energy / batt_j
            tl["power"][:, sec] = p_tot
            tl["tier"][:, sec] = tier
            tl["headroom"][:, sec] = headroom
            sec_frames[:] = 0
            sec_ms[:] = 0
            sec_gpu[:] = 0

        # governors
        for i, g in enumerate(governors):
            f = int(nf[i])
            obs = Observation(
                t_s=t_end,
                frames=f,
                elapsed_ms=float(consumed[i]),
                gpu_ms=float(gpu_sum[i] / f) if f else float(gpu[i]),
                cpu_ms=float(cpu[i]),
                headroom=float(headroom[i]),
                cap_fps=int(cap_fps[i]) or None,
            )
            d = g.decide(obs)
            tier[i] = d.tier
            cap_fps[i] = d.cap_fps or 0
        if progress is not None:
            progress((tick + 1) / n_ticks)

    t_final = n_ticks * TICK_S
    out = []
    secs = np.arange(1, n_sec + 1, dtype=float)
    for i, (d, g) in enumerate(zip(devices, governors, strict=True)):
        g.finish(t_final)
        out.append(
            DeviceRun(
                device=d,
                governor=g,
                frames=int(frames_tot[i]),
                total_ms=float(ms_tot[i]),
                on_target_ms=float(on_ms[i]),
                jank_frames=int(jank[i]),
                hist=hist[i * HIST_BINS : (i + 1) * HIST_BINS].copy(),
                energy_j=float(energy[i]),
                max_soc_c=float(max_soc[i]),
                max_skin_c=float(max_skin[i]),
                battery_end_pct=float(battery_start_pct - 100.0 * energy[i] / batt_j[i]),
                timeline=Timeline(
                    t_s=secs,
                    fps=tl["fps"][i],
                    gpu_ms=tl["gpu_ms"][i],
                    clock_mhz=tl["clock"][i],
                    soc_c=tl["soc"][i],
                    skin_c=tl["skin"][i],
                    battery_pct=tl["batt"][i],
                    power_w=tl["power"][i],
                    tier=tl["tier"][i],
                    headroom=tl["headroom"][i],
                ),
                minutes=minutes,
            )
        )
    return out


def p99_frame_ms(run: DeviceRun) -> float:
    return _p99(run.hist)
