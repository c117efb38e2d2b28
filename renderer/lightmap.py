"""Static lighting bake for the floor: RGB = baked light (sky occlusion by the props), A = sun visibility.

Baked analytically, by ray casting from floor texels against the props' boxes (slab test):
- A: fraction of a 3x3 grid of sub-texel points whose ray toward the sun leaves the arena unblocked
  (1 = lit, 0 = static shadow; soft edges come from the sub-samples, matching the texel footprint).
- RGB: sky visibility over a fixed cosine-weighted set of hemisphere directions, mapped to
  0.45 + 0.55 * visibility (the sky never goes fully black), times a faint warm bounce tint.
The floor shader reads it through the shadow combine (shadow_combine.glsl).
"""

from __future__ import annotations

import hashlib
import os
from functools import lru_cache
from pathlib import Path

import numpy as np

from contracts.cache import user_cache_dir
from renderer.scene import Arena, Prop

_SUB = 3  # sub-samples per texel axis for the sun visibility
_AO_DIRS = 24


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
