"""The simulation loop, compiled, across devices.

Time advances in control ticks of 1 s. Within a tick every frame of every device is sampled: GPU
work from the cost table at the DVFS step in force, CPU work, sub-frame log-normal noise and rare
spikes, then presentation on vsync intervals when a cap is set, or for every frame onscreen (a
`simulator.present.Presentation`: buffering and composition). Per tick the thermal network, the OS
thermal governor, DVFS, power and battery advance, and each device's governor sees what a real game
would (frame intervals, GPU/CPU work time, thermal headroom) and decides the tier and cap for the
next tick.

A tick of every device is one compiled call (`simulator.engine_tick`, numba); the governors stay
Python objects, called once per device per tick, except `fidelity`, whose step is compiled too
(`simulator.fidelity_step`), and `fixed` and `fixed-capped`, whose decision never changes (no step
to call). `simulator.engine_numpy` is the same model in numpy, the reference: `engine_tick.tick`
adds in the order its arrays do (one running sum over every device's sampled frames, the way its
flat cumsum does), so the two agree to the last bit (tests/test_engine_golden.py). Frames presented
to a display (`presentation`) are run by the reference, whose presentation model
(`simulator.present.intervals`) is a fixed-point iteration over whole arrays.
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np

from contracts.session_metrics import FIRST_MINUTE_S
from governors.base import Decision, Governor, Observation
from governors.fixed import Fixed
from governors.fixed_capped import FixedCapped
from simulator import rng
from simulator.device_model import DeviceModel
from simulator.engine_model import (  # noqa: F401  (the model's constants, where callers have found them)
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
    presentation: Presentation | None = None,
) -> list[DeviceRun]:
    """Without a `presentation`, capped frames wait for a vsync at or after their budget (double
    buffered) and uncapped ones are presented when done, as offscreen; with one, every frame is
    presented to the device's display (simulator.present: vsync, buffering, composition), by the
    reference engine (`simulator.engine_numpy`)."""
    if presentation is not None:
        from simulator import engine_numpy

        return engine_numpy.run_batch(devices, governors, minutes, seed, ambient_c, start_c,
                                      battery_start_pct, progress, presentation)
    n = len(devices)
    assert n == len(governors) and n > 0
    n_ticks = round(minutes * 60.0 / TICK_S)

    # static tables, DVFS padded at the low end so that the top step has one index for everyone
    s_max = max(len(d.clocks_mhz) for d in devices)

    def pad(a: np.ndarray) -> np.ndarray:
        extra = s_max - a.shape[-1]
        return np.concatenate([np.repeat(a[..., :1], extra, axis=-1), a], axis=-1) if extra else a

    gpu_tab = np.ascontiguousarray(np.stack([pad(d.gpu_ms) for d in devices]), dtype=float)  # (N, T, S)
    cpu_tab = np.ascontiguousarray(np.stack([d.cpu_ms for d in devices]), dtype=float)  # (N, T)
    clocks = np.ascontiguousarray(np.stack([pad(d.clocks_mhz) for d in devices]), dtype=float)
    cfrac = np.ascontiguousarray(np.stack([pad(d.clock_fraction) for d in devices]), dtype=float)
    volt = np.ascontiguousarray(np.stack([pad(d.volt) for d in devices]), dtype=float)
    th = [d.thermal for d in devices]
    pw = [d.profile.power for d in devices]
    # per-device constants, one row each (the order `_tick` reads them in)
    dev_f = np.array([
        [t.r_sk for t in th], [t.r_ka for t in th], [t.c_s for t in th], [t.c_k for t in th],
        [t.throttle_c for t in th], [1000.0 / d.refresh_hz for d in devices], [0.0] * n,
        [p.gpu_peak_w.value for p in pw], [p.cpu_game_w for p in pw], [p.soc_idle_w for p in pw],
        [p.display_w for p in pw],
    ], dtype=float)
    dev_i = np.array([[t.hysteresis_c for t in th], [d.battery_wh * 3600.0 for d in devices]], dtype=float)

    names = [d.id for d in devices]
    k_frame = np.array([rng.stream_key(seed, nm, "frames") for nm in names], dtype=np.uint64)
    k_head = np.array([rng.stream_key(seed, nm, "headroom") for nm in names])
    head_bits = rng.hash64(k_head[:, None], np.arange(max(n_ticks, 1), dtype=np.uint64)[None, :])
    head_noise = rng.NORMAL_TABLE[(head_bits >> np.uint64(52)).astype(np.intp)] * HEADROOM_SIGMA
    noise_table = np.exp(NOISE_SIGMA * rng.NORMAL_TABLE)

    # state: SoC and skin temperature, carry, energy, last throttle change, cap step, frame counter
    t0 = float(ambient_c if start_c is None else start_c)
    st = np.zeros((7, n))
    st[0], st[1], st[4], st[5] = t0, t0, -1e9, s_max - 1
    # accumulators: frames, ms, ms on target, janky frames, hottest SoC and skin
    acc = np.zeros((6, n))
    acc[4], acc[5] = t0, t0
    hist = np.zeros((n, HIST_BINS), dtype=np.int64)
    hist_first = np.zeros((n, HIST_BINS), dtype=np.int64)
    tl = np.zeros((9, n, n_ticks))
    obs = np.zeros((5, n))

    decisions: list[Decision] = [g.begin() for g in governors]
    tier = np.array([d.tier for d in decisions], dtype=np.int64)
    cap_fps = np.array([d.cap_fps or 0 for d in decisions], dtype=float)
    tgt_ms = np.array([1000.0 / g.target_fps for g in governors])

    from simulator import engine_tick, fidelity_step  # numba: imported when a run starts

    state = (tier, cap_fps, tgt_ms, st, gpu_tab, cpu_tab, clocks, cfrac, volt, dev_f, dev_i, k_frame,
             head_noise, noise_table, float(ambient_c), float(battery_start_pct), acc, hist, hist_first,
             tl, obs)
    if all(type(g) in (Fixed, FixedCapped) for g in governors):
        # a fixed governor's step returns the same decision every tick and changes nothing: the
        # loop runs compiled with no governor in it
        _in_chunks(n_ticks, progress, lambda t0, t1: engine_tick.run_constant(t0, t1, *state))
        if n_ticks:
            for g in governors:  # the decision it made every tick (it reads nothing of the observation)
                g.decide(Observation(n_ticks * TICK_S, 0, 0.0, 0.0, 0.0, 0.0, None))
    elif fidelity_step.supported(governors):
        # the governors' step compiled too: the whole loop runs compiled, in chunks for `progress`
        p = fidelity_step.pack(governors, n_ticks)
        _in_chunks(n_ticks, progress, lambda t0, t1: engine_tick.run_fidelity(
            t0, t1, *state, p.i, p.f, p.cost, p.measured, p.measured_order, p.probes, p.probe_tier,
            p.head, p.search, p.phases, p.scratch))
        fidelity_step.unpack(p, governors)
    else:
        for tick in range(n_ticks):
            t_end = (tick + 1) * TICK_S
            engine_tick.tick(tick, t_end, t_end <= FIRST_MINUTE_S + 1e-9, *state)
            # governors (plain Python values: one conversion per array, not per element)
            obs_lists = zip(obs[0].astype(np.int64).tolist(), obs[1].tolist(), obs[2].tolist(),
                            obs[3].tolist(), obs[4].tolist(), cap_fps.tolist(), strict=True)
            decided = [g.decide(Observation(t_end, f, ms, g_ms, c_ms, head, int(cap) or None))
                       for g, (f, ms, g_ms, c_ms, head, cap) in zip(governors, obs_lists, strict=True)]
            tier[:] = np.fromiter((d.tier for d in decided), dtype=np.int64, count=n)
            cap_fps[:] = np.fromiter((d.cap_fps or 0 for d in decided), dtype=float, count=n)
            tgt_ms[:] = 1000.0 / np.fromiter((g.target_fps for g in governors), dtype=float, count=n)
            if progress is not None:
                progress((tick + 1) / n_ticks)
    return _runs(devices, governors, minutes, battery_start_pct, n_ticks, dev_i[1], st, acc, hist,
                 hist_first, tl)


def _in_chunks(n_ticks: int, progress: Callable[[float], None] | None,
               run: Callable[[int, int], None]) -> None:
    """A compiled loop over ticks [0, n_ticks): one call, or a hundredth at a time to report
    `progress` between them."""
    chunk = n_ticks if progress is None else max(1, n_ticks // 100)
    for tick0 in range(0, n_ticks, chunk):
        tick1 = min(tick0 + chunk, n_ticks)
        run(tick0, tick1)
        if progress is not None:
            progress(tick1 / n_ticks)


def _runs(devices: list[DeviceModel], governors: list[Governor], minutes: float, battery_start_pct: float,
          n_ticks: int, batt_j: np.ndarray, st: np.ndarray, acc: np.ndarray, hist: np.ndarray,
          hist_first: np.ndarray, tl: np.ndarray) -> list[DeviceRun]:
    t_final = n_ticks * TICK_S
    secs = np.arange(1, n_ticks + 1, dtype=float) * TICK_S
    out = []
    for i, (d, g) in enumerate(zip(devices, governors, strict=True)):
        g.finish(t_final)
        energy = float(st[3, i])
        out.append(
            DeviceRun(
                device=d,
                governor=g,
                frames=int(acc[0, i]),
                total_ms=float(acc[1, i]),
                on_target_ms=float(acc[2, i]),
                jank_frames=round(float(acc[3, i])),
                hist=hist[i].copy(),
                energy_j=energy,
                max_soc_c=float(acc[4, i]),
                max_skin_c=float(acc[5, i]),
                battery_end_pct=float(battery_start_pct - 100.0 * energy / batt_j[i]),
                timeline=Timeline(
                    t_s=secs,
                    fps=tl[0, i].copy(),
                    gpu_ms=tl[1, i].copy(),
                    clock_mhz=tl[2, i].copy(),
                    soc_c=tl[3, i].copy(),
                    skin_c=tl[4, i].copy(),
                    battery_pct=tl[5, i].copy(),
                    power_w=tl[6, i].copy(),
                    tier=tl[7, i].copy(),
                    headroom=tl[8, i].copy(),
                ),
                minutes=minutes,
                hist_first_minute=hist_first[i].copy(),
            )
        )
    return out


def p99_frame_ms(run: DeviceRun) -> float:
    return _p99(run.hist)
