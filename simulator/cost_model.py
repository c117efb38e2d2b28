"""Roofline GPU cost model: frame time of a workload on a profile, at every DVFS step.

Per pass: time = max(ALU work / effective ALU rate, texel work / texel rate, bytes / bandwidth)
+ draw calls x per-draw GPU overhead. ALU and texture rates scale with the GPU clock; DRAM
bandwidth does not, so a bandwidth-bound pass gains nothing from a higher DVFS step. Mediump work
runs at the profile's FP16 rate.
"""

from __future__ import annotations

import tomllib
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import tomli_w

from contracts.workload import RenderPass, TierCost, Workload
from device_profiles.model import GpuProfile

CALIBRATION_FILE = Path(__file__).with_name("data") / "calibration.toml"
# the year the per-year efficiency trend is centred on: a GPU released then has its series' value
TREND_YEAR = 2018


@dataclass(frozen=True)
class CostParams:
    """Global parameters of the model (fitted by `fidelity calibrate`)."""

    alu_util: float = 0.6  # share of peak FP32 rate real shaders reach
    tex_util: float = 0.7
    bw_util: float = 0.7
    draw_us: float = 1.0  # GPU-side state/draw overhead per draw call at max clock
    efficiency: dict[str, float] = field(default_factory=dict)  # per architecture series
    bench_scale: dict[str, float] = field(default_factory=dict)  # per reference workload
    # published result / model, per kind of source: aggregator medians of user submissions run below
    # review measurements (unknown clocks and thermal state); the model itself predicts review-like
    # peaks, which is what the simulator runs
    source_factor: dict[str, float] = field(default_factory=dict)
    # efficiency gained per year of release, beyond the series' own: GPUs of one architecture series
    # launched later reach more of their peak rates (revised cores, framebuffer compression,
    # drivers written for them); fitted across all series
    year_trend: float = 1.0

    def series_efficiency(self, series: str) -> float:
        return self.efficiency.get(series, 1.0)

    def efficiency_of(self, profile: GpuProfile) -> float:
        """The profile's ALU and texture efficiency: its series' value x the trend to its year."""
        return self.series_efficiency(profile.series) * self.year_trend ** (profile.released - TREND_YEAR)

    def to_dict(self) -> dict[str, object]:
        return {
            "alu_util": self.alu_util,
            "tex_util": self.tex_util,
            "bw_util": self.bw_util,
            "draw_us": self.draw_us,
            "efficiency": dict(sorted(self.efficiency.items())),
            "bench_scale": dict(sorted(self.bench_scale.items())),
            "source_factor": dict(sorted(self.source_factor.items())),
            "year_trend": self.year_trend,
        }

    @classmethod
    def from_dict(cls, data: dict[str, object]) -> CostParams:
        return cls(
            alu_util=float(data["alu_util"]),  # type: ignore[arg-type]
            tex_util=float(data["tex_util"]),  # type: ignore[arg-type]
            bw_util=float(data["bw_util"]),  # type: ignore[arg-type]
            draw_us=float(data["draw_us"]),  # type: ignore[arg-type]
            efficiency={k: float(v) for k, v in dict(data["efficiency"]).items()},  # type: ignore[call-overload]
            bench_scale={k: float(v) for k, v in dict(data["bench_scale"]).items()},  # type: ignore[call-overload]
            source_factor={k: float(v) for k, v in dict(data.get("source_factor", {})).items()},  # type: ignore[call-overload]
            year_trend=float(data.get("year_trend", 1.0)),  # type: ignore[arg-type]
        )


def load_params(path: Path = CALIBRATION_FILE) -> CostParams:
    if not path.exists():
        return CostParams()
    with path.open("rb") as fh:
        return CostParams.from_dict(tomllib.load(fh)["params"])


def save_params(params: CostParams, report: dict[str, object], path: Path = CALIBRATION_FILE) -> None:
    body = {"params": params.to_dict(), "report": report}
    path.write_text(
        "# Written by `fidelity calibrate`: global cost-model parameters and fit quality.\n"
        + tomli_w.dumps(body)
    )


def _pixels(p: RenderPass, tier: TierCost, resolution: tuple[int, int]) -> float:
    if p.target == "fixed":
        return float(p.fixed_pixels)
    return resolution[0] * resolution[1] * tier.render_scale**2


@dataclass(frozen=True)
class PassTimes:
    """Each pass of a tier costed at the top DVFS step, by the roofline's three limits (seconds per
    frame): ALU and texture time scale as 1 / clock, DRAM time does not, and the per-draw overhead
    scales as 1 / clock. `workload fit` scales these columns by its factors."""

    alu: np.ndarray  # (passes,)
    tex: np.ndarray
    mem: np.ndarray
    draw: np.ndarray

    def seconds(self, clock_fraction: np.ndarray, alu: float = 1.0, tex: float = 1.0,
                mem: float = 1.0) -> np.ndarray:
        """GPU time of the frame at each clock fraction, with each limit scaled by a factor."""
        c = np.asarray(clock_fraction, dtype=float)[..., None]
        t = np.maximum(np.maximum(alu * self.alu, tex * self.tex) / c, mem * self.mem)
        return (t + self.draw / c).sum(axis=-1)


def pass_times(
    profile: GpuProfile,
    tier: TierCost,
    resolution: tuple[int, int],
    params: CostParams,
    efficiency: float | None = None,
) -> PassTimes:
    eff = params.efficiency_of(profile) if efficiency is None else efficiency
    alu_rate = profile.fp32_gflops.value * 1e9 * params.alu_util * eff
    tex_rate = profile.texel_rate_gtexels.value * 1e9 * params.tex_util * eff
    bw_rate = profile.bandwidth_gbs.value * 1e9 * params.bw_util
    fp16 = profile.fp16_ratio.value
    cols: list[tuple[float, float, float, float]] = []
    for p in tier.passes:
        frags = _pixels(p, tier, resolution) * p.coverage
        alu = frags * p.alu_flops * ((1.0 - p.fp16_fraction) + p.fp16_fraction / fp16)
        alu += p.vertices * p.vertex_flops
        cols.append((alu / alu_rate, frags * p.tex_fetches / tex_rate, frags * p.bytes / bw_rate,
                     p.draw_calls * params.draw_us * 1e-6))
    a, t, m, d = (np.array(c) for c in zip(*cols, strict=True))
    return PassTimes(a, t, m, d)


def tier_gpu_seconds(
    profile: GpuProfile,
    tier: TierCost,
    resolution: tuple[int, int],
    params: CostParams,
    clock_fraction: np.ndarray,
    efficiency: float | None = None,
) -> np.ndarray:
    """GPU time of one frame of `tier`, in seconds, at each clock fraction (f / f_max)."""
    return pass_times(profile, tier, resolution, params, efficiency).seconds(clock_fraction)


def benchmark_fps(
    profile: GpuProfile,
    workload: Workload,
    params: CostParams,
    efficiency: float | None = None,
) -> float:
    """Predicted offscreen FPS of a reference workload at the top DVFS step."""
    assert workload.resolution is not None
    scale = params.bench_scale.get(workload.name, 1.0)
    t = tier_gpu_seconds(
        profile, workload.tiers[0], workload.resolution, params, np.ones(1), efficiency
    )[0]
    return float(1.0 / (t * scale))


def tier_table_ms(
    profile: GpuProfile, workload: Workload, params: CostParams
) -> np.ndarray:
    """GPU ms per frame, shape (tiers, DVFS steps), at the reference device's native resolution."""
    steps = np.asarray(profile.dvfs_mhz, dtype=float) / profile.dvfs_mhz[-1]
    res = workload.resolution or profile.device.resolution
    return np.stack(
        [tier_gpu_seconds(profile, t, res, params, steps) * 1e3 for t in workload.tiers]
    )


def cpu_frame_ms(profile: GpuProfile, tier: TierCost, cpu_scale: float = 1.0) -> float:
    """CPU-side time of a frame: fixed game work plus draw submission, x the game's `cpu_scale`
    (`Workload.cpu_scale`: 1 for the arena the profiles' CPU figures describe)."""
    draws = sum(p.draw_calls for p in tier.passes)
    return cpu_scale * (profile.cpu.frame_fixed_ms + draws * profile.cpu.draw_call_us.value * 1e-3)
