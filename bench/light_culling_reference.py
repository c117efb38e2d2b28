"""The exact per-pixel answer of tile light culling, the yardstick of `renderer.light_culling.cull_tiles`:
the tests' oracle (tests/test_light_culling.py: nothing missed) and the bench's tightness figures
(bench/light_culling.py: false positives per method). Slow on purpose: it tests every pixel centre's
view ray against every sphere, so it is out of the renderer, which never needs it.
"""

from __future__ import annotations

import numpy as np

from renderer.light_culling import DEFAULT_CIRCLE_SAFETY, DEFAULT_TILE, TileLightMask, check_inputs


def reference_tiles(
    centers: np.ndarray,
    radii: np.ndarray,
    view: np.ndarray,
    proj: np.ndarray,
    viewport: tuple[int, int],
    tile: int = DEFAULT_TILE,
) -> np.ndarray:
    """Exact per-pixel answer, bool (tiles_y, tiles_x, N): tile has light i iff the view ray through the
    centre of one of its pixels meets sphere i between the near and far planes. Slow: a yardstick."""
    c, r, v, _, g = check_inputs(centers, radii, view, proj, viewport, tile, "auto", DEFAULT_CIRCLE_SAFETY)
    p = g.p
    eye = c @ v[:3, :3].T + v[:3, 3]
    ndc_x = (np.arange(g.width) + 0.5) * (2.0 / g.width) - 1.0
    ndc_y = (np.arange(g.height) + 0.5) * (2.0 / g.height) - 1.0
    pad_y, pad_x = g.tiles_y * g.tile, g.tiles_x * g.tile
    out = np.zeros((g.tiles_y, g.tiles_x, len(r)), dtype=bool)
    hit = np.zeros((pad_y, pad_x), dtype=bool)
    if g.ortho:
        x = (ndc_x - p[3]) / p[0]
        y = ((ndc_y - p[7]) / p[5])[:, None]
    else:
        u = (ndc_x + p[2]) / p[0]
        vv = ((ndc_y + p[6]) / p[5])[:, None]
        dd = u * u + vv * vv + 1.0  # |d|^2 for the ray direction d = (u, v, -1), parametrised by depth
    for i, ((cx, cy, cz), rad) in enumerate(zip(eye.tolist(), r.tolist(), strict=True)):
        if g.ortho:
            q = (x - cx) ** 2 + (y - cy) ** 2
            inside = q <= rad * rad
            h = np.sqrt(np.maximum(rad * rad - q, 0.0))
            inside &= (-cz + h >= g.near) & (-cz - h <= g.far)
        else:
            dc = u * cx + vv * cy - cz
            disc = dc * dc - dd * (cx * cx + cy * cy + cz * cz - rad * rad)
            inside = disc >= 0.0
            sq = np.sqrt(np.maximum(disc, 0.0))
            inside &= ((dc + sq) / dd >= g.near) & ((dc - sq) / dd <= g.far)
        hit[: g.height, : g.width] = inside
        out[:, :, i] = hit.reshape(g.tiles_y, g.tile, g.tiles_x, g.tile).any(axis=(1, 3))
    return out


def _pair(mask: np.ndarray | TileLightMask, reference: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    m = np.asarray(mask.mask if isinstance(mask, TileLightMask) else mask, dtype=bool)
    ref = np.asarray(reference, dtype=bool)
    if m.shape != ref.shape:
        raise ValueError(f"mask and reference shapes differ: {m.shape} vs {ref.shape}")
    return m, ref


def false_positives(mask: np.ndarray | TileLightMask, reference: np.ndarray) -> int:
    """Tile-light pairs in the mask that the exact reference does not have (wasted shading)."""
    m, ref = _pair(mask, reference)
    return int(np.count_nonzero(m & ~ref))


def missed(mask: np.ndarray | TileLightMask, reference: np.ndarray) -> int:
    """Tile-light pairs of the exact reference that the mask lacks (visible lighting errors; must be 0)."""
    m, ref = _pair(mask, reference)
    return int(np.count_nonzero(ref & ~m))
