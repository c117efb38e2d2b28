"""Thermal and battery physics against the published sustained-performance figures."""

from __future__ import annotations

import numpy as np
import pytest

from device_profiles import get_profile, load_profiles
from simulator.run import RunConfig, simulate_many, summarize

PEAK_S = 30  # "peak" = the first 30 s of a cold run, as a single benchmark pass


@pytest.fixture(scope="module")
def top_tier_runs() -> dict[str, object]:
    profiles = [p for p in load_profiles() if p.id != "generic-gles3-low"]
    # the published figures were measured under heavy GPU-bound loads: reproduce them under one
    runs = simulate_many(profiles, RunConfig(governor="fixed", minutes=32, seed=0, workload="manhattan31"))
    return {r.device.id: r for r in runs}


def test_every_sustained_figure_is_reproduced_within_its_tolerance(top_tier_runs: dict) -> None:
    checked = 0
    for p in load_profiles():
        for fig in p.sustained:
            fps = top_tier_runs[p.id].timeline.fps
            end = int(fig.minutes * 60)
            ratio = fps[end - 60 : end].mean() / fps[:PEAK_S].mean()
            assert abs(ratio - fig.ratio) <= fig.tolerance, (p.id, fig.what, ratio, fig.ratio)
            checked += 1
    assert checked >= 12


def test_throttling_profiles_settle_below_their_first_minute(top_tier_runs: dict) -> None:
    gpu_bound = 0
    for p in load_profiles():
        if p.id == "generic-gles3-low":
            continue
        d = top_tier_runs[p.id].device
        if d.gpu_ms[-1, -1] < d.cpu_ms[-1]:
            continue  # CPU-bound at full clock (the newest flagships): a GPU throttle cannot show
        gpu_bound += 1
        fps = top_tier_runs[p.id].timeline.fps
        first, last = fps[:60].mean(), fps[-300:].mean()
        ratio = p.sustained[0].ratio if p.sustained else p.thermal.family_sustained_ratio
        if ratio < 0.95:
            assert last < 0.98 * first, p.id
        else:
            assert last > 0.95 * first, p.id  # e.g. the iPhone 6 figures: no throttling
    assert gpu_bound >= 80, gpu_bound  # the skip must not hollow the test out


def test_iphone6_stays_at_peak_and_lg_g3_drops_hard(top_tier_runs: dict) -> None:
    a8 = top_tier_runs["powervr-gx6450"].timeline.fps
    g3 = top_tier_runs["adreno-330"].timeline.fps
    assert a8[-300:].mean() / a8[:60].mean() > 0.97
    assert g3[-300:].mean() / g3[:60].mean() < 0.7


def _summary(pid: str, **kw: object) -> dict:
    cfg = RunConfig(**kw)  # type: ignore[arg-type]
    return summarize(simulate_many([get_profile(pid)], cfg)[0], cfg)["summary"]  # type: ignore[return-value]


def test_battery_drain_rises_with_heat() -> None:
    cool = _summary("mali-g71mp8", governor="fixed-capped", tier="medium", minutes=10, ambient_c=15.0)
    hot = _summary("mali-g71mp8", governor="fixed-capped", tier="medium", minutes=10, ambient_c=38.0)
    assert hot["battery_drain_pct_per_h"] > cool["battery_drain_pct_per_h"]
    assert hot["max_temp_c"] > cool["max_temp_c"]


def test_battery_drain_falls_when_fps_is_capped() -> None:
    free = _summary("adreno-630", governor="fixed", tier="high", minutes=10)
    capped = _summary("adreno-630", governor="fixed-capped", tier="high", minutes=10)
    assert capped["battery_drain_pct_per_h"] < 0.8 * free["battery_drain_pct_per_h"]
    assert capped["avg_fps"] < free["avg_fps"]


def test_a_hot_start_throttles_sooner() -> None:
    # the measured arena: at ~200 FPS its CPU heats the die as much as the GPU, so a cold start
    # throttles within the 5 minutes too
    cold = simulate_many([get_profile("adreno-530")],
                         RunConfig(governor="fixed", minutes=5, workload="arena"))[0]
    warm = simulate_many([get_profile("adreno-530")],
                         RunConfig(governor="fixed", minutes=5, start_c=70.0, workload="arena"))[0]
    assert warm.timeline.fps[:120].mean() < cold.timeline.fps[:120].mean()
    assert np.argmax(warm.timeline.clock_mhz < warm.timeline.clock_mhz.max()) < np.argmax(
        cold.timeline.clock_mhz < cold.timeline.clock_mhz.max())


def test_throttle_holds_the_die_near_its_threshold(top_tier_runs: dict) -> None:
    r = top_tier_runs["adreno-530"]
    thr = r.device.thermal.throttle_c
    assert r.timeline.soc_c[-600:].max() < thr + 2.0
    assert r.timeline.soc_c[-600:].mean() > thr - r.device.thermal.hysteresis_c - 2.0


def test_leakage_is_held_past_a_dead_die_and_a_runaway_stays_finite() -> None:
    """A thermal runaway (leakage the network cannot shed) once overflowed exp2 and gave NaN."""
    import dataclasses
    import warnings

    from governors import REGISTRY
    from simulator import power
    from simulator.engine import run_batch
    from simulator.run import context, device_for
    from simulator.workload import game_workload

    with np.errstate(over="raise", invalid="raise"):
        hot = power.gpu_power(np.array([3.0]), np.array([1.0]), np.array([1.0]), np.array([1.0]),
                              np.array([1e6]))
    at_limit = power.gpu_power(np.array([3.0]), np.array([1.0]), np.array([1.0]), np.array([1.0]),
                               np.array([power.LEAK_MAX_C]))
    assert np.isfinite(hot[0]) and hot[0] == at_limit[0]
    d = device_for("adreno-530", "arena")
    # a network 200x as resistive, that never throttles: the die runs away
    th = dataclasses.replace(d.thermal, r_sk=d.thermal.r_sk * 200, c_s=d.thermal.c_s / 200, throttle_c=1e9)
    runaway = dataclasses.replace(d, thermal=th)
    gov = REGISTRY["fixed"](context(game_workload("arena"), RunConfig(governor="fixed"), None, d.refresh_hz))
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        (run,) = run_batch([runaway], [gov], 3.0, 0)
    assert run.max_soc_c > 25_000.0  # far past where the unclamped law overflowed (about 20,540 C)
    assert np.isfinite(run.timeline.soc_c).all() and np.isfinite(run.energy_j)
