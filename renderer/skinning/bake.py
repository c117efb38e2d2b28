"""Animation textures: every joint sampled at a fixed rate, laid out U = time sample, V = joint.

Layouts (each texel RGBA, one row per joint, all clips of the model side by side along U):
- matrix palette: 3 textures, texture r holds row r of the joint's 3x4 skinning matrix;
- dual quaternions: texture 0 the real part (x, y, z, w), texture 1 the dual part, and for rigs whose
  joints scale (optional) texture 2 the stretch diagonal (sx, sy, sz, 1), applied before the DQ.
  The diagonal is taken in scene axes: exact for uniform scale and for scale along those axes; other
  stretch (non-uniform scale of a rotated bone) is approximated, and `stretch_residual` says by how much.
  Consecutive samples of a joint are kept in one quaternion hemisphere so hardware filtering is valid.

Clip k occupies texels [start_k, start_k + samples_k): sample i of a clip is its pose at i / rate, and
when the clip's duration is not a whole number of sample periods one more sample holds its last pose.
The U coordinate is in texels (sample units): U = start_k + tau * rate for clip time tau, mapped by
`ClipLayout.u` (which also loops and handles the short last period), so the shader needs no rate:
texel fetches read floor(U) and floor(U) + 1, filtered reads sample at ((U + 0.5) / width, (joint + 0.5)
/ height). Textures are RGBA16F by default (`half`: filterable in GLES 3.0 core, and its error is tiny:
`fidelity skin bake --report`) or RGBA32F, whose filtering needs OES_texture_float_linear on GLES (many
mobile GPUs lack it; renderer/texture_formats.py checks for it before such a bake is uploaded).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from renderer.skinning import dualquat, reference
from renderer.skinning.gltf import SkinnedModel

RATES = (15, 30, 60)
METHODS = ("matrix", "dq")
MAX_WIDTH = 2048  # GLES 3.0's guaranteed GL_MAX_TEXTURE_SIZE
STRETCH_EPS = 1e-5  # below this every joint is treated as rigid and the DQ bake has 2 textures


class BakeError(ValueError):
    """Parameters or a model that cannot be baked; the message names the parameter."""


@dataclass(frozen=True)
class ClipLayout:
    name: str
    start: int  # first texel along U
    samples: int
    duration: float  # seconds
    rate: int

    @property
    def full_periods(self) -> int:
        return min(self.samples - 1, math.floor(self.duration * self.rate + 1e-6))

    def u(self, tau: np.ndarray | float, loop: bool = True) -> np.ndarray:
        """U (texels) of clip time tau: wrapped into [0, duration) when looping, else clamped."""
        tau = np.asarray(tau, np.float64)
        if self.duration <= 0:
            return np.full(tau.shape, float(self.start))
        tau = np.mod(tau, self.duration) if loop else np.clip(tau, 0.0, self.duration)
        full = self.full_periods
        s = tau * self.rate
        tail = self.duration - full / self.rate
        if full < self.samples - 1 and tail > 0:
            s = np.where(s <= full, s, full + (tau - full / self.rate) / tail)
        return self.start + np.minimum(s, self.samples - 1)

    def sample_times(self) -> np.ndarray:
        t = np.arange(self.full_periods + 1) / self.rate
        if self.samples > t.size:
            t = np.append(t, self.duration)
        return t


@dataclass(frozen=True)
class Bake:
    method: str  # matrix | dq
    rate: int
    half: bool
    clips: tuple[ClipLayout, ...]
    textures: tuple[np.ndarray, ...]  # each (joints, width, 4), float32 or float16
    stretch_residual: float = 0.0  # dq: largest off-diagonal stretch term the diagonal drops

    @property
    def width(self) -> int:
        return int(self.textures[0].shape[1])

    @property
    def height(self) -> int:
        return int(self.textures[0].shape[0])

    @property
    def scaled(self) -> bool:
        return self.method == "dq" and len(self.textures) == 3

    @property
    def texture_bytes(self) -> int:
        return int(self.textures[0].nbytes)

    @property
    def total_bytes(self) -> int:
        return sum(int(t.nbytes) for t in self.textures)

    @property
    def format(self) -> str:
        return "RGBA16F" if self.half else "RGBA32F"

    def clip(self, name: str | None = None) -> ClipLayout:
        if name is None:
            return self.clips[0]
        for c in self.clips:
            if c.name == name:
                return c
        raise BakeError(f"no clip {name!r} in the bake (clips: {', '.join(c.name for c in self.clips)})")

    def describe(self) -> dict[str, object]:
        return {
            "method": self.method, "rate": self.rate, "format": self.format,
            "textures": len(self.textures), "width": self.width, "height": self.height,
            "bytes_per_texture": self.texture_bytes, "bytes": self.total_bytes,
            "clips": [{"name": c.name, "start_u": c.start, "samples": c.samples, "duration_s": c.duration}
                      for c in self.clips],
        }

    # -- what the GPU reads, on the CPU (the GPU-vs-CPU oracle and the accuracy measurement) ------
    def _fetch(self, tex: int, u: np.ndarray, filtered: bool, filter_bits: int | None) -> np.ndarray:
        """Texture `tex` at U (N,) for every joint -> (N, J, 4) float64, read as the shader reads it.

        Texel-fetch reads interpolate floor(U) and floor(U) + 1 with the exact fraction; filtered reads
        do the same with the hardware's weight, modelled as the fraction rounded to `filter_bits` bits
        (mobile GPUs have about 8; None: exact, as llvmpipe).
        """
        data = self.textures[tex].astype(np.float64)
        u = np.asarray(u, np.float32).astype(np.float64)  # the attribute is a float32
        i0 = np.clip(np.floor(u).astype(np.int64), 0, self.width - 1)
        a = u - i0
        if filtered and filter_bits is not None:
            a = np.round(a * 2.0**filter_bits) / 2.0**filter_bits
        i1 = np.minimum(i0 + 1, self.width - 1)
        lo, hi = data[:, i0].transpose(1, 0, 2), data[:, i1].transpose(1, 0, 2)
        return lo + a[:, None, None] * (hi - lo)

    def sample_matrices(self, u: np.ndarray, filtered: bool = False,
                        filter_bits: int | None = None) -> np.ndarray:
        """Matrix palette at U (N,) -> (N, J, 3, 4): both keyframes rebuilt and interpolated."""
        if self.method != "matrix":
            raise BakeError("sample_matrices needs a matrix-palette bake")
        return np.stack([self._fetch(r, u, filtered, filter_bits) for r in range(3)], axis=2)

    def sample_dq(self, u: np.ndarray, filter_bits: int | None = None
                  ) -> tuple[np.ndarray, np.ndarray, np.ndarray | None]:
        """Filtered DQ parts at U (N,) -> real, dual (N, J, 4) and stretch diagonal (N, J, 3) or None."""
        if self.method != "dq":
            raise BakeError("sample_dq needs a dual-quaternion bake")
        real = self._fetch(0, u, True, filter_bits)
        dual = self._fetch(1, u, True, filter_bits)
        stretch = self._fetch(2, u, True, filter_bits)[..., :3] if self.scaled else None
        return real, dual, stretch


def check(method: str, rate: int) -> None:
    if method not in METHODS:
        raise BakeError(f"method {method!r}: expected one of {', '.join(METHODS)}")
    if rate not in RATES:
        raise BakeError(f"rate {rate}: expected one of {', '.join(map(str, RATES))} samples per second")


def layout(model: SkinnedModel, rate: int) -> tuple[ClipLayout, ...]:
    clips, start = [], 0
    for c in model.clips:
        full = math.floor(c.duration * rate + 1e-6)
        samples = full + 1 + (1 if c.duration - full / rate > 1e-6 else 0)
        clips.append(ClipLayout(name=c.name, start=start, samples=samples, duration=c.duration, rate=rate))
        start += samples
    if start > MAX_WIDTH:
        raise BakeError(f"{model.name}: {start} samples at {rate}/s exceed the {MAX_WIDTH}-texel width "
                        "every GLES 3.0 device supports; bake at a lower rate or split the clips")
    return tuple(clips)


def pose_matrices(model: SkinnedModel, clips: Sequence[ClipLayout]) -> np.ndarray:
    """Exact skinning matrices at every texel: (width, J, 4, 4)."""
    return np.concatenate([reference.joint_matrices(model, model.clip(c.name), c.sample_times())
                           for c in clips])


def bake(model: SkinnedModel, method: str, rate: int, half: bool = True,
         scale: bool | None = None) -> Bake:
    """Bake every clip of `model`. `scale`: the DQ stretch texture (None: only when some joint scales)."""
    check(method, rate)
    clips = layout(model, rate)
    mats = pose_matrices(model, clips)
    dtype = np.float16 if half else np.float32
    residual = 0.0
    if method == "matrix":
        texs = [np.ascontiguousarray(mats[:, :, r, :].transpose(1, 0, 2)) for r in range(3)]
    else:
        real, dual, stretch = dualquat.from_matrices(mats)
        for c in clips:  # hemisphere continuity inside each clip; clips are never filtered across
            sl = slice(c.start, c.start + c.samples)
            real[sl], dual[sl] = dualquat.align_hemisphere(real[sl], dual[sl], axis=0)
        diag = np.diagonal(stretch, axis1=-2, axis2=-1)
        scaled = np.abs(stretch - np.eye(3)).max() > STRETCH_EPS if scale is None else scale
        texs = [real.transpose(1, 0, 2), dual.transpose(1, 0, 2)]
        if scaled:
            residual = float(np.abs(stretch - diag[..., None] * np.eye(3)).max())
            texs.append(np.concatenate([diag, np.ones((*diag.shape[:-1], 1))], axis=-1).transpose(1, 0, 2))
    return Bake(method=method, rate=rate, half=half, clips=clips,
                textures=tuple(np.ascontiguousarray(t, dtype=dtype) for t in texs),
                stretch_residual=residual)


def hemisphere_violations(b: Bake) -> int:
    """Pairs of neighbouring samples of a joint (inside a clip) whose real parts point apart."""
    if b.method != "dq":
        return 0
    real = b.textures[0].astype(np.float64)
    bad = 0
    for c in b.clips:
        q = real[:, c.start:c.start + c.samples]
        bad += int((np.sum(q[:, 1:] * q[:, :-1], axis=-1) < 0).sum())
    return bad
