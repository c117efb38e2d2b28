"""Vertex error of baked skinning against the exact reference, as a fraction of the bounding-box diagonal.

At seeded random times in every clip: `bake` error (the shader's result, via the CPU mirror, against
the exact skinning of the same method: what sampling, filtering and half floats cost) and `vs LBS`
error (against the exact linear blend glTF defines: for DQ that adds the method's own difference).
Filtered reads model a mobile GPU's 8-bit filter weights; llvmpipe filters exactly, so on it the
filtered rows are pessimistic.
"""

from __future__ import annotations

from collections.abc import Callable, Iterator
from dataclasses import asdict, dataclass

import numpy as np

from renderer.skinning import bake as bakes
from renderer.skinning import mirror, reference
from renderer.skinning.gltf import SkinnedModel
from renderer.skinning.gpu import variant_for

HARDWARE_FILTER_BITS = 8
VARIANTS = ("mp", "mp-filtered", "dq")


@dataclass(frozen=True)
class Row:
    model: str
    variant: str  # mp | mp-filtered | dq | dq+scale
    rate: int
    format: str
    reads: int  # texture reads per influence
    bytes: int
    max: float  # bake error, fraction of the diagonal
    rms: float
    lbs_max: float  # against exact LBS
    lbs_rms: float

    def as_dict(self) -> dict[str, object]:
        return asdict(self)


@dataclass(frozen=True)
class Reference:
    """Exact LBS and DQ skinning of a model at seeded random times (computed once, shared by all bakes)."""

    model: SkinnedModel
    times: tuple[tuple[int, np.ndarray], ...]  # (clip index, clip times)
    lbs: np.ndarray  # (T, V, 3)
    dq: np.ndarray

    @property
    def diagonal(self) -> float:
        return self.model.mesh.bbox_diagonal


def reference_at(model: SkinnedModel, samples: int = 24, seed: int = 0) -> Reference:
    rng = np.random.default_rng(seed)
    per_clip = max(1, samples // len(model.clips))
    times, lbs, dq = [], [], []
    for ci, clip in enumerate(model.clips):
        tau = np.sort(rng.uniform(0.0, clip.duration, per_clip)) if clip.duration > 0 else np.zeros(per_clip)
        times.append((ci, tau))
        for mats in reference.joint_matrices(model, clip, tau):
            lbs.append(reference.skin(model.mesh, mats, "matrix")[0])
            dq.append(reference.skin(model.mesh, mats, "dq")[0])
    return Reference(model=model, times=tuple(times), lbs=np.stack(lbs), dq=np.stack(dq))


def _errors(got: np.ndarray, want: np.ndarray, diag: float) -> tuple[float, float]:
    d = np.linalg.norm(got - want, axis=-1)
    return float(d.max() / diag), float(np.sqrt(np.mean(d * d)) / diag)


def measure(ref: Reference, b: bakes.Bake, filtered: bool = False,
            filter_bits: int | None = HARDWARE_FILTER_BITS) -> Row:
    """One bake read as `variant_for(b, filtered)` reads it, against the reference."""
    mesh = ref.model.mesh
    v = variant_for(b, filtered=filtered)
    got = []
    for ci, tau in ref.times:
        u = b.clips[ci].u(tau)
        got.append(mirror.skin(mesh, b, u, filtered=v.filtered,
                               filter_bits=filter_bits if v.filtered else None)[0])
    p = np.concatenate(got)
    want = ref.dq if b.method == "dq" else ref.lbs
    mx, rms = _errors(p, want, ref.diagonal)
    lmx, lrms = _errors(p, ref.lbs, ref.diagonal)
    return Row(model=ref.model.name, variant=v.label, rate=b.rate, format=b.format,
               reads=v.reads_per_influence, bytes=b.total_bytes, max=mx, rms=rms, lbs_max=lmx, lbs_rms=lrms)


def combos(rates: tuple[int, ...] = bakes.RATES,
           halves: tuple[bool, ...] = (False, True)) -> Iterator[tuple[str, int, bool]]:
    for rate in rates:
        for half in halves:
            for variant in VARIANTS:
                yield variant, rate, half


def table(model: SkinnedModel, rates: tuple[int, ...] = bakes.RATES, halves: tuple[bool, ...] = (False, True),
          samples: int = 24, seed: int = 0, progress: Callable[[int], None] | None = None) -> list[Row]:
    """Every variant x rate x format; `progress(1)` after each row."""
    ref = reference_at(model, samples, seed)
    rows, cache = [], {}
    for variant, rate, half in combos(rates, halves):
        method = "dq" if variant == "dq" else "matrix"
        key = (method, rate, half)
        if key not in cache:
            cache[key] = bakes.bake(model, method, rate, half)
        rows.append(measure(ref, cache[key], filtered=variant == "mp-filtered"))
        if progress:
            progress(1)
    return rows


def format_table(rows: list[Row]) -> str:
    head = (f"{'model':<14} {'variant':<12} {'rate':>4} {'format':<8} {'reads':>5} {'bytes':>8} "
            f"{'max %':>8} {'rms %':>8} {'vsLBS max %':>11} {'vsLBS rms %':>11}")
    lines = [head, "-" * len(head)]
    for r in rows:
        lines.append(f"{r.model:<14} {r.variant:<12} {r.rate:>4} {r.format:<8} {r.reads:>5} {r.bytes:>8} "
                     f"{100 * r.max:>8.4f} {100 * r.rms:>8.4f} "
                     f"{100 * r.lbs_max:>11.4f} {100 * r.lbs_rms:>11.4f}")
    return "\n".join(lines)
