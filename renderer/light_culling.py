"""CPU tile light culling: which sphere lights can touch each screen tile ("simplified Forward+").

This module owns the CPU half of the tiled forward shading of "Shading of Spellsouls" (GDC 2018):
given N sphere lights (world centre, radius), the camera (`view`, `proj`, OpenGL conventions, column
vectors) and the viewport, it says for every 64x64 tile (row ty, column tx, GL window coordinates,
y up, i.e. the fragment shader's `ivec2(gl_FragCoord.xy) / 64`) which lights may reach one of its
pixels. The answer must be conservative (a light that lights a pixel is never left out of its tile);
extra tile-light pairs only cost shading time. The exact per-pixel answer the tests hold the culling
to (`bench/light_culling_reference.py`) and the plain Python baseline the benchmark beats
(`bench/light_culling_loop.py`) live beside the benchmark; they start from `check_inputs` and its
`CameraSetup`, so all three read the camera the same way.

Per light, `cull_tiles` first runs the exact sphere-vs-frustum-plane test, then bounds what is left:

- "culled": entirely behind the near plane, beyond the far plane or outside a side plane: no tile.
- "fullscreen": a perspective sphere that crosses the near plane (z_eye + r > -near): every tile,
  because its projection is unbounded or clipped there. Orthographic projection has no such
  singularity (the disc still bounds the clipped sphere), so it never yields "fullscreen".
- "aabb": the exact screen rectangle of the perspective-projected sphere from its tangent planes
  through the eye (Mara & McGuire, JCGT 2(2), 2013: per axis, the two tangent lines from the eye in
  the x-z and y-z planes), tiles floor(min/tile)..floor(max/tile) clamped to the screen.
- "circle": the projected centre with the orthographic-style radius r * f / z_eye (f: focal length
  in pixels) times `circle_safety`, tested exactly against each tile rectangle (closest point).
  Conservative only where `auto` would pick it; `method="circle"` forces it on every light.

Why the circle needs a safety factor, and when `auto` may use it. For a sphere seen at angle theta
off the view axis with angular radius alpha (sin alpha = r / distance), the true projection is an
ellipse stretched away from the screen centre: on the image plane at distance 1 it spans
tan(theta - alpha)..tan(theta + alpha) radially, while the naive circle has radius
sin(alpha) / cos(theta) around tan(theta). The farthest point of the ellipse from the projected
centre is its outer tip, at sin(alpha) / (cos(theta) cos(theta + alpha)), so the naive circle is
never conservative (not even on axis, where it misses tan - sin) and a circle of k times the naive
radius is conservative exactly when k >= 1 / cos(theta + alpha).

Switch criterion (`auto`): a light uses the circle iff circle_safety * cos(theta + alpha) >= 1,
i.e. theta + alpha <= beta = acos(1 / circle_safety) (17.8 degrees for the default 1.05), which is
the sphere lying inside the cone of half-angle beta about the view axis, and the AABB otherwise.
Orthographic projection always uses the circle, which there is the exact disc (radius r * f, no
safety factor). The circle is therefore conservative wherever `auto` picks it, whatever the factor.

Why 1.05: a larger factor lets more lights use the circle but makes every circle bigger. Near the
axis the circle beats the rectangle (a disc leaves out the rectangle's corner tiles); off axis the
circle must reach the ellipse's outer tip and loses. Summed over an arena camera (60 degree vertical
FOV, 55 degree pitch) and a narrow (25 degree) top-down battle camera, 48 random floor lights each,
3 seeds, 1920x1080, `auto` had these false-positive tile-light pairs: 1.0 (never a circle) 879,
1.02 816, 1.04 776, 1.05 767, 1.06 755, 1.08 770, 1.1 831, 1.15 973. 1.05 is within 2 % of the
best and round; the narrow camera gains most (a third fewer), the 60 degree one hardly. The bench
(bench/light_culling.py) prints the same sweep for its own scenes.

Cost: at 4 lights the time is the number of numpy calls, not arithmetic. Every per-light quantity
that is linear in the eye-space centre and the radius (coordinates, w - r, w + r, plane distances,
the cone test) is a row of one matrix product; the rest is elementwise on a few (4, N) blocks and
one broadcast over (lights, tiles), whose innermost axis is the tiles for few lights and the lights
for many (numpy's inner loop should be the long one). Circle and rectangle share one test: a light
is an interval [lo, hi] per axis plus a radius R (the rectangle is R = 0, the circle lo = hi), and it
touches a tile iff gap_x^2 + gap_y^2 <= R^2, gap being the distance between the light's interval and
the tile's. Constants that depend only on the projection, viewport and tile size are cached.

The view matrix must be rigid (rotation and translation), so that radii mean the same in world and
eye space.
"""

from __future__ import annotations

import math
import operator
from dataclasses import dataclass
from functools import lru_cache
from typing import Literal

import numpy as np

Method = Literal["auto", "circle", "aabb"]
METHODS: tuple[str, ...] = ("auto", "circle", "aabb")

DEFAULT_TILE = 64
DEFAULT_CIRCLE_SAFETY = 1.05

# Screen bounds are widened by this many pixels so that a sphere tangent to a pixel-centre ray
# (where the reference's discriminant is 0 up to rounding) is never lost to a rounding difference.
EPS_PX = 1e-6
# Relative slack on the circle criterion for the same reason.
EPS_CRITERION = 1e-9

_CIRCLE, _AABB, _FULL, _CULLED = 0, 1, 2, 3
_LABELS = ("circle", "aabb", "fullscreen", "culled")
NEAR_PLANE, FAR_PLANE = 4, 5  # indices into CameraSetup.planes: left, right, bottom, top, near, far
# An infinite projection's far plane: a finite stand-in, since inf * 0 in the matrix products is NaN.
_NOWHERE = 1e300

# Every per-light quantity that is linear in (eye-space centre, radius) is one row of a single matrix
# product (see _setup): with 4 lights the cost is the number of numpy calls, not arithmetic. Blocks of
# four rows follow the bound layout [lo_x, lo_y, -hi_x, -hi_y], so that the rest is elementwise.
# [_SX, _KR] and [_W4, _W] are adjacent so that the circle centres and radii are one division.
_SX, _KR, _W4, _W = slice(0, 4), 4, slice(5, 9), 9
_X, _SR, _WMR, _WPR = (slice(10 + 4 * i, 14 + 4 * i) for i in range(4))
_L, _CX, _CY, _NEGR, _F = range(26, 31)
_D = slice(31, 37)
_ROWS = 37
_MANY_LIGHTS = 32  # from here on the tile stage runs with lights as its innermost axis


@dataclass(frozen=True, eq=False)  # eq=False: comparing ndarray fields would raise, identity is the useful eq
class TileLightMask:
    """Which light may touch which tile: mask[ty, tx, i], and how each light was bounded."""

    mask: np.ndarray  # bool (tiles_y, tiles_x, N)
    methods: tuple[str, ...]  # per light: "circle", "aabb", "fullscreen" or "culled"
    tile: int

    def bitmask_u8(self) -> np.ndarray:
        """(tiles_y, tiles_x) uint8 with bit i set iff light i touches the tile: the shader's tile texture."""
        n = self.mask.shape[2]
        if n > 8:
            raise ValueError(f"bitmask_u8 packs at most 8 lights into a uint8, got {n}")
        if n == 0:
            return np.zeros(self.mask.shape[:2], dtype=np.uint8)
        return np.packbits(self.mask, axis=2, bitorder="little")[:, :, 0]

    def lights_per_tile(self) -> float:
        """Mean number of lights per tile (what the fragment shader loops over on average)."""
        return float(self.mask.sum(axis=2).mean())


@dataclass(frozen=True)
class CameraSetup:
    """Everything that depends only on (proj, viewport, tile, circle_safety): computed once, cached."""

    ortho: bool
    near: float
    far: float
    # (37, 4) and (37, 1): row i of the per-light table is (q_eye[i] @ view) @ (centre, 1) + q_r[i] * r.
    q_eye: np.ndarray
    q_r: np.ndarray
    planes: tuple[tuple[float, float, float, float], ...]  # eye space, unit normals, inside positive
    sx: float  # pixels per unit of u (x / w in perspective, x in orthographic)
    sy: float
    ox: float  # window position of u = 0
    oy: float
    fmax: float  # larger of the two scales: a circle of that radius bounds the (maybe anisotropic) ellipse
    # (4, 1, max(tiles_x, tiles_y)): [right, top, -left, -bottom] edge of each tile column and row,
    # less the offsets of the bound rows and their rounding margin. The last column and row stop at
    # the screen, so a light wholly beyond it touches no tile.
    edges4: np.ndarray
    edges4_t: np.ndarray  # the same as (4, max(tiles_x, tiles_y), 1)
    near0: np.ndarray  # 0-d constants: numpy converts Python floats on every call
    near2: np.ndarray
    zero: np.ndarray
    width: int
    height: int
    tile: int
    tiles_x: int
    tiles_y: int
    p: tuple[float, ...]  # proj, row-major


def _readonly(a: np.ndarray) -> np.ndarray:
    a.setflags(write=False)
    return a


@lru_cache(maxsize=64)
def _setup(proj_bytes: bytes, viewport: tuple[int, int], tile: int, circle_safety: float) -> CameraSetup:
    # Argument checks live here, behind the cache, as they only need to run once per camera set-up.
    try:
        width, height = viewport
        width, height, tile = operator.index(width), operator.index(height), operator.index(tile)
    except (TypeError, ValueError) as exc:
        raise ValueError(f"viewport must be (width, height) in whole pixels and tile an int, "
                         f"got {viewport!r}, {tile!r}") from exc
    if width <= 0 or height <= 0:
        raise ValueError(f"viewport must be positive, got {width}x{height}")
    if tile <= 0:
        raise ValueError(f"tile must be positive, got {tile}")
    if not circle_safety >= 1.0:
        raise ValueError(f"circle_safety must be >= 1 (it enlarges the circle), got {circle_safety}")
    circle_safety = float(circle_safety)
    p = np.frombuffer(proj_bytes, dtype=np.float64).reshape(4, 4)
    if not np.isfinite(p).all():
        raise ValueError("proj must be finite")
    ortho = bool(p[3, 3] == 1.0)
    if ortho:
        zero = (p[0, 1], p[0, 2], p[1, 0], p[1, 2], p[2, 0], p[2, 1], p[3, 0], p[3, 1], p[3, 2])
        if any(zero) or p[2, 2] == 0.0:
            raise ValueError("proj looks orthographic (proj[3,3] == 1) but is not of the glOrtho form")
        near = float((1.0 + p[2, 3]) / p[2, 2])
        far = float((p[2, 3] - 1.0) / p[2, 2])
        ox, oy = (1.0 + p[0, 3]) * width / 2.0, (1.0 + p[1, 3]) * height / 2.0
    elif p[3, 2] == -1.0:
        zero = (p[0, 1], p[0, 3], p[1, 0], p[1, 3], p[2, 0], p[2, 1], p[3, 0], p[3, 1], p[3, 3])
        if any(zero):
            raise ValueError("proj looks perspective (proj[3,2] == -1) but is not of the glFrustum form")
        near = float(p[2, 3] / (p[2, 2] - 1.0))
        far = math.inf if p[2, 2] == -1.0 else float(p[2, 3] / (p[2, 2] + 1.0))
        if not near > 0.0:
            raise ValueError(f"perspective proj must have a positive near plane, got near = {near}")
        ox, oy = (1.0 - p[0, 2]) * width / 2.0, (1.0 - p[1, 2]) * height / 2.0
    else:
        raise ValueError("proj must be an OpenGL perspective (proj[3,2] == -1) or orthographic "
                         "(proj[3,3] == 1) matrix")
    if not (p[0, 0] > 0.0 and p[1, 1] > 0.0):
        raise ValueError("proj must not mirror the image (proj[0,0] and proj[1,1] must be positive)")
    if not far > near:
        raise ValueError(f"proj must have far > near, got near = {near}, far = {far}")

    # Gribb-Hartmann: the frustum planes are row3 +/- row0..2 of the projection.
    planes = np.array([p[3] + p[0], p[3] - p[0], p[3] + p[1], p[3] - p[1], p[3] + p[2], p[3] - p[2]])
    if far == math.inf:
        planes[FAR_PLANE] = (0.0, 0.0, 0.0, _NOWHERE)
    else:
        planes[FAR_PLANE] /= np.linalg.norm(planes[FAR_PLANE, :3])
    planes[:FAR_PLANE] /= np.linalg.norm(planes[:FAR_PLANE, :3], axis=1)[:, None]

    sx, sy = float(p[0, 0]) * width / 2.0, float(p[1, 1]) * height / 2.0
    fmax = max(sx, sy)
    # The circle: radius k r / w; inside the cone of half-angle beta = acos(1 / circle_safety) about
    # the view axis iff w sin(beta) - rho cos(beta) >= r (rho: distance from the axis), margin included.
    k = fmax if ortho else circle_safety * fmax
    cos_b = 1.0 / circle_safety / (1.0 + EPS_CRITERION)
    sin_b = math.sqrt(1.0 - 1.0 / circle_safety**2) / (1.0 + EPS_CRITERION)
    ex, ey, ez = np.eye(4)[:3]
    w = -ez
    q = np.zeros((_ROWS, 5))  # columns: eye-space x, y, z, 1 and the radius
    scale4, axis4, sign4 = (sx, sy, sx, sy), (ex, ey, ex, ey), (1.0, 1.0, -1.0, -1.0)
    for i in range(4):
        q[_SX.start + i, :4] = sign4[i] * scale4[i] * axis4[i]
        q[_X.start + i, :4] = axis4[i]
        q[_SR.start + i, 4] = scale4[i]
        q[_W4.start + i, :4] = w
        q[_WMR.start + i] = (*w, -1.0)
        q[_WPR.start + i] = (*w, 1.0)
    q[_W, :4] = w
    q[_KR, 4] = k
    q[_L] = (*(sin_b * w), -1.0)
    q[_CX, :4] = cos_b * ex
    q[_CY, :4] = cos_b * ey
    q[_NEGR, 4] = -1.0
    q[_F] = (*planes[NEAR_PLANE], -1.0)  # distance to the near plane less r: < 0 where the sphere crosses it
    q[_D, :4] = planes

    tiles_x, tiles_y = -(-width // tile), -(-height // tile)
    starts = np.arange(max(tiles_x, tiles_y), dtype=np.float64) * tile
    ends = starts + tile
    edges4 = np.stack([np.minimum(ends, width), np.minimum(ends, height), -starts, -starts])[:, None, :]
    off4 = np.array([ox, oy, -ox, -oy]) - EPS_PX
    return CameraSetup(
        ortho=ortho, near=near, far=far, q_eye=_readonly(q[:, :4].copy()), q_r=_readonly(q[:, 4:].copy()),
        planes=tuple(tuple(float(x) for x in row) for row in planes),
        sx=sx, sy=sy, ox=float(ox), oy=float(oy), fmax=fmax,
        edges4=_readonly(edges4 - off4[:, None, None]),
        edges4_t=_readonly((edges4 - off4[:, None, None]).transpose(0, 2, 1).copy()),
        near0=_readonly(np.array(near)), near2=_readonly(np.array(near * near)), zero=_readonly(np.array(0.0)),
        width=width, height=height, tile=tile, tiles_x=tiles_x, tiles_y=tiles_y,
        p=tuple(float(x) for x in p.ravel()),
    )


@lru_cache(maxsize=16)
def _ones(n: int) -> np.ndarray:
    return _readonly(np.ones((1, n)))


def check_inputs(
    centers: np.ndarray, radii: np.ndarray, view: np.ndarray, proj: np.ndarray,
    viewport: tuple[int, int], tile: int, method: str, circle_safety: float,
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, CameraSetup]:
    """Validated (centres, radii, view, (5, N) stack of [centre; 1; radius], setup): the same checks and
    the same camera set-up for `cull_tiles` and for the reference and baseline it is measured against."""
    c = np.asarray(centers, dtype=np.float64)
    r = np.asarray(radii, dtype=np.float64)
    v = np.asarray(view, dtype=np.float64)
    if c.ndim != 2 or c.shape[1] != 3:
        raise ValueError(f"centers must have shape (N, 3), got {c.shape}")
    if r.shape != (c.shape[0],):
        raise ValueError(f"radii must have shape (N,) = ({c.shape[0]},) to match centers, got {r.shape}")
    if v.shape != (4, 4):
        raise ValueError(f"view must be a 4x4 matrix, got shape {v.shape}")
    pm = np.asarray(proj, dtype=np.float64)
    if pm.shape != (4, 4):
        raise ValueError(f"proj must be a 4x4 matrix, got shape {pm.shape}")
    x = np.concatenate([c.T, _ones(c.shape[0]), r[None]])
    # Sums rather than isfinite().all(), half the numpy calls: a NaN or inf anywhere makes them non-finite.
    if not math.isfinite(float(x.sum()) + float(v.sum())):
        raise ValueError("centers, radii and view must be finite")
    if r.size and float(r.min()) < 0.0:
        raise ValueError(f"radii must be >= 0, got {float(r.min())}")
    if method not in METHODS:
        raise ValueError(f"method must be one of {METHODS}, got {method!r}")
    try:
        g = _setup(pm.tobytes(), tuple(viewport), tile, circle_safety)
    except TypeError as exc:  # unhashable arguments
        raise ValueError(f"viewport must be (width, height) in whole pixels and tile an int, "
                         f"got {viewport!r}, {tile!r}") from exc
    return c, r, v, x, g


def cull_tiles(
    centers: np.ndarray,
    radii: np.ndarray,
    view: np.ndarray,
    proj: np.ndarray,
    viewport: tuple[int, int],
    tile: int = DEFAULT_TILE,
    method: Method = "auto",
    circle_safety: float = DEFAULT_CIRCLE_SAFETY,
) -> TileLightMask:
    """Conservative tile-light mask (tiles_y, tiles_x, N) for sphere lights; see the module docstring.

    For fewer than 32 lights `mask` is a transposed view of an (N, tiles_y, tiles_x) array.
    """
    _, _, v, x, g = check_inputs(centers, radii, view, proj, viewport, tile, method, circle_safety)
    e = np.concatenate([g.q_eye @ v, g.q_r], axis=1) @ x  # (37, N) per-light table, rows in _setup
    out = e[_D].min(axis=0) < e[_NEGR]
    # Bound rows are [lo_x, lo_y, -hi_x, -hi_y] less the pixel offsets, so that the tile test below is
    # one subtraction from [right, top, -left, -bottom]; a circle is the degenerate box lo = hi = centre.
    if g.ortho:
        full = np.zeros_like(out)
        circle = e[_SX]
        box = circle - e[_SR]
        rc2 = e[_KR] * e[_KR]
        use = np.full_like(out, method != "aabb")
    else:
        full = e[_F] < g.zero
        # Clamping keeps the discarded (culled, fullscreen) lights finite; every other light has
        # w >= near + r, so w^2 - r^2 >= near^2 and the clamps change nothing for it.
        den = np.maximum(e[_WMR] * e[_WPR], g.near2)
        # Tangent lines from the eye to the circle (a, w) of radius r in each axis-z plane:
        # u = (a w -/+ r sqrt(a^2 + w^2 - r^2)) / (w^2 - r^2), u = a / w being the projected centre.
        xx = e[_X]
        box = (e[_SX] * e[_W4] - e[_SR] * np.sqrt(xx * xx + den)) / den
        circle_rc = e[_SX.start : _KR + 1] / np.maximum(e[_W4.start : _W + 1], g.near0)
        circle, rc2 = circle_rc[:4], circle_rc[4] * circle_rc[4]
        if method == "auto":
            use = e[_L] >= np.hypot(e[_CX], e[_CY])
        else:
            use = np.full_like(out, method == "circle")
    bounds = np.where(use, circle, box)
    code = (~use).view(np.int8)  # _CIRCLE = 0, _AABB = 1; then the special cases, culling last
    code[full] = _FULL
    code[out] = _CULLED
    rad2 = rc2 * use  # a rectangle is a rounded rectangle of radius 0
    rad2[full] = np.inf
    rad2[out] = -np.inf
    # Distance of each light to each tile column and row span: max(lo - right, left - hi, 0), squared.
    # numpy's inner loop runs over the last axis, so it should be the longer one: tiles for few
    # lights, lights for many (then the big temporaries are also reused, to spare page faults).
    if x.shape[1] < _MANY_LIGHTS:
        d = bounds[:, :, None] - g.edges4  # (4, N, T)
        gap = np.maximum(np.maximum(d[:2], d[2:]), g.zero)
        gap *= gap
        lim = rad2[:, None] - gap[1, :, : g.tiles_y]
        mask = (gap[0, :, None, : g.tiles_x] <= lim[:, :, None]).transpose(1, 2, 0)
    else:
        d = bounds[:, None, :] - g.edges4_t  # (4, T, N)
        gap = d[:2]
        np.maximum(gap, d[2:], out=gap)
        np.maximum(gap, g.zero, out=gap)
        gap *= gap
        lim = rad2 - gap[1, : g.tiles_y]
        mask = gap[0, None, : g.tiles_x] <= lim[:, None]
    return TileLightMask(mask=mask, methods=tuple(map(_LABELS.__getitem__, code.tolist())), tile=g.tile)
