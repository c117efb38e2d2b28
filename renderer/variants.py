"""The shader programs of each tier: which stage files, with which `#define`s. The arena renderer
builds exactly these; statistics and tests enumerate them from here."""

from __future__ import annotations

from dataclasses import dataclass

from renderer.tiers import Tier, load_tiers


@dataclass(frozen=True)
class ProgramVariant:
    name: str  # the pass that uses it
    vertex: str
    fragment: str
    defines: dict[str, int | float]


def tier_programs(tier: Tier, shading_ggx: bool = False) -> list[ProgramVariant]:
    base = tier.defines(shading_ggx)
    out = [
        ProgramVariant("floor", "mesh.vert.glsl", "floor.frag.glsl", {**base, "LIGHTMAP": 1, "INSTANCED": 0}),
        ProgramVariant("props", "mesh.vert.glsl", "lit.frag.glsl", {**base, "LIGHTMAP": 0, "INSTANCED": 0}),
        ProgramVariant("units", "mesh.vert.glsl", "lit.frag.glsl", {**base, "LIGHTMAP": 0, "INSTANCED": 1}),
        ProgramVariant("vfx", "vfx.vert.glsl", "vfx.frag.glsl", {**base, **tier.vfx_defines()}),
    ]
    if tier.dynamic_shadows:
        out.insert(0, ProgramVariant("shadow", "depth.vert.glsl", "depth.frag.glsl", {**base, "INSTANCED": 1}))
    return out


def all_programs() -> list[tuple[Tier, ProgramVariant]]:
    return [(t, p) for t in load_tiers().tiers for p in tier_programs(t)]
