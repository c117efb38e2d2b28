"""Static lighting bake for the floor and the props: RGB = baked light (sky occlusion by the props),
A = sun visibility. The floor's lightmap covers the floor (world xz); the props' is an atlas with one
cell per box face (`props_atlas`). Units move, so nothing is baked for them: their vertex stage reads
the floor's sun visibility under each vertex (shaders/static_shadow.glsl).

Baked analytically, by ray casting from floor texels against the props' boxes (slab test):
- A: fraction of a 3x3 grid of sub-texel points whose ray toward the sun leaves the arena unblocked
  (1 = lit, 0 = static shadow; soft edges come from the sub-samples, matching the texel footprint).
- RGB: sky visibility over a fixed cosine-weighted set of hemisphere directions, mapped to
  0.45 + 0.55 * visibility (the sky never goes fully black), times a faint warm bounce tint.
Props' faces are baked the same way from points just off the face; their hemisphere is the face's.
Every lit pass reads its lightmap through the shadow combine (shadow_combine.glsl).
"""

from __future__ import annotations

import hashlib
import os
from functools import lru_cache
from pathlib import Path

import numpy as np

from contracts.cache import user_cache_dir
from renderer.geometry import BOX_FACES
from renderer.scene import Arena, Prop

_SUB = 3  # sub-samples per texel axis for the sun visibility
_AO_DIRS = 24
ATLAS_CELL = 16  # texels per box face side in the props' atlas


def _blocked(origins: np.ndarray, direction: np.ndarray, props: list[Prop]) -> np.ndarray:
    """For rays origins + s * direction (s > 0), True where some prop box is hit."""
    hit = np.zeros(origins.shape[:-1], bool)
    inv = 1.0 / np.where(np.abs(direction) < 1e-12, 1e-12, direction)
    for p in props:
        t0 = (p.lo - origins) * inv
        t1 = (p.hi - origins) * inv
        tmin = np.minimum(t0, t1).max(axis=-1)
        tmax = np.maximum(t0, t1).min(axis=-1)
        hit |= (tmax >= np.maximum(tmin, 0.0)) & (tmax > 0)
    return hit


def _hemisphere(n: int) -> np.ndarray:
    """Fixed cosine-weighted directions (Fibonacci spiral): the bake is deterministic without a seed."""
    k = np.arange(n) + 0.5
    r = np.sqrt(k / n)
    phi = k * np.pi * (3 - np.sqrt(5))
    return np.stack([r * np.cos(phi), np.sqrt(1 - r * r), r * np.sin(phi)], axis=-1)


def bake_lightmap(arena: Arena) -> np.ndarray:
    """(size, size, 4) float32 in [0, 1]; row = z, column = x, covering the whole floor."""
    size, extent = arena.floor.lightmap_size, arena.floor.size
    texel = extent / size
    centres = (np.arange(size) + 0.5) * texel - extent / 2
    gz, gx = np.meshgrid(centres, centres, indexing="ij")
    props = list(arena.props)
    sun = arena.sun.dir
    lit = np.zeros((size, size))
    offsets = ((np.arange(_SUB) + 0.5) / _SUB - 0.5) * texel
    for oz in offsets:
        for ox in offsets:
            o = np.stack([gx + ox, np.full_like(gx, 1e-3), gz + oz], axis=-1)
            lit += ~_blocked(o, sun, props)
    lit /= _SUB * _SUB
    o = np.stack([gx, np.full_like(gx, 1e-3), gz], axis=-1)
    sky = np.zeros((size, size))
    for d in _hemisphere(_AO_DIRS):
        sky += ~_blocked(o, d, props)
    sky /= _AO_DIRS
    light = (0.45 + 0.55 * sky)[..., None] * np.array([1.0, 0.97, 0.92])
    return np.concatenate([light, lit[..., None]], axis=-1).astype(np.float32)


def _bake_points(points: np.ndarray, lit_offsets: np.ndarray, basis: np.ndarray, sun: np.ndarray,
                 props: list[Prop]) -> np.ndarray:
    """(F, ..., 4) RGBA of F faces' surface points (F, ..., 3): A from sun rays at points + lit_offsets
    (F, K, 3), RGB from hemisphere rays about each face's normal (basis (F, 3, 3): tangent, normal,
    bitangent as rows)."""
    expand = (slice(None),) + (None,) * (points.ndim - 2)
    lit = np.zeros(points.shape[:-1])
    for k in range(lit_offsets.shape[1]):
        lit += ~_blocked(points + lit_offsets[:, k][expand], sun, props)
    lit /= lit_offsets.shape[1]
    sky = np.zeros(points.shape[:-1])
    for d in _hemisphere(_AO_DIRS):
        sky += ~_blocked(points, np.einsum("j,fjk->fk", d, basis)[expand], props)
    sky /= _AO_DIRS
    light = (0.45 + 0.55 * sky)[..., None] * np.array([1.0, 0.97, 0.92])
    return np.concatenate([light, lit[..., None]], axis=-1)


@lru_cache(maxsize=2)
def _props_atlas(arena_json: str) -> tuple[int, bytes]:
    arena = Arena.model_validate_json(arena_json)
    props = list(arena.props)
    cols = _atlas_columns(len(props))
    size = cols * ATLAS_CELL
    a = np.arange(ATLAS_CELL) / (ATLAS_CELL - 1) * 2 - 1  # texel centres from edge to edge of the face
    gu, gw = np.meshgrid(a, a)  # row = w, column = u
    subs = (np.arange(_SUB) + 0.5) / _SUB - 0.5
    pts, offsets, basis = [], [], []
    for p in props:
        half = np.asarray(p.size) / 2
        for n, u, w in BOX_FACES:
            n, u, w = (np.asarray(v, float) for v in (n, u, w))
            pts.append(np.asarray(p.center) + half * (n + gu[..., None] * u + gw[..., None] * w) + 1e-3 * n)
            step_u, step_w = 2 * half @ np.abs(u) / (ATLAS_CELL - 1), 2 * half @ np.abs(w) / (ATLAS_CELL - 1)
            offsets.append([su * step_u * u + sw * step_w * w for su in subs for sw in subs])
            basis.append(np.stack([u, n, w]))
    faces = _bake_points(np.array(pts), np.array(offsets), np.array(basis), arena.sun.dir, props)
    atlas = np.ones((size, size, 4))
    for cell, face in enumerate(faces):
        r, c = (cell // cols) * ATLAS_CELL, (cell % cols) * ATLAS_CELL
        atlas[r : r + ATLAS_CELL, c : c + ATLAS_CELL] = face
    return size, np.clip(np.rint(atlas * 255), 0, 255).astype(np.uint8).tobytes()


def _atlas_columns(props: int) -> int:
    return max(1, int(np.ceil(np.sqrt(6 * props))))


def props_atlas(arena: Arena) -> tuple[int, bytes]:
    """The props' lightmap: (atlas size, RGBA8 rows from v = 0), one ATLAS_CELL^2 cell per box face,
    props in scene order and faces in geometry.BOX_FACES order, cells left to right, then up."""
    return _props_atlas(arena.model_dump_json())


def props_atlas_uv(arena: Arena, face_uv: np.ndarray) -> np.ndarray:
    """Atlas coordinates of the merged props mesh's vertices (geometry.box: 4 a face, faces in order,
    props in order), from each vertex's face uv in [0, 1]: the face's edges land on texel centres, so
    bilinear filtering never reads a neighbouring cell."""
    cols = _atlas_columns(len(arena.props))
    size = cols * ATLAS_CELL
    cell = np.arange(face_uv.shape[0]) // 4
    origin = np.stack([cell % cols, cell // cols], axis=-1) * ATLAS_CELL
    return ((origin + 0.5 + face_uv * (ATLAS_CELL - 1)) / size).astype(np.float32)


def lightmap_rgba8(arena: Arena) -> bytes:
    """The bake as RGBA8 texture data, cached per scene in memory and on disk (a bake takes seconds)."""
    return _rgba8_cached(arena.model_dump_json())


def _cache_file(arena_json: str) -> Path | None:
    """$XDG_CACHE_HOME/fidelity/lightmap/<hash of the scene and this module>.bin; FIDELITY_LIGHTMAP_CACHE=off
    disables it. The module's own source is in the key, so a change to the bake invalidates it."""
    setting = os.environ.get("FIDELITY_LIGHTMAP_CACHE", "")
    if setting == "off":
        return None
    base = Path(setting) if setting else user_cache_dir("lightmap")
    key = hashlib.sha256(arena_json.encode() + Path(__file__).read_bytes()).hexdigest()[:24]
    return base / f"{key}.bin"


@lru_cache(maxsize=2)
def _rgba8_cached(arena_json: str) -> bytes:
    arena = Arena.model_validate_json(arena_json)
    size = arena.floor.lightmap_size * arena.floor.lightmap_size * 4
    path = _cache_file(arena_json)
    if path is not None and path.is_file() and path.stat().st_size == size:
        return path.read_bytes()
    data = np.clip(np.rint(bake_lightmap(arena) * 255), 0, 255).astype(np.uint8).tobytes()
    if path is not None:
        try:
            path.parent.mkdir(parents=True, exist_ok=True)
            tmp = path.with_suffix(f".{os.getpid()}.tmp")
            tmp.write_bytes(data)
            tmp.replace(path)  # whole or not at all: a concurrent reader never sees half a file
        except OSError:
            pass  # a read-only home is no reason to fail: the cache only saves time
    return data


def lightmap_transform(arena: Arena) -> tuple[float, float, float, float]:
    """world xz -> lightmap uv: uv = xz * (a, b) + (c, d)."""
    s = 1.0 / arena.floor.size
    return (s, s, 0.5, 0.5)
