"""The benchmark's baseline for `renderer.light_culling.cull_tiles`: the same culling written as plain
per-light and per-tile Python loops, what bench/light_culling.py times the vectorised version against
(tests/test_light_culling.py holds the two to the same answer)."""

from __future__ import annotations

import math

import numpy as np

from renderer.light_culling import (
    DEFAULT_CIRCLE_SAFETY,
    DEFAULT_TILE,
    EPS_CRITERION,
    EPS_PX,
    NEAR_PLANE,
    Method,
    TileLightMask,
    check_inputs,
)


def loop_cull_tiles(
    centers: np.ndarray,
    radii: np.ndarray,
    view: np.ndarray,
    proj: np.ndarray,
    viewport: tuple[int, int],
    tile: int = DEFAULT_TILE,
    method: Method = "auto",
    circle_safety: float = DEFAULT_CIRCLE_SAFETY,
) -> TileLightMask:
    """The same culling as `cull_tiles` written as plain per-light and per-tile Python loops.

    Same masks as `cull_tiles` up to exact ties on a tile edge; the rectangle path is written as the
    floor(min/tile)..floor(max/tile) range rather than the vectorised gap test, which is equivalent.
    """
    c, r, v, _, g = check_inputs(centers, radii, view, proj, viewport, tile, method, circle_safety)
    vm = v.tolist()
    sx, sy, ox, oy = g.sx, g.sy, g.ox, g.oy
    cos_b = 1.0 / circle_safety / (1.0 + EPS_CRITERION)
    sin_b = math.sqrt(1.0 - 1.0 / circle_safety**2) / (1.0 + EPS_CRITERION)
    lights: list[tuple[str, float, float, float, float, float]] = []  # method, x0, x1, y0, y1, circle r^2
    methods: list[str] = []
    for (wx, wy, wz), rad in zip(c.tolist(), r.tolist(), strict=True):
        x, y, z = (m[0] * wx + m[1] * wy + m[2] * wz + m[3] for m in vm[:3])
        dist = [a * x + b * y + cc * z + d for a, b, cc, d in g.planes]
        if any(di < -rad for di in dist):
            code = "culled"
        elif not g.ortho and dist[NEAR_PLANE] < rad:
            code = "fullscreen"
        elif g.ortho:
            code = "aabb" if method == "aabb" else "circle"
        elif method == "auto":
            code = "circle" if -z * sin_b - math.hypot(x, y) * cos_b >= rad else "aabb"
        else:
            code = "circle" if method == "circle" else "aabb"
        methods.append(code)
        if code == "circle":
            if g.ortho:
                px, py, rc = x * sx + ox, y * sy + oy, rad * g.fmax
            else:
                w = -z
                px, py, rc = x / w * sx + ox, y / w * sy + oy, circle_safety * g.fmax * rad / w
            lights.append((code, px, px, py, py, rc * rc))
        elif code == "aabb":
            if g.ortho:
                x0, x1 = x * sx + ox - rad * sx - EPS_PX, x * sx + ox + rad * sx + EPS_PX
                y0, y1 = y * sy + oy - rad * sy - EPS_PX, y * sy + oy + rad * sy + EPS_PX
            else:
                w = -z
                den = w * w - rad * rad
                bounds = []
                for a, s, o in ((x, sx, ox), (y, sy, oy)):
                    t = rad * math.sqrt(a * a + den)
                    bounds += [(a * w - t) / den * s + o - EPS_PX, (a * w + t) / den * s + o + EPS_PX]
                x0, x1, y0, y1 = bounds
            lights.append((code, x0, x1, y0, y1, 0.0))
        else:
            lights.append((code, 0.0, 0.0, 0.0, 0.0, 0.0))

    tiles_x, tiles_y, size = g.tiles_x, g.tiles_y, g.tile
    ranges = []  # per light: tile column and row range of the rectangle lights
    for code, x0, x1, y0, y1, _ in lights:
        if code == "aabb":
            ranges.append((max(math.floor(x0 / size), 0), min(math.floor(x1 / size), tiles_x - 1),
                           max(math.floor(y0 / size), 0), min(math.floor(y1 / size), tiles_y - 1)))
        else:
            ranges.append((0, -1, 0, -1))
    rows = []
    for ty in range(tiles_y):
        ry0, ry1 = ty * size, min(ty * size + size, g.height)
        row = []
        for tx in range(tiles_x):
            rx0, rx1 = tx * size, min(tx * size + size, g.width)
            cell = []
            for (code, px, _, py, _, rc2), (cx0, cx1, cy0, cy1) in zip(lights, ranges, strict=True):
                if code == "fullscreen":
                    hit = True
                elif code == "aabb":
                    hit = cx0 <= tx <= cx1 and cy0 <= ty <= cy1
                elif code == "circle":
                    qx, qy = min(max(px, rx0), rx1), min(max(py, ry0), ry1)
                    hit = (px - qx) ** 2 + (py - qy) ** 2 <= rc2
                else:
                    hit = False
                cell.append(hit)
            row.append(cell)
        rows.append(row)
    mask = np.array(rows, dtype=bool).reshape(tiles_y, tiles_x, len(lights))
    return TileLightMask(mask=mask, methods=tuple(methods), tile=g.tile)
