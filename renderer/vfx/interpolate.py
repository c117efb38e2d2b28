"""CPU reference of the flipbook runtime: step, cross-fade, the talk's motion vectors, and a symmetric variant.

Owns the methods' formulas, which `renderer/shaders/flipbook.glsl` implements on the GPU, and the
mapping from a method to the shader's defines. With t = phase * (frames - 1), f = min(floor(t), frames - 2)
and b = t - f (so phase 1 is the last frame, b = 1), and d the decoded motion vector (bake.py):

    step          C_f(uv)
    crossfade     mix(C_f(uv), C_f+1(uv), b)
    mv            the talk's three steps: 1) c0 = C_f(uv) and d = MV_f(uv), read at the same UV;
                  2) uv_next = uv + (1 - b) * d, where the content at uv at time f + b is in frame f+1;
                  3) mix(c0, C_f+1(uv_next), b)
    mv_symmetric  also warps the current frame to time f + b: c0 = C_f(uv - b * d), then as mv

For a pure translation mv_symmetric is exact; mv is exact in its next-frame term only, and its error is
the current frame's stale read, weighted 1 - b. That beats a cross-fade's double image where the motion
is large against the detail, but where the content is smooth at the scale of one frame's motion the
cross-fade's two errors cancel to first order and the stale read's does not: on the swirl at 128-256 px
the talk's version lands within about 1 dB of the cross-fade, the symmetric one 8-15 dB above it
(compare.py). Both cost three texture reads (one vector, two colours).

Sampling is bilinear with texel centres at (i + 0.5) / size and clamp-to-edge on each cell, as the GPU
samples a LINEAR texture with the shader's per-cell clamp; the motion sheet is filtered before decoding,
as a texture read is.
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any, Literal

import numpy as np
from numpy.typing import NDArray

from renderer.vfx.bake import Flipbook, decode_motion
from renderer.vfx.source import pixel_grid

F64 = NDArray[np.float64]
Method = Literal["step", "crossfade", "mv", "mv_symmetric"]
METHODS: tuple[Method, ...] = ("step", "crossfade", "mv", "mv_symmetric")

SHADER_PATH = Path(__file__).resolve().parents[1] / "shaders" / "flipbook.glsl"
DEFINES: dict[Method, tuple[str, ...]] = {
    "step": ("VFX_STEP",),
    "crossfade": (),
    "mv": ("VFX_MOTION_VECTORS",),
    "mv_symmetric": ("VFX_MOTION_VECTORS", "VFX_MV_SYMMETRIC"),
}


def shader_defines(method: Method) -> str:
    """The `#define` lines that select `method` in flipbook.glsl (the includer puts them before it)."""
    return "".join(f"#define {name}\n" for name in DEFINES[method])


def frame_and_blend(phase: float, frames: int) -> tuple[int, float]:
    """(f, b): the current frame and the blend towards f + 1, for phase in [0, 1] (clamped)."""
    t = min(max(float(phase), 0.0), 1.0) * (frames - 1)
    f = min(math.floor(t), frames - 2)
    return f, t - f


def bilinear(tex: NDArray[Any], u: F64, v: F64) -> F64:
    """Bilinear read of an (H, W, C) uint8 ([0, 1] after /255) or float image, clamp-to-edge."""
    h, w = tex.shape[:2]
    x, y = np.asarray(u) * w - 0.5, np.asarray(v) * h - 0.5
    x0, y0 = np.floor(x), np.floor(y)
    fx, fy = (x - x0)[..., None], (y - y0)[..., None]
    ix, iy = x0.astype(np.int64), y0.astype(np.int64)
    # clamping each tap's index, not the coordinate, is exactly GL's CLAMP_TO_EDGE for LINEAR
    xi0, xi1 = np.clip(ix, 0, w - 1), np.clip(ix + 1, 0, w - 1)
    yi0, yi1 = np.clip(iy, 0, h - 1) * w, np.clip(iy + 1, 0, h - 1) * w
    flat = tex.reshape(h * w, -1)
    scale = 1.0 / 255.0 if tex.dtype == np.uint8 else 1.0

    def tap(i: NDArray[np.int64]) -> F64:
        return np.take(flat, i, axis=0).astype(np.float64) * scale

    top = tap(yi0 + xi0) * (1.0 - fx) + tap(yi0 + xi1) * fx
    bottom = tap(yi1 + xi0) * (1.0 - fx) + tap(yi1 + xi1) * fx
    return top * (1.0 - fy) + bottom * fy


def interpolate_pair(c0: NDArray[Any], c1: NDArray[Any], m0: NDArray[Any] | None, mv_scale: float,
                     u: F64, v: F64, b: float, method: Method) -> F64:
    """One method between two cells (frame f, frame f+1, f's encoded motion) at frame-UV (u, v), blend b."""
    if method == "step":
        return bilinear(c0, u, v)
    if method == "crossfade":
        return bilinear(c0, u, v) * (1.0 - b) + bilinear(c1, u, v) * b
    if method not in ("mv", "mv_symmetric"):
        raise ValueError(f"unknown method {method!r} (choose from {', '.join(METHODS)})")
    if m0 is None:
        raise ValueError(f"method {method!r} needs the motion-vector sheet")
    # 1) the current pixel and its vector, from the same UV (the motion sheet is filtered, then decoded)
    d = decode_motion(bilinear(m0, u, v), mv_scale)
    if method == "mv_symmetric":
        cur = bilinear(c0, u - b * d[..., 0], v - b * d[..., 1])
    else:
        cur = bilinear(c0, u, v)
    # 2) where the content at uv at time f + b sits in frame f + 1; 3) blend the two reads
    nxt = bilinear(c1, u + (1.0 - b) * d[..., 0], v + (1.0 - b) * d[..., 1])
    return cur * (1.0 - b) + nxt * b


def sample(book: Flipbook, u: F64, v: F64, phase: float, method: Method) -> F64:
    """The flipbook at frame-UV (u, v) and phase in [0, 1], premultiplied RGBA in [0, 1]."""
    f, b = frame_and_blend(phase, book.meta.frames)
    motion = book.motion_frame(f) if method in ("mv", "mv_symmetric") else None
    return interpolate_pair(book.color_frame(f), book.color_frame(f + 1), motion, book.meta.mv_scale,
                            u, v, b, method)


def render(book: Flipbook, phase: float, method: Method, size: int | None = None) -> F64:
    """A (size, size, 4) image of the flipbook at `phase`, sampled at pixel centres (default: cell size)."""
    u, v = pixel_grid(size or book.meta.size)
    return sample(book, u, v, phase, method)
