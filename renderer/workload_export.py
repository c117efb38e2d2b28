"""Measured tier costs and quality: render every tier, read its per-pass figures, score it against ultra.

The result is the workload file the simulator costs (`contracts/data/arena_workload.toml`, validated
against the contract `contracts.workload.Workload` before it is written; the renderer does not import
the simulator). Figures per pass, averaged over the scoring views:
- coverage: fragments that passed the depth test (occlusion query) / target pixels
- alu_flops, fp16_fraction, tex_fetches: the compiled variant's operation counts (renderer/op_cost.py:
  spirv-opt -O statistics from glslang, or the source estimate without the tools), the point-light loop
  scaled by the measured lights per tile; relaxed-precision (mediump) operations are the fp16 share
- bytes: (render-target bytes stored + texture bytes read) / fragments
- vertices, vertex_flops, draw_calls: what was submitted
Quality: mean SSIM (luma, Wang et al. 2004) of the tier's frame against ultra's at the same output
size, over the views below; ultra is 1 by definition.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import moderngl
import numpy as np

from contracts.workload import ARENA_WORKLOAD_FILE, write_workload
from renderer.arena_renderer import ArenaRenderer, FrameResult, PassStats
from renderer.context import describe
from renderer.image_metrics import ssim
from renderer.tiers import Tier, load_tiers

WORKLOAD_FILE = ARENA_WORKLOAD_FILE
# (camera, time): the default battle view plus a flank and a close strong-perspective view
VIEWS: tuple[tuple[str, float], ...] = (("battle", 1.0), ("flank", 2.5), ("close", 4.0))
EXPORT_SIZE = (960, 540)
TOP_TIER = "ultra"


@dataclass
class TierMeasure:
    tier: Tier
    frames: list[FrameResult]
    quality: float
    ssim_per_view: list[float]


def _mean_pass(stats: list[PassStats]) -> dict[str, object]:
    frags = sum(p.fragments for p in stats)
    n = len(stats)
    s0 = stats[0]
    coverage = float(np.mean([p.coverage for p in stats]))
    w = [p.fragments for p in stats] if frags else [1] * n

    def wavg(key: str) -> float:
        return float(np.average([getattr(p, key) for p in stats], weights=w))

    bytes_total = sum(p.bytes_written + p.bytes_read for p in stats)
    out: dict[str, object] = {"name": s0.name, "target": s0.target}
    if s0.target == "fixed":
        out["fixed_pixels"] = s0.target_pixels
    out |= {
        "coverage": round(coverage, 5),
        "alu_flops": round(wavg("alu_per_fragment"), 2),
        "fp16_fraction": round(wavg("fp16_fraction"), 4),
        "tex_fetches": round(wavg("tex_per_fragment"), 3),
        "bytes": round(bytes_total / frags, 3) if frags else 0.0,
        "vertices": round(float(np.mean([p.vertices for p in stats]))),
        "vertex_flops": round(float(np.mean([p.alu_per_vertex for p in stats])), 2),
        "draw_calls": round(float(np.mean([p.draw_calls for p in stats]))),
    }
    return out


def measure_tiers(ctx: moderngl.Context, size: tuple[int, int] = EXPORT_SIZE,
                  views: tuple[tuple[str, float], ...] = VIEWS,
                  progress: Callable[[str], None] | None = None) -> list[TierMeasure]:
    tiers = load_tiers().tiers
    frames: dict[str, list[FrameResult]] = {}
    for tier in tiers:
        if progress:
            progress(tier.name)
        r = ArenaRenderer(ctx, tier, size)
        try:
            frames[tier.name] = [r.render(t, cam) for cam, t in views]
        finally:
            r.release()
    top = frames[TOP_TIER]
    out = []
    for tier in tiers:
        scores = [ssim(f.image, ref.image) for f, ref in zip(frames[tier.name], top, strict=True)]
        out.append(TierMeasure(tier, frames[tier.name], float(np.mean(scores)), scores))
    return out


def workload_document(ctx: moderngl.Context, measures: list[TierMeasure], size: tuple[int, int],
                      views: tuple[tuple[str, float], ...] = VIEWS) -> dict[str, object]:
    gl = describe(ctx)
    tiers = []
    for m in measures:
        names = [p.name for p in m.frames[0].passes]
        passes = [_mean_pass([f.passes[i] for f in m.frames]) for i in range(len(names))]
        tiers.append({
            "name": m.tier.name,
            "quality": round(m.quality, 4),
            "render_scale": m.tier.render_scale,
            "knobs": m.tier.knobs(),
            "passes": passes,
        })
    return {
        "name": "arena",
        "description": "top-down battle arena: lightmapped floor and props, sun shadow map, up to 4 "
        "tile-culled point lights, 40 instanced units",
        "provenance": (
            f"measured by `fidelity workload export` on {gl['renderer']} ({gl['version']}) at "
            f"{size[0]}x{size[1]} output, views {', '.join(f'{c}@{t}s' for c, t in views)}, units "
            f"{measures[0].frames[0].unit_model}; fragments from occlusion queries, ALU/texture counts from "
            f"{measures[0].frames[0].op_counts}, mediump share at the FP16 rate; quality = mean SSIM "
            "against ultra"
        ),
        "tiers": tiers,
    }


def export(ctx: moderngl.Context, path: Path = WORKLOAD_FILE, size: tuple[int, int] = EXPORT_SIZE,
           progress: Callable[[str], None] | None = None) -> dict[str, object]:
    measures = measure_tiers(ctx, size, VIEWS, progress)
    doc = workload_document(ctx, measures, size)
    write_workload(doc, path, header=(
        "Written by `fidelity workload export` (renderer/workload_export.py): the arena's quality tiers as\n"
        "measured by the renderer, read by the simulator. Do not edit by hand; re-export instead."))
    return doc
