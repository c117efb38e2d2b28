"""The proof of quality: each runtime method against the source's ground truth at in-between times.

Owns the measurement. For a flipbook of N frames, the evaluation times are the offsets b = 1/4, 1/2, 3/4
of every interval (3 (N - 1) frames; at the defaults they are the source's own 120 Hz frames). Each
method is rendered from the same 8-bit sheets at the same size and scored against the float source:
PSNR over all RGBA channels of all evaluation frames pooled (one MSE), and the mean SSIM of the luma.

Frames to match: the cross-fade is re-baked with more frames over the same second (K = N, then
(N - 1) * j + 1 for j = 1.25, 1.5, 2 ... 8) and scored the same way at its own in-between offsets, over
N - 1 intervals spread across the effect; the first K whose PSNR and SSIM both reach a motion-vector
method's is what the cross-fade needs. Texture memory is that of RGBA8 sheets (4 bytes a texel, no
mips, no compression: block compression scales all of them alike); the motion sheet is RGB8, counted at
4 bytes because GPUs pad RGB8 to RGBA8.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from renderer.image_metrics import psnr, ssim
from renderer.vfx import bake as bake_mod
from renderer.vfx.bake import Flipbook, grid_for, to_u8
from renderer.vfx.interpolate import METHODS, Method, interpolate_pair, render
from renderer.vfx.source import SwirlSource, pixel_grid

OFFSETS = (0.25, 0.5, 0.75)
MATCH_FACTORS = (1.25, 1.5, 2.0, 2.5, 3.0, 4.0, 5.0, 6.0, 8.0)
MV_METHODS: tuple[Method, ...] = ("mv", "mv_symmetric")
BYTES_PER_TEXEL = 4

Progress = Callable[[int], None]


@dataclass(frozen=True)
class Score:
    psnr_db: float
    ssim: float
    psnr_db_by_offset: dict[float, float] = field(default_factory=dict)

    def reaches(self, other: Score) -> bool:
        return self.psnr_db >= other.psnr_db and self.ssim >= other.ssim


@dataclass(frozen=True)
class Comparison:
    frames: int
    size: int
    seed: int
    grid: tuple[int, int]
    eval_times: int
    scores: dict[Method, Score]
    crossfade_curve: dict[int, Score]  # K frames -> cross-fade score
    frames_to_match: dict[Method, int | None]  # None: not reached by the largest K tried
    book: Flipbook = field(repr=False, compare=False)  # the scored sheets

    def margin(self, method: Method, baseline: Method = "crossfade") -> tuple[float, float]:
        a, b = self.scores[method], self.scores[baseline]
        return a.psnr_db - b.psnr_db, a.ssim - b.ssim


def sheet_bytes(frames: int, size: int) -> int:
    cols, rows = grid_for(frames)
    return cols * rows * size * size * BYTES_PER_TEXEL


def score(outputs: NDArray[Any], truth: NDArray[Any], offsets: list[float]) -> Score:
    """Pooled PSNR, mean SSIM, and PSNR per in-between offset, of (T, s, s, 4) images in [0, 1] against
    truth."""
    by = {b: psnr(outputs[[i for i, o in enumerate(offsets) if o == b]],
                  truth[[i for i, o in enumerate(offsets) if o == b]], data_range=1.0)
          for b in sorted(set(offsets))}
    s = float(np.mean([ssim(o, t, data_range=1.0) for o, t in zip(outputs, truth, strict=True)]))
    return Score(psnr(outputs, truth, data_range=1.0), s, by)


def eval_times(frames: int, duration: float, intervals: int | None = None) -> tuple[list[float], list[float]]:
    """(times, offsets) at OFFSETS of `intervals` intervals spread over a flipbook of `frames` frames."""
    n = frames - 1
    ks = sorted({round(x) for x in np.linspace(0, n - 1, min(intervals or n, n))})
    times = [(k + b) * duration / n for k in ks for b in OFFSETS]
    return times, [b for _ in ks for b in OFFSETS]


def compare(frames: int = 16, size: int = 128, seed: int = 0, book: Flipbook | None = None,
            match: bool = True, progress: Progress | None = None) -> Comparison:
    """Score every method of `book` (baked from the seed if not given) against the source."""
    if book is None:
        bake_mod.check_params(frames, size)
        src = SwirlSource(seed, size, cache=True)
        book = bake_mod.bake_source(src, frames, progress=progress)
    elif book.meta.source != "swirl" or book.meta.seed is None:
        raise ValueError(f"the sheet's source {book.meta.source!r} (seed {book.meta.seed}) is not re-simulable")
    else:
        src = SwirlSource(book.meta.seed, book.meta.size, book.meta.duration_s, cache=True)
    meta = book.meta
    times, offsets = eval_times(meta.frames, meta.duration_s)
    truth = src.render(times)
    scores: dict[Method, Score] = {}
    for method in METHODS:
        out = np.stack([render(book, t / meta.duration_s, method) for t in times])
        scores[method] = score(out, truth, offsets)
        if progress:
            progress(1)
    curve: dict[int, Score] = {meta.frames: scores["crossfade"]}
    to_match: dict[Method, int | None] = {
        m: meta.frames if match and scores["crossfade"].reaches(scores[m]) else None for m in MV_METHODS
    }
    if match:
        for j in MATCH_FACTORS:
            pending = [m for m in MV_METHODS if to_match[m] is None]
            if not pending:
                break
            k = math.ceil((meta.frames - 1) * j) + 1
            if k not in curve:
                curve[k] = crossfade_score(src, k, meta.frames - 1)
            for m in pending:
                if curve[k].reaches(scores[m]):
                    to_match[m] = k
            if progress:
                progress(1)
    return Comparison(meta.frames, meta.size, meta.seed, (meta.cols, meta.rows), len(times), scores,
                      dict(sorted(curve.items())), to_match, book)


def compare_steps(match: bool = True) -> int:
    """Progress units of `compare` after the bake."""
    return len(METHODS) + (len(MATCH_FACTORS) if match else 0)


def crossfade_score(src: SwirlSource, frames: int, intervals: int) -> Score:
    """The cross-fade of a `frames`-frame bake of src, at its own in-between offsets over `intervals`."""
    n = frames - 1
    times, offsets = eval_times(frames, src.duration, intervals)
    ks = sorted({math.floor(t * n / src.duration + 1e-9) for t in times})
    key_times = sorted({k * src.duration / n for k in ks} | {(k + 1) * src.duration / n for k in ks})
    rendered = src.render(key_times + times)
    keys = {t: to_u8(f) for t, f in zip(key_times, rendered[: len(key_times)], strict=True)}
    truth = rendered[len(key_times):]
    u, v = pixel_grid(src.size)
    out = []
    for t, b in zip(times, offsets, strict=True):
        k = round(t * n / src.duration - b)
        c0, c1 = keys[k * src.duration / n], keys[(k + 1) * src.duration / n]
        out.append(interpolate_pair(c0, c1, None, 0.0, u, v, b, "crossfade"))
    return score(np.stack(out), truth, offsets)


def to_json(c: Comparison) -> dict[str, Any]:
    def sc(s: Score) -> dict[str, Any]:
        return {"psnr_db": round(s.psnr_db, 3), "ssim": round(s.ssim, 5),
                "psnr_db_by_offset": {str(b): round(p, 3) for b, p in s.psnr_db_by_offset.items()}}

    cross_bytes = sheet_bytes(c.frames, c.size)
    mv_bytes = 2 * cross_bytes
    match: dict[str, Any] = {}
    for m, k in c.frames_to_match.items():
        tried = max(c.crossfade_curve)
        match[m] = {
            "frames": k,
            "reached": k is not None,
            "frames_tried_up_to": tried,
            "texture_bytes": sheet_bytes(k, c.size) if k else None,
            "bytes_ratio_to_motion_vectors": round(sheet_bytes(k, c.size) / mv_bytes, 3) if k else None,
        }
    return {
        "frames": c.frames, "size": c.size, "seed": c.seed, "grid": list(c.grid),
        "eval_times": c.eval_times, "offsets": list(OFFSETS),
        "methods": {m: sc(s) for m, s in c.scores.items()},
        "margins_vs_crossfade": {
            m: {"psnr_db": round(c.margin(m)[0], 3), "ssim": round(c.margin(m)[1], 5)} for m in MV_METHODS
        },
        "texture_bytes": {"crossfade": cross_bytes, "mv": mv_bytes, "mv_symmetric": mv_bytes},
        "crossfade_frames_to_match": match,
        "crossfade_curve": [{"frames": k, **sc(s)} for k, s in c.crossfade_curve.items()],
    }


LABELS: dict[Method, str] = {"step": "step", "crossfade": "cross-fade", "mv": "motion vectors (talk)",
                             "mv_symmetric": "motion vectors (symmetric)"}


def format_table(c: Comparison) -> str:
    cols, rows = c.grid
    lines = [
        f"flipbook: {c.frames} frames of {c.size} px ({cols}x{rows} sheet), seed {c.seed}; "
        f"{c.eval_times} in-between times at b = {', '.join(str(b) for b in OFFSETS)} vs the source",
        f"{'method':28} {'PSNR dB':>8} {'SSIM':>7}   PSNR at b = " + " / ".join(str(b) for b in OFFSETS),
    ]
    for m, s in c.scores.items():
        by = " / ".join(f"{p:5.2f}" for p in s.psnr_db_by_offset.values())
        lines.append(f"{LABELS[m]:28} {s.psnr_db:8.2f} {s.ssim:7.4f}   {by}")
    cross = sheet_bytes(c.frames, c.size)
    for m in MV_METHODS:
        dp, ds = c.margin(m)
        k = c.frames_to_match[m]
        if len(c.crossfade_curve) == 1:
            need = "frames to match not measured"
        elif k is None:
            need = f"cross-fade does not reach it with up to {max(c.crossfade_curve)} frames"
        else:
            need = (f"cross-fade needs {k} frames ({k / c.frames:.2f}x): {_mib(sheet_bytes(k, c.size))} "
                    f"vs {_mib(2 * cross)} for colour + motion")
        lines.append(f"{LABELS[m]}: {dp:+.2f} dB, SSIM {ds:+.4f} over cross-fade; {need}")
    return "\n".join(lines)


def _mib(n: int) -> str:
    return f"{n / 2**20:.2f} MiB"


def write_strip(book: Flipbook, path: Path, interval: int | None = None, b: float = 0.5) -> Path:
    """A labelled PNG: ground truth, step, cross-fade, motion vectors (talk, symmetric), over a dark sky."""
    from PIL import Image, ImageDraw

    meta = book.meta
    k = (meta.frames - 1) // 2 if interval is None else interval
    t = (k + b) * meta.duration_s / (meta.frames - 1)
    src = SwirlSource(meta.seed or 0, meta.size, meta.duration_s)
    truth = src.render([t])[0].astype(np.float64)
    panels = [("ground truth", truth)]
    panels += [(LABELS[m], render(book, t / meta.duration_s, m)) for m in METHODS]
    scale = max(1, 256 // meta.size)
    s, label_h = meta.size * scale, 18
    sky = np.array([0.04, 0.04, 0.09])
    strip = Image.new("RGB", (s * len(panels), s + 2 * label_h), (10, 10, 23))
    draw = ImageDraw.Draw(strip)
    for i, (name, img) in enumerate(panels):
        over = img[..., :3] + (1.0 - img[..., 3:4]) * sky
        tile = Image.fromarray(to_u8(over), "RGB").resize((s, s), Image.Resampling.NEAREST)
        strip.paste(tile, (i * s, label_h))
        draw.text((i * s + 4, 3), name, fill=(235, 235, 235))
        if i:
            p, q = psnr(img, truth, data_range=1.0), ssim(img, truth, data_range=1.0)
            scores = f"PSNR {p:.1f} dB  SSIM {q:.3f}"
            draw.text((i * s + 4, s + label_h + 3), scores, fill=(200, 200, 200))
    draw.text((4, s + label_h + 3), f"t = {t:.3f} s (frame {k} + {b})", fill=(200, 200, 200))
    path.parent.mkdir(parents=True, exist_ok=True)
    strip.save(path)
    return path
