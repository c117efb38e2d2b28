"""Technique comparisons on the same frames: normalized Blinn-Phong vs the GGX reference (same Fresnel,
same (1.04 - roughness), same precision of the lobe's argument: the lobe's shape is the only difference),
and the paths without sRGB hardware (gamma 2.0 with sqrt, the talk's pow 1/2.2, the exact sRGB curves in
the shader, gamma space) vs true sRGB. Metrics: PSNR (dB, RGB) and SSIM (luma)."""

from __future__ import annotations

from dataclasses import dataclass

import moderngl
import numpy as np

from renderer.arena_renderer import ArenaRenderer, FrameResult
from renderer.image_metrics import psnr, ssim
from renderer.tiers import Tier, get_tier

COMPARE_VIEWS: tuple[tuple[str, float], ...] = (("battle", 1.0), ("close", 4.0))


@dataclass
class Comparison:
    name: str
    psnr_db: float
    ssim: float
    detail: dict[str, float]

    def to_dict(self) -> dict[str, object]:
        return {"name": self.name, "psnr_db": round(self.psnr_db, 2), "ssim": round(self.ssim, 4),
                **{k: round(v, 3) for k, v in self.detail.items()}}


def _frames(ctx: moderngl.Context, tier: Tier, size: tuple[int, int], ggx: bool = False,
            views: tuple[tuple[str, float], ...] = COMPARE_VIEWS) -> tuple[list[FrameResult], ArenaRenderer]:
    r = ArenaRenderer(ctx, tier, size, shading_ggx=ggx)
    try:
        return [r.render(t, cam) for cam, t in views], r
    finally:
        r.release()


def _metrics(a: list[FrameResult], b: list[FrameResult]) -> tuple[float, float]:
    p = float(np.mean([psnr(x.image, y.image) for x, y in zip(a, b, strict=True)]))
    s = float(np.mean([ssim(x.image, y.image) for x, y in zip(a, b, strict=True)]))
    return p, s


def _lit_alu(frames: list[FrameResult]) -> float:
    """Fragment-weighted ALU per fragment of the lit passes of a frame set."""
    passes = [p for f in frames for p in f.passes if p.target == "screen"]
    return float(np.average([p.alu_per_fragment for p in passes], weights=[p.fragments or 1 for p in passes]))


def blinn_phong_vs_ggx(ctx: moderngl.Context, size: tuple[int, int], tier: str = "ultra") -> Comparison:
    base = get_tier(tier).model_copy(update={"render_scale": 1.0})
    bp, _ = _frames(ctx, base, size)
    gg, _ = _frames(ctx, base, size, ggx=True)
    p, s = _metrics(bp, gg)
    a_bp, a_gg = _lit_alu(bp), _lit_alu(gg)
    return Comparison("normalized Blinn-Phong vs GGX", p, s,
                      {"alu_blinn_phong": a_bp, "alu_ggx": a_gg, "alu_ratio": a_bp / a_gg})


def gamma_vs_srgb(ctx: moderngl.Context, size: tuple[int, int], tier: str = "ultra") -> list[Comparison]:
    base = get_tier(tier).model_copy(update={"render_scale": 1.0})
    ref, _ = _frames(ctx, base.model_copy(update={"gamma": "srgb"}), size)
    out = []
    frames = {}
    for mode in ("gamma-2.0", "gamma-2.0-pow", "srgb-shader", "gamma"):
        frames[mode], _ = _frames(ctx, base.model_copy(update={"gamma": mode}), size)
        p, s = _metrics(frames[mode], ref)
        out.append(Comparison(f"{mode} vs sRGB", p, s,
                              {"alu": _lit_alu(frames[mode]), "alu_srgb": _lit_alu(ref)}))
    # without sRGB hardware the effects blend on encoded values whatever the curve, which is most of
    # what separates any of these paths from the hardware's; against the exact curves in the shader,
    # which blend the same way, the curve is the only difference
    exact = frames["srgb-shader"]
    for mode in ("gamma-2.0", "gamma-2.0-pow"):
        p, s = _metrics(frames[mode], exact)
        out.append(Comparison(f"{mode} vs sRGB curves in the shader", p, s,
                              {"alu": _lit_alu(frames[mode]), "alu_srgb": _lit_alu(exact)}))
    return out


def report(ctx: moderngl.Context, size: tuple[int, int] = (640, 360)) -> list[Comparison]:
    return [blinn_phong_vs_ggx(ctx, size), *gamma_vs_srgb(ctx, size)]
