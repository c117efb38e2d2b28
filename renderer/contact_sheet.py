"""The contact sheet: every tier side by side, labelled, plus GGX vs Blinn-Phong and gamma-2.0 vs sRGB crops,
and the floor's glossy sun highlight (the `glint` camera: no other view holds it, so only there would
fp16 banding of the specular lobe show)."""

from __future__ import annotations

from pathlib import Path

import moderngl
import numpy as np
from PIL import Image, ImageDraw

from contracts.cli import progress_bar
from renderer.arena_renderer import ArenaRenderer
from renderer.credits import arena_credit, save_png
from renderer.image_metrics import psnr, ssim
from renderer.tiers import Tier, get_tier, load_tiers

LABEL_H = 22
GLINT_CAMERA = "glint"


def _render(ctx: moderngl.Context, tier: Tier, size: tuple[int, int], camera: str, t: float,
            ggx: bool = False) -> tuple[np.ndarray, str]:
    r = ArenaRenderer(ctx, tier, size, shading_ggx=ggx)
    try:
        f = r.render(t, camera)
        return f.image, f.unit_model
    finally:
        r.release()


def _labelled(img: np.ndarray, text: str) -> Image.Image:
    h, w = img.shape[:2]
    out = Image.new("RGB", (w, h + LABEL_H), (20, 20, 24))
    out.paste(Image.fromarray(img), (0, LABEL_H))
    ImageDraw.Draw(out).text((6, 5), text, fill=(235, 235, 235))
    return out


def _crop(img: np.ndarray) -> np.ndarray:
    """The centre half of the frame, where the point lights and specular are."""
    h, w = img.shape[:2]
    return img[h // 4 : h // 4 + h // 2, w // 4 : w // 4 + w // 2]


def contact_sheet(ctx: moderngl.Context, out: Path, size: tuple[int, int], camera: str = "battle",
                  t: float = 1.0, progress: bool = True) -> dict[str, object]:
    tiers = load_tiers().tiers
    ultra = get_tier("ultra").model_copy(update={"render_scale": 1.0})
    jobs = len(tiers) + 4
    bar = progress_bar("contact sheet", jobs, "frame", enabled=progress)
    frames = {}
    models: set[str] = set()
    for tier in tiers:
        frames[tier.name], model = _render(ctx, tier, size, camera, t)
        models.add(model)
        bar.update(1)
    ref = frames["ultra"]
    # the crops come from frames at twice the size, so a crop is as big as a tier's picture
    big = (2 * size[0], 2 * size[1])
    ggx, _ = _render(ctx, ultra, big, "close", 4.0, ggx=True)
    bar.update(1)
    bp, _ = _render(ctx, ultra, big, "close", 4.0)
    bar.update(1)
    srgb, _ = _render(ctx, ultra.model_copy(update={"gamma": "srgb"}), big, "close", 4.0)
    bar.update(1)
    glint, _ = _render(ctx, ultra, size, GLINT_CAMERA, t)  # the whole view: the highlight is off-centre
    bar.update(1)
    bar.close()
    row1 = [_labelled(frames[tr.name], f"{tr.name}  SSIM vs ultra {ssim(frames[tr.name], ref):.3f}")
            for tr in tiers]
    crops = [
        _labelled(_crop(bp), "normalized Blinn-Phong"),
        _labelled(_crop(ggx), f"GGX  (BP vs GGX: {psnr(bp, ggx):.1f} dB, SSIM {ssim(bp, ggx):.3f})"),
        _labelled(_crop(bp), "gamma 2.0 (c*c, sqrt)"),
        _labelled(_crop(srgb), f"true sRGB  (gamma-2.0 vs sRGB: {psnr(bp, srgb):.1f} dB)"),
        _labelled(glint, "sun highlight on a wet patch (ultra, glint)"),
    ]
    w1 = sum(i.width for i in row1)
    w2 = sum(i.width for i in crops)
    sheet = Image.new("RGB", (max(w1, w2), row1[0].height + crops[0].height), (20, 20, 24))
    x = 0
    for im in row1:
        sheet.paste(im, (x, 0))
        x += im.width
    x = 0
    for im in crops:
        sheet.paste(im, (x, row1[0].height))
        x += im.width
    credit = next((c for c in map(arena_credit, sorted(models)) if c), None)
    save_png(sheet, out, credit)
    return {"path": str(out), "size": list(sheet.size),
            "ssim_vs_ultra": {tr.name: round(ssim(frames[tr.name], ref), 4) for tr in tiers},
            "crops": ["blinn-phong@close", "ggx@close", "gamma-2.0@close", "srgb@close",
                      f"ultra@{GLINT_CAMERA}"]}
