"""Regenerate the renderer's golden images: `python tests/golden/regenerate.py` (on llvmpipe only).

One 320x180 frame per tier (battle camera, t = 1 s) plus the GGX reference and every other colour path
on ultra (true sRGB, the exact sRGB curves in the shader, the talk's pow 1/2.2), compared by
tests/test_renderer.py with one tolerance for all (its test_golden_image says which and why).
Regenerate after a deliberate change to shaders, scene or tiers, look at the new pictures, and commit
them with the change.
"""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE.parents[1]))

SIZE = (320, 180)
CAMERA, TIME = "battle", 1.0


def cases() -> list[tuple[str, str, dict[str, object], bool]]:
    """(file stem, tier, knob overrides, GGX shading)."""
    from renderer.tiers import tier_names

    out: list[tuple[str, str, dict[str, object], bool]] = [(t, t, {}, False) for t in tier_names()]
    out.append(("ultra-ggx", "ultra", {}, True))
    out.append(("ultra-srgb", "ultra", {"gamma": "srgb"}, False))
    out.append(("ultra-srgb-shader", "ultra", {"gamma": "srgb-shader"}, False))
    out.append(("ultra-gamma-2.0-pow", "ultra", {"gamma": "gamma-2.0-pow"}, False))
    return out


def render_case(ctx, tier_name: str, overrides: dict[str, object], ggx: bool) -> np.ndarray:  # type: ignore[no-untyped-def]
    from renderer.arena_renderer import ArenaRenderer
    from renderer.tiers import get_tier

    tier = get_tier(tier_name).model_copy(update=overrides)
    r = ArenaRenderer(ctx, tier, SIZE, shading_ggx=ggx)
    try:
        return r.render(TIME, CAMERA).image
    finally:
        r.release()


def main() -> int:
    from renderer.context import describe, shared_context
    from renderer.credits import CESIUM_MAN, save_png

    ctx = shared_context()
    if "llvmpipe" not in describe(ctx)["renderer"]:
        print(f"golden images are made on llvmpipe, not {describe(ctx)['renderer']}", file=sys.stderr)
        return 1
    for stem, tier, overrides, ggx in cases():
        # the frames show CesiumMan: the credit travels in the PNG's text (drawn in, it would be a golden pixel)
        save_png(render_case(ctx, tier, overrides, ggx), HERE / f"{stem}.png", CESIUM_MAN, draw=False)
        print(f"wrote {HERE / f'{stem}.png'}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
