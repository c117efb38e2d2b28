"""The compiled tick of the fleet engine (`simulator.engine.run_batch`), imported when a run starts
(numba takes most of a second to import, which no CLI call that does not simulate should pay).

`_tick` is one control tick of every device: the numpy reference (`simulator.engine_numpy`) line for
line, its arrays' sums added in the same order. `run_fidelity` runs ticks with the `fidelity`
governor's compiled step (`simulator.fidelity_step`) in between, and `run_constant` ticks under
governors whose decision never changes (`fixed`, `fixed-capped`), so that the whole loop stays
compiled.
"""

from __future__ import annotations

import math

import numpy as np

from contracts.on_target import ON_TARGET_SLACK
from contracts.session_metrics import FIRST_MINUTE_S
from simulator import fidelity_step as fs
from simulator import power
from simulator.engine_model import (
    DT_THERMAL,
    DVFS_UTIL,
    HEADROOM_BASE_C,
    HIST_BIN_MS,
    HIST_BINS,
    SPIKE_MAX,
    SPIKE_MIN,
    SPIKE_P,
    THERMAL_SUBSTEPS,
    TICK_S,
)
from simulator.jit import njit
from simulator.thermal import THROTTLE_DOWN_S, THROTTLE_UP_S

_GOLDEN = np.uint64(0x9E3779B97F4A7C15)
_M1 = np.uint64(0xBF58476D1CE4E5B9)
_M2 = np.uint64(0x94D049BB133111EB)
_LOW20 = np.uint64((1 << 20) - 1)
_SPIKE_CUT = np.uint64(int(SPIKE_P * (1 << 20)))
_SPIKE_SPAN = SPIKE_MAX - SPIKE_MIN
_ONE_NS = 1e-6  # an uncapped frame is presented when done: a 1 ns "vsync"
_gpu_power = njit(power.gpu_power)
_cpu_power = njit(power.cpu_power)


@njit
def _hash64(key: np.uint64, counter: np.uint64) -> np.uint64:
    """`rng.hash64` of one (key, counter): splitmix64's finaliser, in wrapping uint64 arithmetic."""
    z = key + counter * _GOLDEN
    z = (z ^ (z >> np.uint64(30))) * _M1
    z = (z ^ (z >> np.uint64(27))) * _M2
    return z ^ (z >> np.uint64(31))


@njit
def _floordiv(a: float, b: float) -> float:
    """Python's (and numpy's) float floor division, step by step: not floor(a / b), which differs
    where a / b rounds up to an integer (1000 // (1000 / 30) is 29)."""
    mod = np.fmod(a, b)
    div = (a - mod) / b
    if mod != 0.0 and (b < 0.0) != (mod < 0.0):
        div -= 1.0
    if div != 0.0:
        fl = math.floor(div)
        if div - fl > 0.5:
            fl += 1.0
        return fl
    return math.copysign(0.0, a / b)


@njit
def tick(tick, t_end, first_minute, tier, cap_fps, tgt_ms, st, gpu_tab, cpu_tab, clocks, cfrac, volt, dev_f,
         dev_i, k_frame, head_noise, noise_table, ambient_c, battery_start_pct, acc, hist, hist_first, tl,
         obs):
    """One control tick of every device, in place. `st` holds the state (rows: SoC and skin
    temperature, carry, energy, time of the last throttle change, cap step, frame counter), `acc`
    the run's sums, `tl` the timeline at column `tick`, `obs` what each governor sees."""
    n = tier.shape[0]
    s_max = gpu_tab.shape[2]
    tick_ms = TICK_S * 1000.0
    need_n = np.empty(n, dtype=np.int64)
    steps = np.empty(n, dtype=np.int64)
    base = np.empty(n)
    gpu = np.empty(n)
    budget = np.empty(n)
    # DVFS: the lowest step that keeps a capped GPU under DVFS_UTIL busy, within the OS's cap
    for i in range(n):
        capped = cap_fps[i] > 0
        budget[i] = 1000.0 / cap_fps[i] if capped else np.inf
        cap_step = np.int64(st[5, i])
        step = cap_step
        if capped:
            need = s_max - 1
            lim = DVFS_UTIL * budget[i]
            for s in range(s_max):
                if gpu_tab[i, tier[i], s] + dev_f[6, i] <= lim:
                    need = s
                    break
            step = min(need, cap_step)
        steps[i] = step
        gpu[i] = gpu_tab[i, tier[i], step] + dev_f[6, i]  # composition runs on the GPU too
        base[i] = max(gpu[i], cpu_tab[i, tier[i]])
        shortest = budget[i] if capped else base[i] * 0.8  # noise rarely shortens a frame by 20 %
        need_n[i] = np.int64(_floordiv(tick_ms, shortest)) + 3
    # the frames of this tick: enough sampled per device that the tick's time is used up; the running
    # sum goes over every device's sampled frames in turn, as the reference's flat cumsum does
    while True:
        total = 0
        for i in range(n):
            total += need_n[i]
        interval = np.empty(total)
        mult = np.empty(total)
        local = np.empty(total)  # the running sum over every device's frames
        before = np.empty(n)  # each device's start in it, as the reference computes it
        j = 0
        cum = 0.0
        short = False
        for i in range(n):
            capped = cap_fps[i] > 0
            vs = dev_f[5, i] if capped else _ONE_NS
            pace_budget = budget[i] if capped else 0.0
            ctr = np.uint64(st[6, i])
            key = k_frame[i]
            start = j
            for p in range(need_n[i]):
                h = _hash64(key, ctr + np.uint64(p))
                m = noise_table[np.intp(h >> np.uint64(52))]
                if ((h >> np.uint64(20)) & _LOW20) < _SPIKE_CUT:
                    m *= SPIKE_MIN + _SPIKE_SPAN * (np.float64(h & _LOW20) / float(1 << 20))
                mult[j] = m
                work = base[i] * m
                interval[j] = max(math.ceil(work / vs - 1e-9) * vs, pace_budget)
                cum += interval[j]
                local[j] = cum
                j += 1
            before[i] = local[start] - interval[start]
            if local[j - 1] - before[i] <= tick_ms + st[2, i]:
                short = True  # a device that used every sampled frame needs more
                need_n[i] *= 2
        if not short:
            break
    j = 0
    slack = ON_TARGET_SLACK
    for i in range(n):
        avail = tick_ms + st[2, i]
        t_dev = tgt_ms[i]
        nf = 0
        consumed = 0.0
        m_sum = 0.0
        on = 0.0
        janky = 0.0
        for q in range(j, j + need_n[i]):
            if local[q] - before[i] > avail:
                break  # the running sum only grows: the tick's frames are a prefix
            iv = interval[q]
            nf += 1
            consumed += iv
            m_sum += mult[q]
            if iv <= t_dev * slack:
                on += iv
            if iv > 2.0 * t_dev:
                janky += 1.0
            b = np.int64(np.int32(iv / HIST_BIN_MS))
            hist[i, min(b, HIST_BINS - 1)] += 1
        j += need_n[i]
        gpu_sum = gpu[i] * m_sum
        st[2, i] = avail - consumed
        st[6, i] = st[6, i] + nf
        acc[0, i] += nf
        acc[1, i] += consumed
        acc[2, i] += on
        acc[3, i] += janky

        # power and heat
        step = steps[i]
        util = min(gpu_sum / tick_ms, 1.0)
        cpu = cpu_tab[i, tier[i]]
        p_gpu = _gpu_power(dev_f[7, i], util, cfrac[i, step], volt[i, step], st[0, i])
        p_cpu = _cpu_power(dev_f[8, i], min(cpu * nf / tick_ms, 1.0))
        p_soc = p_gpu + p_cpu + dev_f[9, i]
        disp_w = dev_f[10, i]
        p_tot = p_soc + disp_w
        soc = st[0, i]
        skin = st[1, i]
        for _ in range(THERMAL_SUBSTEPS):
            q_sk = (soc - skin) / dev_f[0, i]
            soc = soc + DT_THERMAL * (p_soc - q_sk) / dev_f[2, i]
            skin = skin + DT_THERMAL * (q_sk + disp_w - (skin - ambient_c) / dev_f[1, i]) / dev_f[3, i]
        st[0, i] = soc
        st[1, i] = skin
        st[3, i] += p_tot * TICK_S
        acc[4, i] = max(acc[4, i], soc)
        acc[5, i] = max(acc[5, i], skin)

        # OS thermal governor
        thr = dev_f[4, i]
        cap_step = np.int64(st[5, i])
        since = t_end - st[4, i]
        hot = soc > thr and since >= THROTTLE_DOWN_S and cap_step > 0
        cool = soc < thr - dev_i[0, i] and since >= THROTTLE_UP_S and cap_step < s_max - 1
        if hot:
            cap_step -= 1
        if cool:
            cap_step += 1
        if hot or cool:
            st[4, i] = t_end
        st[5, i] = cap_step

        # thermal headroom, once per tick (= once a second), noisy like the real signal
        headroom = max((soc - HEADROOM_BASE_C) / (thr - HEADROOM_BASE_C) + head_noise[i, tick], 0.0)

        g_ms = gpu_sum / max(nf, 1) if nf > 0 else gpu[i]
        tl[0, i, tick] = nf * 1000.0 / max(consumed, 1e-9) if consumed > 0 else 0.0
        tl[1, i, tick] = g_ms
        tl[2, i, tick] = clocks[i, step]
        tl[3, i, tick] = soc
        tl[4, i, tick] = skin
        tl[5, i, tick] = battery_start_pct - 100.0 * st[3, i] / dev_i[1, i]
        tl[6, i, tick] = p_tot
        tl[7, i, tick] = tier[i]
        tl[8, i, tick] = headroom
        obs[0, i] = nf
        obs[1, i] = consumed
        obs[2, i] = g_ms
        obs[3, i] = cpu
        obs[4, i] = headroom
    if first_minute:
        hist_first[:, :] = hist


@njit
def run_fidelity(tick0, tick1, tier, cap_fps, tgt_ms, st, gpu_tab, cpu_tab, clocks, cfrac, volt, dev_f, dev_i,
                 k_frame, head_noise, noise_table, ambient_c, battery_start_pct, acc, hist, hist_first, tl,
                 obs, si, sf, cost, measured, measured_order, probes, probe_tier, head, search, phases,
                 scratch):
    """Ticks tick0 .. tick1 - 1 of every device, each followed by the `fidelity` step of every
    device (`fidelity_step.step`), whose decision sets the next tick's tier, cap and target."""
    n = tier.shape[0]
    for t in range(tick0, tick1):
        t_end = (t + 1) * TICK_S
        tick(t, t_end, t_end <= FIRST_MINUTE_S + 1e-9, tier, cap_fps, tgt_ms, st, gpu_tab, cpu_tab, clocks,
             cfrac, volt, dev_f, dev_i, k_frame, head_noise, noise_table, ambient_c, battery_start_pct, acc,
             hist, hist_first, tl, obs)
        for k in range(n):
            fs.step(si, sf, cost, measured, measured_order, probes, probe_tier, head, search, phases, scratch,
                    k, t_end, np.int64(obs[0, k]), obs[1, k], obs[2, k], obs[4, k])
            tier[k] = si[fs.I_TIER, k]
            target = si[fs.I_TARGET, k]
            cap_fps[k] = 0.0 if si[fs.I_PROBING, k] else float(target)
            tgt_ms[k] = 1000.0 / float(target)


@njit
def run_constant(tick0, tick1, tier, cap_fps, tgt_ms, st, gpu_tab, cpu_tab, clocks, cfrac, volt, dev_f, dev_i,
                 k_frame, head_noise, noise_table, ambient_c, battery_start_pct, acc, hist, hist_first, tl,
                 obs):
    """Ticks tick0 .. tick1 - 1 of every device under governors that decide the same every tick
    (`fixed`, `fixed-capped`): the tier, cap and target stay as they are."""
    for t in range(tick0, tick1):
        t_end = (t + 1) * TICK_S
        tick(t, t_end, t_end <= FIRST_MINUTE_S + 1e-9, tier, cap_fps, tgt_ms, st, gpu_tab, cpu_tab, clocks,
             cfrac, volt, dev_f, dev_i, k_frame, head_noise, noise_table, ambient_c, battery_start_pct, acc,
             hist, hist_first, tl, obs)
