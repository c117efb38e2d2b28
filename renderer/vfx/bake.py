"""The baker: a colour flipbook and its motion-vector sheet from the source, as PNGs plus JSON metadata.

Owns the sheet layout, the motion-vector encoding, and writing and reading baked sheets.

Layout. `frames` cells of `size` x `size` px in a grid of `cols = ceil(sqrt(frames))` columns and
`rows = ceil(frames / cols)` rows, frame k at column k % cols, row k // cols, row 0 first in the PNG and
first in the uploaded texture data (no flips anywhere). Frame k shows the source at
t_k = k * duration / (frames - 1), so phase 0 is the first frame and phase 1 the last (a one-shot effect;
16 frames over 1 s is a 15-interval, ~16 fps flipbook). `color.png` is RGBA8 with premultiplied alpha
(blend with ONE, ONE_MINUS_SRC_ALPHA); unused cells are transparent black.

Motion-vector encoding (`motion.png`, RGB8, same layout and resolution). For every texel of frame k, d
is the offset in frame-UV units (1 = one cell width or height; u right, v down the image, i.e. PNG row
order) from the texel centre to where its content is in frame k + 1, integrated along the source's own
flow from t_k to t_{k+1}. With m = max(|d.x|, |d.y|) and S = `mv_scale` (the largest m in the sheet,
stored in the JSON):

    B = ceil(255 * m / S) / 255                       per-texel scale, B * S >= m
    R = round(127.5 + 127.5 * d.x / (B * S)) / 255    stored around 0.5 (128 is +0.0039 * B * S)
    G = round(127.5 + 127.5 * d.y / (B * S)) / 255
    decode:  d = (RG * 2 - 1) * B * S                 (B = 0 decodes to exactly zero)

Range: |d| <= S per component. Error bound per component: |decoded - d| <= B * S / 255 <= (m + S/255) / 255,
i.e. 1/255 of the texel's own vector plus S/65025, where a plain 8-bit R,G encoding with one global scale
would have S/255 everywhere: B keeps short vectors (the slow edges of the swirl) precise.

Relation to common tools. SideFX Labs' flipbook motion vectors and Unreal's flipbook-with-motion-vectors
material also store R,G around 0.5, but with one global strength per sheet (a material parameter; Labs
suggests a value near 1/FPS) and the opposite sign: their common form samples frame f at `uv + b * mv`,
so their mv is our -d. Unity's VFX Graph uses our sign. To feed our sheet to such a material, invert R and
G (1 - R) and use S as its strength, accepting the loss of B's per-texel precision; engines with a
bottom-left UV origin (OpenGL-style Houdini exports) also invert G.
"""

from __future__ import annotations

import json
import math
from collections.abc import Callable
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray
from PIL import Image, UnidentifiedImageError

from renderer.vfx.source import DURATION_S, SIM_RATE, SwirlSource

U8 = NDArray[np.uint8]
F64 = NDArray[np.float64]

FORMAT = "fidelity-flipbook"
VERSION = 1
META_NAME, COLOR_NAME, MOTION_NAME = "flipbook.json", "color.png", "motion.png"
MIN_FRAMES, MAX_FRAMES = 2, 256
MIN_SIZE, MAX_SIZE = 8, 2048

Progress = Callable[[int], None]


class SheetError(ValueError):
    """A baked sheet that is missing, unreadable, or does not match its metadata."""


@dataclass(frozen=True)
class FlipbookMeta:
    frames: int
    size: int
    cols: int
    rows: int
    duration_s: float
    mv_scale: float  # S: largest |component| of a motion vector, frame-UV units per frame interval
    seed: int | None = None
    source: str = "swirl"

    @property
    def sheet_px(self) -> tuple[int, int]:
        """(width, height) of each sheet texture."""
        return self.cols * self.size, self.rows * self.size

    def frame_time(self, k: int) -> float:
        return k * self.duration_s / (self.frames - 1)

    def to_json(self) -> dict[str, Any]:
        d: dict[str, Any] = {"format": FORMAT, "version": VERSION, **asdict(self)}
        d.update(
            sheet_px=list(self.sheet_px),
            frame_times_s=[round(self.frame_time(k), 9) for k in range(self.frames)],
            color=COLOR_NAME,
            motion=MOTION_NAME,
            alpha="premultiplied",
            motion_encoding={
                "rg": "0.5 + 0.5 * d / (b * mv_scale); d = frame-UV offset to this texel's content in k+1",
                "b": "ceil(255 * max(|d.x|, |d.y|) / mv_scale) / 255",
                "decode": "d = (rg * 2 - 1) * b * mv_scale",
                "axes": "u right, v down the image (PNG row order)",
            },
        )
        return d


@dataclass(frozen=True)
class Flipbook:
    """Both sheets as uint8 arrays ready for texture upload, row 0 first: colour (H, W, 4), motion (H, W, 3)."""

    color: U8
    motion: U8
    meta: FlipbookMeta

    def cell(self, sheet: U8, k: int) -> U8:
        s, cols = self.meta.size, self.meta.cols
        r, c = divmod(k, cols)
        return sheet[r * s : (r + 1) * s, c * s : (c + 1) * s]

    def color_frame(self, k: int) -> U8:
        return self.cell(self.color, k)

    def motion_frame(self, k: int) -> U8:
        return self.cell(self.motion, k)

    def decoded_motion(self, k: int) -> F64:
        return decode_motion(self.motion_frame(k), self.meta.mv_scale)


def check_params(frames: int, size: int) -> None:
    """ValueError with the reason for a frame count or size the baker does not take."""
    if not MIN_FRAMES <= frames <= MAX_FRAMES:
        raise ValueError(
            f"frames must be in [{MIN_FRAMES}, {MAX_FRAMES}] (interpolation needs a next frame), got {frames}"
        )
    if size < MIN_SIZE or size > MAX_SIZE or size & (size - 1):
        # power-of-two cells keep the sheets mip-mappable and block-compressible (ETC2/ASTC)
        raise ValueError(f"size must be a power of two in [{MIN_SIZE}, {MAX_SIZE}] px, got {size}")


def grid_for(frames: int) -> tuple[int, int]:
    cols = math.ceil(math.sqrt(frames))
    return cols, math.ceil(frames / cols)


def to_u8(x: NDArray[np.floating]) -> U8:
    return np.clip(np.rint(np.asarray(x, dtype=np.float64) * 255.0), 0, 255).astype(np.uint8)


def encode_motion(disp: F64, mv_scale: float) -> U8:
    """(..., 2) frame-UV offsets -> (..., 3) uint8 R, G, B as in the module docstring."""
    d = np.asarray(disp, dtype=np.float64)
    m = np.abs(d).max(axis=-1)
    if mv_scale <= 0.0:
        return np.concatenate([np.full(d.shape, 128, np.uint8), np.zeros((*m.shape, 1), np.uint8)], axis=-1)
    b8 = np.clip(np.ceil(m * (255.0 / mv_scale)), 0, 255)  # B * S >= m always: R, G never clip
    s = b8 * (mv_scale / 255.0)
    with np.errstate(divide="ignore", invalid="ignore"):
        unit = np.where(s[..., None] > 0, d / s[..., None], 0.0)
    rg = np.clip(np.rint(127.5 + 127.5 * unit), 0, 255)
    return np.concatenate([rg, b8[..., None]], axis=-1).astype(np.uint8)


def decode_motion(rgb: NDArray[Any], mv_scale: float) -> F64:
    """uint8 (or [0, 1] float, e.g. a filtered texture read) R, G, B -> (..., 2) frame-UV offsets."""
    x = np.asarray(rgb)
    f = x.astype(np.float64) / 255.0 if x.dtype == np.uint8 else x.astype(np.float64)
    return (f[..., :2] * 2.0 - 1.0) * (f[..., 2:3] * mv_scale)


def quantisation_bound(rgb: U8, mv_scale: float) -> F64:
    """Per-texel bound on |decoded - baked| per component: B * S / 255 (half an R/G step)."""
    return rgb[..., 2].astype(np.float64) * (mv_scale / 255.0) / 255.0


def assemble(frames: NDArray[np.floating], disp: F64, *, duration_s: float = DURATION_S,
             seed: int | None = None, source: str = "swirl", mv_scale: float | None = None) -> Flipbook:
    """Sheets from (N, s, s, 4) premultiplied frames and their (N, s, s, 2) forward offsets (frame UV)."""
    n, size = frames.shape[0], frames.shape[1]
    if frames.shape != (n, size, size, 4) or disp.shape != (n, size, size, 2):
        raise ValueError(f"frames {frames.shape}, offsets {disp.shape}: expected (N, s, s, 4), (N, s, s, 2)")
    cols, rows = grid_for(n)
    scale = float(np.abs(disp).max()) if mv_scale is None else float(mv_scale)
    meta = FlipbookMeta(n, size, cols, rows, float(duration_s), scale, seed, source)
    color = np.zeros((rows * size, cols * size, 4), np.uint8)
    motion = np.zeros((rows * size, cols * size, 3), np.uint8)
    motion[..., :2] = 128
    book = Flipbook(color, motion, meta)
    for k in range(n):
        book.color_frame(k)[...] = to_u8(frames[k])
        book.motion_frame(k)[...] = encode_motion(disp[k], scale)
    return book


def bake(frames: int = 16, size: int = 256, seed: int = 0, progress: Progress | None = None) -> Flipbook:
    """Render the swirl source at the N frame times and integrate its flow to the next frame time."""
    check_params(frames, size)
    return bake_source(SwirlSource(seed, size), frames, progress)


def bake_source(src: SwirlSource, frames: int, progress: Progress | None = None) -> Flipbook:
    """`bake` of an existing source (one that caches its maps is reused by the comparison)."""
    check_params(frames, src.size)
    interval = src.duration / (frames - 1)
    times = [k * interval for k in range(frames)]
    color = src.render(times, progress=progress)
    disp = np.empty((frames, src.size, src.size, 2))
    for k, t in enumerate(times):
        # the last frame's vectors point past the end of the effect; phase 1 never reads them (b = 1)
        disp[k] = src.displacement(t, t + interval)
        if progress:
            progress(1)
    return assemble(color, disp, duration_s=src.duration, seed=src.seed, source="swirl")


def bake_steps(frames: int) -> int:
    """Progress units of `bake`: simulation steps plus one per frame's vectors."""
    return round(DURATION_S * SIM_RATE) + frames


def write(book: Flipbook, out_dir: Path) -> list[Path]:
    """color.png, motion.png and flipbook.json into out_dir (created); OSError if it is not writable."""
    out_dir.mkdir(parents=True, exist_ok=True)
    paths = [out_dir / COLOR_NAME, out_dir / MOTION_NAME, out_dir / META_NAME]
    Image.fromarray(book.color, "RGBA").save(paths[0])
    Image.fromarray(book.motion, "RGB").save(paths[1])
    paths[2].write_text(json.dumps(book.meta.to_json(), indent=2) + "\n")
    return paths


def load(directory: Path) -> Flipbook:
    """A baked flipbook back from disk; SheetError names what is missing, unreadable or mismatched."""
    meta_path = directory / META_NAME
    if not meta_path.is_file():
        raise SheetError(f"no flipbook in {directory}: {META_NAME} not found (make one: `fidelity vfx bake`)")
    try:
        raw = json.loads(meta_path.read_text())
        if raw.get("format") != FORMAT or raw.get("version") != VERSION:
            raise SheetError(f"{meta_path}: not a {FORMAT} v{VERSION} file")
        meta = FlipbookMeta(
            frames=int(raw["frames"]), size=int(raw["size"]), cols=int(raw["cols"]), rows=int(raw["rows"]),
            duration_s=float(raw["duration_s"]), mv_scale=float(raw["mv_scale"]),
            seed=None if raw.get("seed") is None else int(raw["seed"]), source=str(raw.get("source", "")),
        )
    except SheetError:
        raise
    except (ValueError, KeyError, TypeError, AttributeError) as exc:
        raise SheetError(f"{meta_path}: unreadable metadata ({type(exc).__name__}: {exc})") from exc
    try:
        check_params(meta.frames, meta.size)
    except ValueError as exc:
        raise SheetError(f"{meta_path}: {exc}") from exc
    if meta.cols * meta.rows < meta.frames or meta.mv_scale < 0:
        raise SheetError(f"{meta_path}: a {meta.cols}x{meta.rows} grid cannot hold {meta.frames} frames")
    color = _read_png(directory / str(raw.get("color", COLOR_NAME)), "RGBA", meta)
    motion = _read_png(directory / str(raw.get("motion", MOTION_NAME)), "RGB", meta)
    return Flipbook(color, motion, meta)


def _read_png(path: Path, mode: str, meta: FlipbookMeta) -> U8:
    if not path.is_file():
        raise SheetError(f"{path} not found (the metadata names it)")
    try:
        with Image.open(path) as img:
            img.load()
            if img.mode != mode:
                raise SheetError(f"{path} is {img.mode}, expected {mode}")
            arr = np.asarray(img, dtype=np.uint8).copy()
    except SheetError:
        raise
    except (UnidentifiedImageError, OSError, SyntaxError) as exc:
        raise SheetError(f"cannot read {path}: {exc}") from exc
    w, h = meta.sheet_px
    if arr.shape[:2] != (h, w):
        raise SheetError(
            f"{path} is {arr.shape[1]}x{arr.shape[0]} px, but the metadata says {meta.cols}x{meta.rows} "
            f"frames of {meta.size} px = {w}x{h}"
        )
    return arr
