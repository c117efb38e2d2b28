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


def skin_defines(tier: Tier) -> dict[str, int]:
    """skinning.glsl's switches for the tier: DQ always reads hardware-filtered (2 reads per influence);
    the matrix palette fetches both keyframes (6 reads, the talk's count); "cpu" uploads skinned vertices."""
    if tier.skinning == "rigid":
        return {}
    if tier.skinning == "cpu":
        return {"SKINNING": 0, "SKIN_DRAW": 1}
    return {"SKINNING": 2 if tier.skinning == "dq" else 1, "SKIN_MP_FILTERED": 0, "SKIN_DQ_SCALE": 0,
            "SKIN_BLEND": 0, "SKIN_DRAW": 1, "SKIN_INFLUENCES": tier.skin_influences}


def tier_programs(tier: Tier, shading_ggx: bool = False) -> list[ProgramVariant]:
    base = tier.defines(shading_ggx)
    skin = skin_defines(tier)
    unit_vs = "skin_feedback.vert.glsl" if skin else "mesh.vert.glsl"
    # static shadow: the floor reads its lightmap (LIGHTMAP 1), props their atlas (LIGHTMAP 2), units the
    # floor's where each vertex's sun ray meets it (STATIC_SHADOW_VERTEX)
    units = {**base, "LIGHTMAP": 0, "STATIC_SHADOW_VERTEX": 1, "INSTANCED": 1, **skin,
             **({"SKIN_TINT": 1} if skin else {})}
    out = [
        ProgramVariant("floor", "mesh.vert.glsl", "floor.frag.glsl", {**base, "LIGHTMAP": 1, "INSTANCED": 0}),
        ProgramVariant("props", "mesh.vert.glsl", "lit.frag.glsl", {**base, "LIGHTMAP": 2, "INSTANCED": 0}),
        ProgramVariant("units", unit_vs, "lit.frag.glsl", units),
        ProgramVariant("vfx", "vfx.vert.glsl", "vfx.frag.glsl", {**base, **tier.vfx_defines()}),
    ]
    if tier.dynamic_shadows:
        shadow_vs = "skin_feedback.vert.glsl" if skin else "depth.vert.glsl"
        out.insert(0, ProgramVariant("shadow", shadow_vs, "depth.frag.glsl",
                                     {**base, "INSTANCED": 1, **skin, **({"SKIN_TINT": 1} if skin else {})}))
    return out


def all_programs() -> list[tuple[Tier, ProgramVariant]]:
    return [(t, p) for t in load_tiers().tiers for p in tier_programs(t)]
