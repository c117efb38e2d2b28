"""Procedural textures of the arena, made from a seed: albedo (sRGB-encoded), material, environment map.

Material texture channels: R = roughness, G = metalness, B = reflectivity (linear, never decoded).
"""

from __future__ import annotations

import numpy as np
from scipy.ndimage import gaussian_filter


def _noise(rng: np.random.Generator, size: int, sigma: float) -> np.ndarray:
    n = gaussian_filter(rng.standard_normal((size, size)), sigma, mode="wrap")
    return (n - n.mean()) / (n.std() + 1e-9)


def _rgba8(rgb: np.ndarray, alpha: np.ndarray | float = 1.0) -> np.ndarray:
    h, w = rgb.shape[:2]
    out = np.empty((h, w, 4), np.uint8)
    out[..., :3] = np.clip(np.rint(rgb * 255), 0, 255)
    out[..., 3] = np.clip(np.rint(np.broadcast_to(alpha, (h, w)) * 255), 0, 255)
    return out


def floor_textures(seed: int, size: int = 512, tiles: int = 4) -> tuple[np.ndarray, np.ndarray]:
    """Stone slabs with grout and a few polished, wet-looking patches: (albedo, material) RGBA8."""
    rng = np.random.default_rng(seed)
    y, x = np.mgrid[0:size, 0:size] / size * tiles
    cell_x, cell_y = np.floor(x).astype(int), np.floor(y).astype(int)
    fx, fy = x - cell_x, y - cell_y
    grout = np.minimum(np.minimum(fx, 1 - fx), np.minimum(fy, 1 - fy)) < 0.03
    tint = rng.uniform(0.8, 1.15, (tiles, tiles))[cell_y % tiles, cell_x % tiles]
    n = _noise(rng, size, 3.0)
    base = np.array([0.55, 0.50, 0.44])
    albedo = base * (tint * (1 + 0.08 * n))[..., None]
    albedo[grout] = [0.22, 0.2, 0.18]
    wet = gaussian_filter(rng.standard_normal((size, size)), 24, mode="wrap")
    wet = np.clip((wet / wet.std() - 0.8) * 2.0, 0, 1)
    rough = np.clip(0.75 - 0.55 * wet + 0.05 * n, 0.08, 1.0)
    rough[grout] = 0.95
    material = np.stack([rough, np.zeros_like(rough), 0.3 + 0.6 * wet], axis=-1)
    return _rgba8(albedo), _rgba8(material)


def prop_textures(seed: int, size: int = 256) -> tuple[np.ndarray, np.ndarray]:
    """Weathered stone with bronze bands (metallic) for pillars, crates and walls."""
    rng = np.random.default_rng(seed + 1)
    n = _noise(rng, size, 2.0)
    v = np.mgrid[0:size, 0:size][0] / size
    band = (np.abs(((v * 4) % 1.0) - 0.5) < 0.06)[..., None]
    stone = np.array([0.5, 0.47, 0.42]) * (1 + 0.1 * n)[..., None]
    bronze = np.array([0.78, 0.55, 0.3])
    albedo = np.where(band, bronze, stone)
    rough = np.where(band[..., 0], 0.3, np.clip(0.8 + 0.05 * n, 0, 1))
    metal = np.where(band[..., 0], 1.0, 0.0)
    refl = np.where(band[..., 0], 1.0, 0.2)
    return _rgba8(albedo), _rgba8(np.stack([rough, metal, refl], axis=-1))


def unit_textures(seed: int, size: int = 128) -> tuple[np.ndarray, np.ndarray]:
    """Cloth (rough, tinted per instance) with polished steel plates (metallic)."""
    rng = np.random.default_rng(seed + 2)
    n = _noise(rng, size, 1.5)
    u, v = np.mgrid[0:size, 0:size][::-1] / size
    plate = ((np.sin(u * 6 * np.pi) > 0.3) & (v > 0.35))[..., None]
    cloth = np.array([0.85, 0.85, 0.85]) * (1 + 0.06 * n)[..., None]
    steel = np.array([0.75, 0.76, 0.78])
    albedo = np.where(plate, steel, cloth)
    rough = np.where(plate[..., 0], 0.25, 0.85)
    metal = np.where(plate[..., 0], 1.0, 0.0)
    return _rgba8(albedo), _rgba8(np.stack([rough, metal, np.where(plate[..., 0], 1.0, 0.1)], axis=-1))


# Cube-map face order of GL_TEXTURE_CUBE_MAP_POSITIVE_X .. NEGATIVE_Z, with each face's
# (forward, right, up) so that texel (s, t) maps to a direction per the GL spec's face table.
_CUBE_AXES = (
    ((1, 0, 0), (0, 0, -1), (0, -1, 0)),
    ((-1, 0, 0), (0, 0, 1), (0, -1, 0)),
    ((0, 1, 0), (1, 0, 0), (0, 0, 1)),
    ((0, -1, 0), (1, 0, 0), (0, 0, -1)),
    ((0, 0, 1), (1, 0, 0), (0, -1, 0)),
    ((0, 0, -1), (-1, 0, 0), (0, -1, 0)),
)


def sky_radiance(d: np.ndarray, sun_dir: np.ndarray) -> np.ndarray:
    """Linear sky: zenith-to-horizon gradient, a warm sun glow, a dark ground below the horizon."""
    y = d[..., 1:2]
    zenith = np.array([0.18, 0.32, 0.62])
    horizon = np.array([0.75, 0.72, 0.68])
    ground = np.array([0.16, 0.14, 0.12])
    t = np.clip(y, 0, 1) ** 0.5
    sky = horizon * (1 - t) + zenith * t
    sky = np.where(y < 0, ground + (horizon - ground) * np.exp(8 * y), sky)
    cos_sun = np.clip(d @ sun_dir, -1, 1)[..., None]
    glow = np.array([1.0, 0.85, 0.6]) * (0.6 * np.maximum(cos_sun, 0) ** 32 + 4.0 * (cos_sun > 0.9995))
    return sky + glow


def environment_faces(sun_dir: np.ndarray, size: int = 64) -> list[np.ndarray]:
    """Six sRGB-encoded RGBA8 faces of the sky, in GL face order."""
    c = (np.arange(size) + 0.5) / size * 2 - 1
    sc, tc = np.meshgrid(c, c)
    faces = []
    for fwd, right, up in _CUBE_AXES:
        d = np.asarray(fwd) + sc[..., None] * np.asarray(right) + tc[..., None] * np.asarray(up)
        d = d / np.linalg.norm(d, axis=-1, keepdims=True)
        lin = np.clip(sky_radiance(d, sun_dir) / 1.6, 0, 1)
        faces.append(_rgba8(linear_to_srgb(lin)))
    return faces


def linear_to_srgb(c: np.ndarray) -> np.ndarray:
    c = np.clip(c, 0, 1)
    return np.where(c <= 0.0031308, 12.92 * c, 1.055 * np.power(c, 1 / 2.4) - 0.055)


def srgb_to_linear(c: np.ndarray) -> np.ndarray:
    c = np.clip(c, 0, 1)
    return np.where(c <= 0.04045, c / 12.92, np.power((c + 0.055) / 1.055, 2.4))
