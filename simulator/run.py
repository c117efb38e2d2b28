"""Running governors on devices and summarising the runs (the JSON of `fidelity simulate`)."""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from functools import lru_cache

import numpy as np

from contracts.workload import Workload
from device_profiles import get_profile
from device_profiles.model import GpuProfile
from governors import REGISTRY, GovernorContext, Prior
from simulator import device_model
from simulator.cost_model import CostParams, cpu_frame_ms, load_params, tier_table_ms
from simulator.engine import DeviceRun, p99_frame_ms, run_batch
from simulator.present import Buffering, Composition, presentation_for
from simulator.workload import DEFAULT_GAME, game_workload

REFERENCE_GPU = "adreno-530"  # the studio's reference phone: its tier costs ship with the game


@dataclass(frozen=True)
class RunConfig:
    governor: str = "fidelity"
    minutes: float = 20.0
    seed: int = 0
    ambient_c: float = 25.0
    start_c: float | None = None
    tier: str | None = None  # for fixed governors
    target_fps: int = 30
    workload: str = DEFAULT_GAME
    # present every frame to the device's display (simulator.present): off, frames uncapped by the
    # governor are presented when done, as offscreen
    onscreen: bool = False
    buffering: Buffering = "triple"
    composition: Composition = "gpu"


@lru_cache(maxsize=256)
def device_for(profile_id: str, workload_name: str = "arena") -> device_model.DeviceModel:
    """The device model of a profile running a workload (cached: building it costs the tier table)."""
    return device_model.build(get_profile(profile_id), game_workload(workload_name), params())


def _stored(profile: GpuProfile) -> bool:
    """Whether the profile is a data file (cached by id) or derived at match time (scaled)."""
    try:
        return get_profile(profile.id) is profile
    except KeyError:
        return False


@lru_cache(maxsize=1)
def params() -> CostParams:
    return load_params()


def clear_caches() -> None:
    device_for.cache_clear()
    params.cache_clear()
    nominal_tier_costs.cache_clear()


@lru_cache(maxsize=4)
def nominal_tier_costs(workload_name: str = DEFAULT_GAME) -> tuple[float, ...]:
    """Each tier's GPU time relative to the top tier on the studio's reference GPU: the cost
    table a game ships and its governor (and the server's policy) scale measured FPS by."""
    return workload_tier_costs(game_workload(workload_name))


def workload_tier_costs(w: Workload) -> tuple[float, ...]:
    """`nominal_tier_costs` of a workload given as such (a studio's file, a what-if variant)."""
    table = tier_table_ms(get_profile(REFERENCE_GPU), w, params())
    top = table[:, -1]
    return tuple(float(x / top[-1]) for x in top)


def device_tier_costs(w: Workload, profile: GpuProfile) -> tuple[float, ...]:
    """Each tier's frame time on one GPU relative to its top tier: the GPU time at full clock or the
    CPU-side time, whichever bounds the frame. Where `workload_tier_costs` (the reference GPU's
    table, which a game ships) says every GPU gains alike from a lower tier, this says what this
    GPU gains: a weak GPU bound by bandwidth or by the CPU gains less than the reference."""
    gpu = tier_table_ms(profile, w, params())[:, -1]
    cpu = np.array([cpu_frame_ms(profile, t, w.cpu_scale) for t in w.tiers])
    frame = np.maximum(gpu, cpu)
    return tuple(float(x / frame[-1]) for x in frame)


def context(w: Workload, cfg: RunConfig, prior: Prior | None, refresh_hz: int) -> GovernorContext:
    return GovernorContext(
        tier_names=tuple(t.name for t in w.tiers),
        quality=tuple(t.quality for t in w.tiers),
        nominal_cost=nominal_tier_costs(cfg.workload),
        refresh_hz=refresh_hz,
        tier=None if cfg.tier is None else w.tier_index(cfg.tier),
        target_fps=cfg.target_fps,
        prior=prior,
    )


def simulate_many(
    profiles: list[GpuProfile],
    cfg: RunConfig,
    priors: dict[str, Prior] | None = None,
    progress: Callable[[float], None] | None = None,
) -> list[DeviceRun]:
    if cfg.governor not in REGISTRY:
        raise KeyError(cfg.governor)
    w = game_workload(cfg.workload)
    devices = [device_for(p.id, cfg.workload) if _stored(p)
               else device_model.build(p, w, params()) for p in profiles]
    govs = [
        REGISTRY[cfg.governor](context(w, cfg, (priors or {}).get(d.id), d.refresh_hz))
        for d in devices
    ]
    shown = (presentation_for([d.profile for d in devices], params(), cfg.buffering, cfg.composition)
             if cfg.onscreen else None)
    return run_batch(devices, govs, cfg.minutes, cfg.seed, cfg.ambient_c, cfg.start_c,
                     progress=progress, presentation=shown)


def _r(x: float, nd: int = 2) -> float:
    return float(round(float(x), nd))


def summarize(run: DeviceRun, cfg: RunConfig) -> dict[str, object]:
    g = run.governor
    w = game_workload(cfg.workload)
    tl = run.timeline
    final_tier = int(tl.tier[-1])
    secs = run.total_ms / 1000.0
    avg_power = run.energy_j / (run.minutes * 60.0)
    # quality over time: time-weighted score of the tiers shown
    q = np.array([t.quality for t in w.tiers])[tl.tier.astype(int)]
    return {
        "device": run.device.id,
        "governor": g.name,
        "seed": cfg.seed,
        "minutes": cfg.minutes,
        "ambient_c": cfg.ambient_c,
        "stable_fps": None if g.stable_fps is None else _r(g.stable_fps),
        "stable_tier": None if g.stable_tier is None else w.tiers[g.stable_tier].name,
        "target_fps": g.target_fps,
        "chosen_tier": w.tiers[final_tier].name,
        "phases": [
            {"name": p.name, "start_s": _r(p.start_s, 1), "end_s": _r(p.end_s or 0.0, 1)}
            for p in g.phases
        ],
        "search": [
            {"t_s": _r(s.t_s, 1), "tier": w.tiers[s.tier].name, "fps": _r(s.fps)}
            for s in g.search
        ],
        "summary": {
            "avg_fps": _r(run.frames / secs if secs else 0.0),
            "p99_frame_ms": _r(p99_frame_ms(run)),
            "jank_per_min": _r(run.jank_frames / run.minutes),
            "on_target_pct": _r(100.0 * run.on_target_ms / run.total_ms if run.total_ms else 0.0),
            "avg_power_w": _r(avg_power, 3),
            "battery_drain_pct_per_h": _r(100.0 * avg_power / run.device.battery_wh, 2),
            "max_temp_c": _r(run.max_soc_c, 1),
            "max_skin_c": _r(run.max_skin_c, 1),
            "quality": _r(w.tiers[final_tier].quality, 3),
            "mean_quality": _r(float(q.mean()), 3),
            "quality_changes": g.quality_changes,
        },
    }
