"""The fleet engine in numpy, the reference `simulator.engine` is checked against.

The same model as `simulator.engine.run_batch` (that module's docstring says what it simulates),
vectorised across devices with numpy: every frame of every device of a tick in one flat (ragged)
array. It is the engine as it was before the tick was compiled (commit a041467), kept because it is
the readable statement of the model, it records the golden outputs (tests/golden/engine_runs.py),
it is the per-device baseline of bench/fleet_throughput.py, and it presents frames on a display
(`presentation`), which the compiled tick hands to it.
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np

from contracts.on_target import ON_TARGET_SLACK
from contracts.session_metrics import FIRST_MINUTE_S
from governors.base import Decision, Governor, Observation
from simulator import power, present, rng
from simulator.device_model import DeviceModel
from simulator.engine_model import (
    DT_THERMAL,
    DVFS_UTIL,
    HEADROOM_BASE_C,
    HEADROOM_SIGMA,
    HIST_BIN_MS,
    HIST_BINS,
    NOISE_SIGMA,
    SPIKE_MAX,
    SPIKE_MIN,
    SPIKE_P,
    THERMAL_SUBSTEPS,
    TICK_S,
    DeviceRun,
    Timeline,
)
from simulator.present import Presentation
from simulator.thermal import THROTTLE_DOWN_S, THROTTLE_UP_S


def run_batch(
    devices: list[DeviceModel],
    governors: list[Governor],
    minutes: float,
    seed: int,
    ambient_c: float = 25.0,
    start_c: float | None = None,
    battery_start_pct: float = 100.0,
    progress: Callable[[float], None] | None = None,
    presentation: Presentation | None = None,
) -> list[DeviceRun]:
    """Without a `presentation`, capped frames wait for a vsync at or after their budget (double
    buffered) and uncapped ones are presented when done, as offscreen; with one, every frame is
    presented to the device's display (simulator.present: vsync, buffering, composition)."""
    n = len(devices)
    assert n == len(governors) and n > 0
    assert presentation is None or len(presentation.compose_ms) == n
    n_ticks = round(minutes * 60.0 / TICK_S)
    tick_ms = TICK_S * 1000.0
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
    compose = np.zeros(n) if presentation is None else np.array(presentation.compose_ms)
    onscreen = presentation is not None

    names = [d.id for d in devices]
    k_frame = np.array([rng.stream_key(seed, nm, "frames") for nm in names])
    k_head = np.array([rng.stream_key(seed, nm, "headroom") for nm in names])
    head_bits = rng.hash64(k_head[:, None], np.arange(max(n_ticks, 1), dtype=np.uint64)[None, :])
    head_noise = rng.NORMAL_TABLE[(head_bits >> np.uint64(52)).astype(np.intp)] * HEADROOM_SIGMA
    noise_table = np.exp(NOISE_SIGMA * rng.NORMAL_TABLE)
    spike_cut = np.uint64(int(SPIKE_P * (1 << 20)))
    low20 = np.uint64((1 << 20) - 1)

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

    decisions: list[Decision] = [g.begin() for g in governors]
    tier = np.array([d.tier for d in decisions])
    cap_fps = np.array([d.cap_fps or 0 for d in decisions], dtype=float)
    tgt_ms = np.array([1000.0 / g.target_fps for g in governors])

    # accumulators
    frames_tot = np.zeros(n, dtype=np.int64)
    ms_tot = np.zeros(n)
    on_ms = np.zeros(n)
    jank = np.zeros(n)
    hist_parts: list[np.ndarray] = []  # histogram bin of every frame, counted once at the end
    first_minute_parts = 0  # hist_parts[:first_minute_parts]: the ticks that ended by the first minute
    max_soc = soc_c.copy()
    max_skin = skin_c.copy()
    tl = {k: np.zeros((n, n_ticks)) for k in
          ("fps", "gpu_ms", "clock", "soc", "skin", "batt", "power", "tier", "headroom")}

    layout_sig = b""
    for tick in range(n_ticks):
        t_end = (tick + 1) * TICK_S
        capped = cap_fps > 0
        budget = np.where(capped, 1000.0 / np.where(capped, cap_fps, 1.0), np.inf)
        w_tier = gpu_tab[rows, tier] + compose[:, None]  # (N, S); composition runs on the GPU too
        ok = w_tier <= DVFS_UTIL * budget[:, None]
        need = np.where(ok.any(axis=1), ok.argmax(axis=1), s_max - 1)
        step = np.where(capped, np.minimum(need, cap_step), cap_step)
        gpu = w_tier[rows, step]
        cpu = cpu_tab[rows, tier]
        base = np.maximum(gpu, cpu)

        # the frames of this tick, all devices in one flat (ragged) array
        avail = tick_ms + carry
        pace_vs = vsync_ms if onscreen else np.where(capped, vsync_ms, 1e-6)
        pace_budget = np.where(capped, budget, 0.0)
        shortest = np.where(capped, budget, base * 0.8)  # noise rarely shortens a frame by 20 %
        # carry is under one frame, so this count is stable from tick to tick and the index
        # arrays below are reused while no device changes its pace
        n_est = (tick_ms // shortest).astype(np.int64) + 3
        while True:
            sig = n_est.tobytes()
            if sig != layout_sig:
                layout_sig = sig
                ends = np.cumsum(n_est)
                starts = ends - n_est
                dev = np.repeat(rows, n_est)
                pos = (np.arange(int(ends[-1])) - np.repeat(starts, n_est)).astype(np.uint64)
                keys_dev = k_frame[dev]
            h = rng.hash64(keys_dev, frame_ctr[dev] + pos)
            mult = noise_table[(h >> np.uint64(52)).astype(np.intp)]
            spike = ((h >> np.uint64(20)) & low20) < spike_cut
            if spike.any():
                frac = (h[spike] & low20).astype(np.float64) / float(1 << 20)
                mult[spike] *= SPIKE_MIN + (SPIKE_MAX - SPIKE_MIN) * frac
            work = base[dev] * mult
            # capped frames wait for the next vsync at or after the budget; uncapped ones are
            # presented when done (a 1 ns "vsync" and no budget)
            vs = pace_vs[dev]
            if presentation is not None:
                interval = present.intervals(work, vs, pace_budget[dev], presentation.buffering, dev)
            else:
                interval = np.maximum(np.ceil(work / vs - 1e-9) * vs, pace_budget[dev])
            cum = np.cumsum(interval)
            before = cum[starts] - interval[starts]
            local = cum - np.repeat(before, n_est)
            mask = local <= avail[dev]
            short = mask[ends - 1]  # a device that used every sampled frame needs more
            if not short.any():
                break
            n_est = np.where(short, n_est * 2, n_est)
        used = np.where(mask, interval, 0.0)
        nf = np.bincount(dev, weights=mask, minlength=n).astype(np.int64)
        consumed = np.bincount(dev, weights=used, minlength=n)
        gpu_sum = gpu * np.bincount(dev, weights=np.where(mask, mult, 0.0), minlength=n)
        carry = avail - consumed
        frame_ctr = frame_ctr + nf.astype(np.uint64)

        # the governor's own target decides what "on target" and "jank" mean
        t_dev = tgt_ms[dev]
        on_ms += np.bincount(dev, weights=np.where(interval <= t_dev * ON_TARGET_SLACK, used, 0.0),
                             minlength=n)
        jank += np.bincount(dev, weights=mask & (interval > 2.0 * t_dev), minlength=n)
        bins = np.minimum((interval[mask] / HIST_BIN_MS).astype(np.int32), HIST_BINS - 1)
        hist_parts.append(dev[mask].astype(np.int32) * HIST_BINS + bins)
        if t_end <= FIRST_MINUTE_S + 1e-9:
            first_minute_parts = len(hist_parts)
        frames_tot += nf
        ms_tot += consumed

        # power and heat
        util = np.minimum(gpu_sum / tick_ms, 1.0)
        c = cfrac[rows, step]
        v = volt[rows, step]
        p_gpu = power.gpu_power(peak_w, util, c, v, soc_c)
        p_cpu = power.cpu_power(cpu_w, np.minimum(cpu * nf / tick_ms, 1.0))
        p_soc = p_gpu + p_cpu + idle_w
        p_tot = p_soc + disp_w
        for _ in range(THERMAL_SUBSTEPS):
            q_sk = (soc_c - skin_c) / r_sk
            soc_c = soc_c + DT_THERMAL * (p_soc - q_sk) / c_s
            skin_c = skin_c + DT_THERMAL * (q_sk + disp_w - (skin_c - ambient_c) / r_ka) / c_k
        energy += p_tot * TICK_S
        np.maximum(max_soc, soc_c, out=max_soc)
        np.maximum(max_skin, skin_c, out=max_skin)

        # OS thermal governor
        hot = (soc_c > thr) & (t_end - last_throttle >= THROTTLE_DOWN_S) & (cap_step > 0)
        cool = (soc_c < thr - hyst) & (t_end - last_throttle >= THROTTLE_UP_S) & (cap_step < s_max - 1)
        cap_step = cap_step - hot + cool
        last_throttle = np.where(hot | cool, t_end, last_throttle)

        # thermal headroom, once per tick (= once a second), noisy like the real signal
        headroom = np.maximum((soc_c - HEADROOM_BASE_C) / (thr - HEADROOM_BASE_C)
                              + head_noise[:, tick], 0.0)

        tl["fps"][:, tick] = np.where(consumed > 0, nf * 1000.0 / np.maximum(consumed, 1e-9), 0.0)
        tl["gpu_ms"][:, tick] = np.where(nf > 0, gpu_sum / np.maximum(nf, 1), gpu)
        tl["clock"][:, tick] = clocks[rows, step]
        tl["soc"][:, tick] = soc_c
        tl["skin"][:, tick] = skin_c
        tl["batt"][:, tick] = battery_start_pct - 100.0 * energy / batt_j
        tl["power"][:, tick] = p_tot
        tl["tier"][:, tick] = tier
        tl["headroom"][:, tick] = headroom

        # governors (plain Python values: one conversion per array, not per element)
        obs_lists = zip(nf.tolist(), consumed.tolist(), tl["gpu_ms"][:, tick].tolist(),
                        cpu.tolist(), headroom.tolist(), cap_fps.tolist(), strict=True)
        decided = [g.decide(Observation(t_end, f, ms, g_ms, c_ms, head, int(cap) or None))
                   for g, (f, ms, g_ms, c_ms, head, cap) in zip(governors, obs_lists, strict=True)]
        tier = np.fromiter((d.tier for d in decided), dtype=np.int64, count=n)
        cap_fps = np.fromiter((d.cap_fps or 0 for d in decided), dtype=float, count=n)
        tgt_ms = 1000.0 / np.fromiter((g.target_fps for g in governors), dtype=float, count=n)
        if progress is not None:
            progress((tick + 1) / n_ticks)

    hist = np.bincount(np.concatenate(hist_parts), minlength=n * HIST_BINS) if hist_parts \
        else np.zeros(n * HIST_BINS, dtype=np.int64)
    first = np.bincount(np.concatenate(hist_parts[:first_minute_parts]), minlength=n * HIST_BINS) \
        if first_minute_parts else np.zeros(n * HIST_BINS, dtype=np.int64)
    t_final = n_ticks * TICK_S
    out = []
    secs = np.arange(1, n_ticks + 1, dtype=float) * TICK_S
    for i, (d, g) in enumerate(zip(devices, governors, strict=True)):
        g.finish(t_final)
        out.append(
            DeviceRun(
                device=d,
                governor=g,
                frames=int(frames_tot[i]),
                total_ms=float(ms_tot[i]),
                on_target_ms=float(on_ms[i]),
                jank_frames=round(float(jank[i])),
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
                hist_first_minute=first[i * HIST_BINS : (i + 1) * HIST_BINS].copy(),
            )
        )
    return out
