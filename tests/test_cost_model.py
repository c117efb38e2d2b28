"""The roofline cost model: what scales with the clock, what does not, and FP16."""

from __future__ import annotations

import numpy as np
import pytest

from contracts.workload import RenderPass, TierCost
from device_profiles import get_profile
from device_profiles.model import Figure
from simulator.cost_model import CostParams, cpu_frame_ms, tier_gpu_seconds

PARAMS = CostParams(alu_util=0.5, tex_util=0.5, bw_util=0.5, draw_us=2.0)
RES = (1000, 1000)


def _tier(**kw: float) -> TierCost:
    base = dict(name="p", coverage=1.0, alu_flops=0.0, tex_fetches=0.0, bytes=0.0)
    base.update(kw)
    return TierCost(name="t", quality=1.0, render_scale=1.0, passes=[RenderPass(**base)])  # type: ignore[arg-type]


def test_alu_bound_pass_matches_the_formula_and_scales_with_clock() -> None:
    p = get_profile("adreno-530")
    tier = _tier(alu_flops=100.0)
    t = tier_gpu_seconds(p, tier, RES, PARAMS, np.array([1.0, 0.5]), efficiency=1.0)
    expected = 1e6 * 100.0 / (p.fp32_gflops.value * 1e9 * 0.5)
    assert t[0] == pytest.approx(expected, rel=1e-9)
    assert t[1] == pytest.approx(2 * expected, rel=1e-9)


def test_bandwidth_bound_pass_does_not_gain_from_clock() -> None:
    p = get_profile("adreno-530")
    tier = _tier(alu_flops=1.0, bytes=64.0)
    t = tier_gpu_seconds(p, tier, RES, PARAMS, np.array([1.0, 0.6]), efficiency=1.0)
    expected = 1e6 * 64.0 / (p.bandwidth_gbs.value * 1e9 * 0.5)
    assert t[0] == pytest.approx(expected, rel=1e-9)
    assert t[1] == pytest.approx(t[0], rel=1e-9)


def test_pass_time_is_the_max_of_the_three_roofs() -> None:
    p = get_profile("adreno-530")
    alu = tier_gpu_seconds(p, _tier(alu_flops=50.0), RES, PARAMS, np.ones(1), 1.0)[0]
    tex = tier_gpu_seconds(p, _tier(tex_fetches=10.0), RES, PARAMS, np.ones(1), 1.0)[0]
    both = tier_gpu_seconds(p, _tier(alu_flops=50.0, tex_fetches=10.0), RES, PARAMS, np.ones(1), 1.0)[0]
    assert both == pytest.approx(max(alu, tex), rel=1e-9)


def test_mediump_work_runs_at_the_fp16_rate() -> None:
    p = get_profile("adreno-530")
    fp32 = tier_gpu_seconds(p, _tier(alu_flops=100.0), RES, PARAMS, np.ones(1), 1.0)[0]
    fp16 = tier_gpu_seconds(p, _tier(alu_flops=100.0, fp16_fraction=1.0), RES, PARAMS, np.ones(1), 1.0)[0]
    assert fp16 == pytest.approx(fp32 / p.fp16_ratio.value, rel=1e-9)
    one_x = p.model_copy(update={"fp16_ratio": Figure(
        value=1.0, unit="x", source="derived", source_type="derived (family default)",
        derivation="test")})
    same = tier_gpu_seconds(one_x, _tier(alu_flops=100.0, fp16_fraction=1.0), RES, PARAMS, np.ones(1), 1.0)[0]
    assert same == pytest.approx(fp32, rel=1e-9)


def test_draw_calls_cost_gpu_and_cpu_time() -> None:
    p = get_profile("adreno-530")
    none = tier_gpu_seconds(p, _tier(alu_flops=1.0), RES, PARAMS, np.ones(1), 1.0)[0]
    many = tier_gpu_seconds(p, _tier(alu_flops=1.0, draw_calls=1000), RES, PARAMS, np.ones(1), 1.0)[0]
    assert many - none == pytest.approx(1000 * 2.0e-6, rel=1e-6)
    cpu0 = cpu_frame_ms(p, _tier(alu_flops=1.0))
    cpu1 = cpu_frame_ms(p, _tier(alu_flops=1.0, draw_calls=1000))
    assert cpu1 - cpu0 == pytest.approx(1000 * p.cpu.draw_call_us.value / 1000.0)


def test_render_scale_scales_screen_passes_not_fixed_ones() -> None:
    p = get_profile("adreno-530")
    screen = RenderPass(name="s", coverage=1.0, alu_flops=100.0, tex_fetches=0.0, bytes=0.0)
    fixed = RenderPass(name="f", target="fixed", fixed_pixels=1 << 20, coverage=1.0,
                       alu_flops=100.0, tex_fetches=0.0, bytes=0.0)
    full = TierCost(name="a", quality=1.0, render_scale=1.0, passes=[screen, fixed])
    half = TierCost(name="b", quality=0.5, render_scale=0.5, passes=[screen, fixed])
    t_full = tier_gpu_seconds(p, full, RES, PARAMS, np.ones(1), 1.0)[0]
    t_half = tier_gpu_seconds(p, half, RES, PARAMS, np.ones(1), 1.0)[0]
    rate = p.fp32_gflops.value * 1e9 * 0.5
    assert t_full - t_half == pytest.approx(0.75 * 1e6 * 100.0 / rate, rel=1e-9)
