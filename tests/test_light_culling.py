"""CPU tile light culling (renderer.light_culling) against the exact per-pixel reference
(bench/light_culling_reference.py), and the bench's loop baseline against it."""

from __future__ import annotations

import math

import numpy as np
import pytest

from bench.light_culling_loop import loop_cull_tiles
from bench.light_culling_reference import false_positives, missed, reference_tiles
from renderer.light_culling import _MANY_LIGHTS, DEFAULT_CIRCLE_SAFETY, TileLightMask, cull_tiles

SMALL = (320, 180)  # 5 x 3 tiles, the last row partial
MEDIUM = (640, 360)  # 10 x 6 tiles


def perspective(fovy_deg: float, aspect: float, near: float, far: float) -> np.ndarray:
    f = 1.0 / math.tan(math.radians(fovy_deg) / 2.0)
    return np.array([[f / aspect, 0, 0, 0], [0, f, 0, 0],
                     [0, 0, (far + near) / (near - far), 2 * far * near / (near - far)], [0, 0, -1, 0]])


def frustum(left: float, right: float, bottom: float, top: float, near: float, far: float) -> np.ndarray:
    return np.array([[2 * near / (right - left), 0, (right + left) / (right - left), 0],
                     [0, 2 * near / (top - bottom), (top + bottom) / (top - bottom), 0],
                     [0, 0, -(far + near) / (far - near), -2 * far * near / (far - near)], [0, 0, -1, 0]])


def ortho(left: float, right: float, bottom: float, top: float, near: float, far: float) -> np.ndarray:
    return np.array([[2 / (right - left), 0, 0, -(right + left) / (right - left)],
                     [0, 2 / (top - bottom), 0, -(top + bottom) / (top - bottom)],
                     [0, 0, -2 / (far - near), -(far + near) / (far - near)], [0, 0, 0, 1.0]])


def look_at(eye: tuple[float, ...], target: tuple[float, ...], up: tuple[float, ...] = (0, 1, 0)) -> np.ndarray:
    e, t = np.asarray(eye, float), np.asarray(target, float)
    fwd = (t - e) / np.linalg.norm(t - e)
    side = np.cross(fwd, up)
    side /= np.linalg.norm(side)
    m = np.eye(4)
    m[0, :3], m[1, :3], m[2, :3] = side, np.cross(side, fwd), -fwd
    m[:3, 3] = -m[:3, :3] @ e
    return m


def floor_lights(rng: np.random.Generator, n: int, half: float, r: tuple[float, float]) -> tuple:
    centers = np.c_[rng.uniform(-half, half, n), rng.uniform(0.0, 1.5, n), rng.uniform(-half, half, n)]
    return centers, rng.uniform(*r, n)


def edge_lights(rng: np.random.Generator, n: int, view: np.ndarray, proj: np.ndarray, viewport: tuple) -> tuple:
    """Spheres centred within a few pixels of the screen edges and corners, at random depths."""
    w, h = viewport
    x = rng.choice([0.0, w], n) + rng.uniform(-20, 20, n)
    y = rng.uniform(0, h, n)
    corner = rng.random(n) < 0.5
    y[corner] = rng.choice([0.0, h], int(corner.sum())) + rng.uniform(-20, 20, int(corner.sum()))
    depth = rng.uniform(2.0, 30.0, n)
    u = (2 * x / w - 1 + proj[0, 2]) / proj[0, 0]
    v = (2 * y / h - 1 + proj[1, 2]) / proj[1, 1]
    eye = np.c_[u * depth, v * depth, -depth, np.ones(n)]
    world = (np.linalg.inv(view) @ eye.T).T[:, :3]
    return world, rng.uniform(0.1, 0.4, n) * depth


def cameras() -> dict[str, tuple]:
    """name -> (centers, radii, view, proj, viewport); seeded, so every run sees the same lights."""
    out = {}
    rng = np.random.default_rng(1)
    aspect = SMALL[0] / SMALL[1]
    # Battle camera: high up, narrow FOV, looking down: almost orthographic.
    out["top-down narrow"] = (*floor_lights(rng, 40, 20, (1, 4)), look_at((0, 60, 20), (0, 0, 0)),
                              perspective(25, aspect, 1, 200), SMALL)
    out["tilted 45"] = (*floor_lights(rng, 40, 20, (1, 5)), look_at((0, 15, 15), (0, 0, 0)),
                        perspective(60, aspect, 0.5, 100), SMALL)
    # Strong perspective: 100 degree vertical FOV, camera among the lights (some cross the near plane,
    # some are behind it).
    out["wide 100"] = (*floor_lights(rng, 40, 10, (0.5, 3)), look_at((0, 2, 4), (0, 0, -2)),
                       perspective(100, aspect, 0.1, 60), SMALL)
    view, proj = look_at((0, 10, 10), (0, 0, 0)), perspective(75, MEDIUM[0] / MEDIUM[1], 0.5, 100)
    out["edges and corners"] = (*edge_lights(rng, 40, view, proj, MEDIUM), view, proj, MEDIUM)
    out["off-centre frustum"] = (*floor_lights(rng, 40, 15, (1, 4)), look_at((3, 12, 12), (0, 0, 0)),
                                 frustum(-0.2, 0.6, -0.4, 0.1, 0.5, 80), SMALL)
    out["orthographic"] = (*floor_lights(rng, 40, 20, (1, 4)), look_at((0, 30, 0.01), (0, 0, 0)),
                           ortho(-22, 18, -12, 12, 1, 60), SMALL)
    out["infinite far"] = (*floor_lights(rng, 40, 30, (1, 4)), look_at((0, 4, 20), (0, 0, 0)),
                           np.array([[1.0, 0, 0, 0], [0, 1.5, 0, 0], [0, 0, -1, -1.0], [0, 0, -1, 0]]), SMALL)
    return out


CAMERAS = cameras()
_REFERENCE: dict[str, np.ndarray] = {}


def reference(name: str) -> np.ndarray:
    if name not in _REFERENCE:
        _REFERENCE[name] = reference_tiles(*CAMERAS[name])
    return _REFERENCE[name]


@pytest.mark.parametrize("name", CAMERAS)
@pytest.mark.parametrize("method", ["auto", "aabb"])
def test_conservative(name: str, method: str) -> None:
    ref = reference(name)
    assert ref.any(), "the camera should see some light"
    result = cull_tiles(*CAMERAS[name], method=method)
    assert result.mask.shape == ref.shape
    assert missed(result, ref) == 0


@pytest.mark.parametrize("name", CAMERAS)
@pytest.mark.parametrize("safety", [1.01, DEFAULT_CIRCLE_SAFETY, 1.2, 1.5])
def test_circle_conservative_wherever_auto_picks_it(name: str, safety: float) -> None:
    ref = reference(name)
    auto = cull_tiles(*CAMERAS[name], circle_safety=safety)
    chosen = [i for i, m in enumerate(auto.methods) if m == "circle"]
    circle = cull_tiles(*CAMERAS[name], method="circle", circle_safety=safety)
    assert missed(circle.mask[..., chosen], ref[..., chosen]) == 0
    assert missed(auto, ref) == 0


def test_auto_uses_both_methods_where_expected() -> None:
    narrow = cull_tiles(*CAMERAS["top-down narrow"]).methods
    wide = cull_tiles(*CAMERAS["wide 100"]).methods
    assert narrow.count("circle") > narrow.count("aabb")  # a near-orthographic camera: mostly circles
    assert wide.count("aabb") > wide.count("circle")
    assert {"fullscreen", "culled"} <= set(wide)
    assert set(cull_tiles(*CAMERAS["orthographic"]).methods) <= {"circle", "culled"}


@pytest.mark.parametrize("name", ["wide 100", "edges and corners"])
def test_naive_circle_misses_under_strong_perspective(name: str) -> None:
    # Projected centre plus r * f / z, no safety: the ellipse's outer tip sticks out of it.
    naive = cull_tiles(*CAMERAS[name], method="circle", circle_safety=1.0)
    assert missed(naive, reference(name)) > 0


def _inflation(centers: np.ndarray, radii: np.ndarray, view: np.ndarray) -> np.ndarray:
    """Per light, 1 / cos(theta + alpha): the least circle factor that contains the projected ellipse."""
    eye = centers @ view[:3, :3].T + view[:3, 3]
    dist = np.linalg.norm(eye, axis=1)
    theta = np.arccos(-eye[:, 2] / dist)
    return 1.0 / np.cos(theta + np.arcsin(np.minimum(radii / dist, 1.0)))


def test_exact_circle_factor_is_conservative_and_still_looser_than_aabb() -> None:
    centers, radii, view, proj, viewport = CAMERAS["wide 100"]
    methods = cull_tiles(centers, radii, view, proj, viewport, method="aabb").methods
    factor = _inflation(centers, radii, view)
    keep = np.array([m == "aabb" for m in methods]) & (factor > 0) & (factor < 1.6)
    assert keep.sum() >= 8
    lights = (centers[keep], radii[keep], view, proj, viewport)
    ref = reference_tiles(*lights)
    # A circle as small as it can be and still conservative, on every light, is looser than the AABB.
    exact = float(factor[keep].max()) * (1 + 1e-9)
    tight_circle = cull_tiles(*lights, method="circle", circle_safety=exact)
    assert missed(tight_circle, ref) == 0
    aabb = cull_tiles(*lights, method="aabb")
    print(f"false positives: aabb {false_positives(aabb, ref)}, least conservative circle (x{exact:.2f}) "
          f"{false_positives(tight_circle, ref)}")
    assert false_positives(aabb, ref) <= false_positives(tight_circle, ref)


@pytest.mark.parametrize(("eye_xyz", "radius"), [((0.0, 0.0, -6.0), 3.0), ((3.0, 1.0, -6.0), 1.5),
                                                 ((-2.0, -1.5, -6.0), 1.5)])
def test_circle_factor_one_over_cos_theta_plus_alpha_is_exact(eye_xyz: tuple, radius: float) -> None:
    # One-pixel tiles: k = 1 / cos(theta + alpha) covers every pixel the sphere does, 5 % less does not
    # (the tile test is against whole pixel squares, so the shortfall must exceed about a pixel; the
    # outer tip of each ellipse is on screen, so the shortfall shows).
    lights = (np.array([eye_xyz]), np.array([radius]), np.eye(4), perspective(90, 1, 0.5, 50), (400, 400))
    k = float(_inflation(*lights[:3])[0])
    ref = reference_tiles(*lights, tile=1)
    enough = cull_tiles(*lights, tile=1, method="circle", circle_safety=k * 1.000001)
    short = cull_tiles(*lights, tile=1, method="circle", circle_safety=k * 0.95)
    assert missed(enough, ref) == 0
    assert missed(short, ref) > 0
    # and auto takes the circle exactly when its factor is enough
    assert cull_tiles(*lights, circle_safety=k * 1.000001).methods == ("circle",)
    assert cull_tiles(*lights, circle_safety=k * 0.99).methods == ("aabb",)


@pytest.mark.parametrize("name", CAMERAS)
def test_tightness_against_fullscreen_and_circle(name: str) -> None:
    ref = reference(name)
    aabb = cull_tiles(*CAMERAS[name], method="aabb")
    circle = cull_tiles(*CAMERAS[name], method="circle")
    auto = cull_tiles(*CAMERAS[name])
    fullscreen = np.ones_like(ref)
    print(f"{name}: reference {int(ref.sum())} pairs; false positives aabb {false_positives(aabb, ref)}, "
          f"circle {false_positives(circle, ref)} (missed {missed(circle, ref)}), "
          f"auto {false_positives(auto, ref)}, fullscreen {false_positives(fullscreen, ref)}")
    assert false_positives(aabb, ref) <= false_positives(fullscreen, ref)
    assert false_positives(auto, ref) < false_positives(fullscreen, ref)
    if name == "wide 100":
        # With its default safety the circle is not conservative off axis: its false-positive count
        # is no fair comparison (see the least-conservative-circle test for that).
        assert missed(circle, ref) > 0


def test_full_hd_conservative() -> None:
    rng = np.random.default_rng(7)
    centers, radii = floor_lights(rng, 6, 15, (2, 5))
    view, proj = look_at((0, 18, 12.6), (0, 0, 0)), perspective(60, 16 / 9, 0.5, 100)
    ref = reference_tiles(centers, radii, view, proj, (1920, 1080))
    for method in ("auto", "aabb"):
        result = cull_tiles(centers, radii, view, proj, (1920, 1080), method=method)
        assert result.mask.shape == (17, 30, 6)
        assert missed(result, ref) == 0
        assert false_positives(result, ref) < ref.sum()


@pytest.mark.parametrize("name", CAMERAS)
@pytest.mark.parametrize("method", ["auto", "circle", "aabb"])
@pytest.mark.parametrize("count", [5, None])
def test_loop_baseline_gives_the_same_answer(name: str, method: str, count: int | None) -> None:
    centers, radii, *camera = CAMERAS[name]
    lights = (centers[:count], radii[:count], *camera)
    fast = cull_tiles(*lights, method=method)
    slow = loop_cull_tiles(*lights, method=method)
    assert slow.methods == fast.methods
    np.testing.assert_array_equal(slow.mask, fast.mask)


@pytest.mark.parametrize("name", CAMERAS)
def test_few_and_many_lights_agree(name: str) -> None:
    # Below _MANY_LIGHTS the tile stage runs in another memory layout; per light the answer is the same.
    centers, radii, *camera = CAMERAS[name]
    assert len(radii) >= _MANY_LIGHTS > 8
    many = cull_tiles(centers, radii, *camera)
    few = cull_tiles(centers[:8], radii[:8], *camera)
    assert few.methods == many.methods[:8]
    np.testing.assert_array_equal(few.mask, many.mask[:, :, :8])


def test_light_lands_in_its_gl_window_tile() -> None:
    # Identity view, symmetric frustum: eye-space (x, y, -10) lands at window pixel
    # ((x / 10 * f / aspect + 1) * W / 2, (y / 10 * f + 1) * H / 2), y up like gl_FragCoord.
    proj = perspective(90, 2.0, 1, 100)
    centers = np.array([[10.0, 2.5, -10.0], [-18.0, -8.0, -10.0]])
    result = cull_tiles(centers, np.array([0.01, 0.01]), np.eye(4), proj, (640, 320))
    # light 0 at pixel (480, 200): column 7, row 3 (the top row); light 1 at (32, 32): column 0, row 0
    assert np.argwhere(result.mask[:, :, 0]).tolist() == [[3, 7]]
    assert np.argwhere(result.mask[:, :, 1]).tolist() == [[0, 0]]
    assert result.tile == 64


def test_near_plane_crossing_is_fullscreen_and_behind_is_culled() -> None:
    view, proj = np.eye(4), perspective(60, 16 / 9, 0.5, 50)
    centers = np.array([
        [0.0, 0.0, -0.6],  # crosses the near plane (z + r > -near)
        [0.0, 0.0, 3.0],  # behind the camera
        [0.0, 0.0, -0.2],  # between eye and near plane, wholly: behind the near plane
        [0.0, 0.0, -60.0],  # beyond the far plane
        [30.0, 0.0, -5.0],  # far to the right of the frustum
        [3.0, 0.0, 0.0],  # beside the camera, crossing the near plane but outside the right plane
        [0.0, 0.0, -10.0],  # in view
    ])
    radii = np.array([0.5, 1.0, 0.1, 5.0, 2.0, 0.5, 1.0])
    for method in ("auto", "circle", "aabb"):
        result = cull_tiles(centers, radii, view, proj, SMALL, method=method)
        assert result.methods[:6] == ("fullscreen", "culled", "culled", "culled", "culled", "culled")
        assert result.mask[:, :, 0].all()
        assert not result.mask[:, :, 1:6].any()
        assert result.mask[:, :, 6].any() and not result.mask[:, :, 6].all()
    assert missed(cull_tiles(centers, radii, view, proj, SMALL),
                  reference_tiles(centers, radii, view, proj, SMALL)) == 0


def test_orthographic_never_fullscreen() -> None:
    # A sphere through the near plane of an orthographic camera still projects into its disc.
    proj = ortho(-10, 10, -5, 5, 1, 50)
    centers, radii = np.array([[0.0, 0.0, -1.0]]), np.array([2.0])
    result = cull_tiles(centers, radii, np.eye(4), proj, SMALL)
    assert result.methods == ("circle",)
    assert not result.mask.all()
    assert missed(result, reference_tiles(centers, radii, np.eye(4), proj, SMALL)) == 0


def test_bitmask_u8_and_lights_per_tile() -> None:
    rng = np.random.default_rng(3)
    mask = rng.random((3, 5, 8)) < 0.4
    packed = TileLightMask(mask=mask, methods=("aabb",) * 8, tile=64).bitmask_u8()
    assert packed.dtype == np.uint8 and packed.shape == (3, 5)
    for i in range(8):
        np.testing.assert_array_equal((packed >> i) & 1, mask[:, :, i])
    one = np.zeros((2, 2, 3), dtype=bool)
    one[1, 0, 2] = True
    one[0, 1, :] = True
    small = TileLightMask(mask=one, methods=("aabb",) * 3, tile=64)
    assert small.bitmask_u8().tolist() == [[0, 7], [4, 0]]
    assert small.lights_per_tile() == pytest.approx(4 / 4)
    empty = TileLightMask(mask=np.zeros((2, 3, 0), dtype=bool), methods=(), tile=64)
    assert empty.bitmask_u8().tolist() == [[0, 0, 0], [0, 0, 0]]
    with pytest.raises(ValueError, match="at most 8"):
        TileLightMask(mask=np.zeros((2, 2, 9), dtype=bool), methods=("aabb",) * 9, tile=64).bitmask_u8()


def test_bitmask_of_a_real_cull() -> None:
    centers, radii, view, proj, viewport = CAMERAS["tilted 45"]
    result = cull_tiles(centers[:8], radii[:8], view, proj, viewport)
    bits = result.bitmask_u8()
    for i in range(8):
        np.testing.assert_array_equal((bits >> i) & 1 == 1, result.mask[:, :, i])
    assert result.lights_per_tile() == pytest.approx(result.mask.sum() / (3 * 5))


def test_no_lights() -> None:
    result = cull_tiles(np.zeros((0, 3)), np.zeros(0), np.eye(4), perspective(60, 1, 1, 10), SMALL)
    assert result.mask.shape == (3, 5, 0) and result.methods == ()


@pytest.mark.parametrize(
    ("kwargs", "message"),
    [
        ({"centers": np.zeros((2, 2))}, "centers must have shape"),
        ({"radii": np.ones(3)}, "radii must have shape"),
        ({"radii": np.array([1.0, -0.5])}, "radii must be >= 0"),
        ({"radii": np.array([1.0, np.nan])}, "finite"),
        ({"centers": np.array([[0.0, 0, -5], [np.inf, 0, -5]])}, "finite"),
        ({"viewport": (0, 180)}, "viewport must be positive"),
        ({"viewport": (320.5, 180)}, "whole pixels"),
        ({"viewport": (320,)}, "viewport"),
        ({"tile": 0}, "tile must be positive"),
        ({"view": np.eye(3)}, "view must be a 4x4"),
        ({"proj": np.eye(4) * 2}, "perspective .* or orthographic"),
        ({"proj": perspective(60, 1, -1, 10)}, "positive near"),
        ({"method": "sphere"}, "method must be one of"),
        ({"circle_safety": 0.9}, "circle_safety must be >= 1"),
    ],
)
def test_bad_input_raises(kwargs: dict, message: str) -> None:
    args = {"centers": np.array([[0.0, 0, -5], [1, 0, -5]]), "radii": np.array([1.0, 1.0]), "view": np.eye(4),
            "proj": perspective(60, 16 / 9, 0.5, 50), "viewport": SMALL, "tile": 64, "method": "auto",
            "circle_safety": DEFAULT_CIRCLE_SAFETY}
    args.update(kwargs)
    with pytest.raises(ValueError, match=message):
        cull_tiles(**args)
    if "method" not in kwargs and "circle_safety" not in kwargs:
        del args["method"], args["circle_safety"]
        with pytest.raises(ValueError, match=message):
            reference_tiles(**args)


def test_mask_shapes_must_agree() -> None:
    with pytest.raises(ValueError, match="shapes differ"):
        missed(np.zeros((2, 2, 1), dtype=bool), np.zeros((2, 2, 2), dtype=bool))
