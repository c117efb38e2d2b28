"""CPU tile light culling at 1920x1080 (30 x 17 tiles of 64 px): time per frame and tightness.

Times `cull_tiles(method="auto")` and the per-tile, per-light Python loop `loop_cull_tiles` in the
same run for 4, 64 and 1024 lights (median of many calls), then counts, on the arena camera, the
tile-light pairs each method adds to the exact per-pixel reference (false positives) or loses
(missed). The last lines judge the targets (bench/results.py `verdict`), exit 1 when one is missed;
the two absolute timings may miss on a loaded machine.
"""

from __future__ import annotations

import math
import statistics
import sys
import time
from collections.abc import Callable
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from bench.light_culling_loop import loop_cull_tiles
from bench.light_culling_reference import false_positives, missed, reference_tiles
from bench.results import verdict
from renderer.light_culling import DEFAULT_CIRCLE_SAFETY, cull_tiles

VIEWPORT = (1920, 1080)
COUNTS = (4, 64, 1024)
REPS = {4: 3000, 64: 1000, 1024: 150}
LOOP_REPS = {4: 30, 64: 5, 1024: 2}
TIGHTNESS_LIGHTS = 64


def perspective(fovy_deg: float, aspect: float, near: float, far: float) -> np.ndarray:
    f = 1.0 / math.tan(math.radians(fovy_deg) / 2.0)
    return np.array([[f / aspect, 0, 0, 0], [0, f, 0, 0],
                     [0, 0, (far + near) / (near - far), 2 * far * near / (near - far)], [0, 0, -1, 0]])


def look_at(eye: tuple[float, ...], target: tuple[float, ...]) -> np.ndarray:
    e, t = np.asarray(eye, float), np.asarray(target, float)
    fwd = (t - e) / np.linalg.norm(t - e)
    side = np.cross(fwd, (0.0, 1.0, 0.0))
    side /= np.linalg.norm(side)
    m = np.eye(4)
    m[0, :3], m[1, :3], m[2, :3] = side, np.cross(side, fwd), -fwd
    m[:3, 3] = -m[:3, :3] @ e
    return m


def arena_camera() -> tuple[np.ndarray, np.ndarray]:
    """18 units up, looking 55 degrees down at the centre of the 40 x 40 floor, 60 degree vertical FOV."""
    pitch = math.radians(55.0)
    view = look_at((0.0, 18.0, 18.0 / math.tan(pitch)), (0.0, 0.0, 0.0))
    return view, perspective(60.0, VIEWPORT[0] / VIEWPORT[1], 0.5, 100.0)


def battle_camera() -> tuple[np.ndarray, np.ndarray]:
    """The near-orthographic alternative: 60 units up and 20 back, 25 degree vertical FOV."""
    return look_at((0.0, 60.0, 20.0), (0.0, 0.0, 0.0)), perspective(25.0, VIEWPORT[0] / VIEWPORT[1], 1.0, 200.0)


def floor_lights(n: int, view: np.ndarray, proj: np.ndarray, seed: int) -> tuple[np.ndarray, np.ndarray]:
    """n lights of radius 2-5 on the 40 x 40 floor (1 unit up), centres uniform over its visible part."""
    rng = np.random.default_rng(seed)
    chosen: list[np.ndarray] = []
    while sum(len(c) for c in chosen) < n:
        c = np.c_[rng.uniform(-20, 20, 4 * n), np.ones(4 * n), rng.uniform(-20, 20, 4 * n)]
        clip = (proj @ view @ np.c_[c, np.ones(len(c))].T).T
        ndc = clip[:, :2] / clip[:, 3:]
        chosen.append(c[(clip[:, 3] > 0) & (np.abs(ndc) <= 1).all(axis=1)])
    return np.concatenate(chosen)[:n], rng.uniform(2.0, 5.0, n)


def median_seconds(fn: Callable[[], object], reps: int) -> float:
    fn()  # warm the caches
    times = []
    for _ in range(reps):
        t0 = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t0)
    return statistics.median(times)


def main() -> None:
    view, proj = arena_camera()
    print(f"viewport {VIEWPORT[0]}x{VIEWPORT[1]}, 64 px tiles (30 x 17); arena camera; "
          f"circle_safety {DEFAULT_CIRCLE_SAFETY}")
    print(f"{'lights':>6} {'auto us':>9} {'loop us':>11} {'speed-up':>9} {'lights/tile':>11}  methods")
    timing: dict[int, tuple[float, float]] = {}
    for n in COUNTS:
        centers, radii = floor_lights(n, view, proj, seed=n)
        args = (centers, radii, view, proj, VIEWPORT)
        fast = median_seconds(lambda a=args: cull_tiles(*a), REPS[n])
        slow = median_seconds(lambda a=args: loop_cull_tiles(*a), LOOP_REPS[n])
        result = cull_tiles(*args)
        assert np.array_equal(result.mask, loop_cull_tiles(*args).mask)
        kinds = ", ".join(f"{k} {result.methods.count(k)}" for k in ("circle", "aabb", "fullscreen", "culled")
                          if k in result.methods)
        timing[n] = (fast, slow)
        print(f"{n:6d} {fast * 1e6:9.1f} {slow * 1e6:11.0f} {slow / fast:8.0f}x "
              f"{result.lights_per_tile():11.2f}  {kinds}")

    centers, radii = floor_lights(TIGHTNESS_LIGHTS, view, proj, seed=2018)
    t0 = time.perf_counter()
    ref = reference_tiles(centers, radii, view, proj, VIEWPORT)
    print(f"\ntightness, {TIGHTNESS_LIGHTS} lights: exact per-pixel reference {int(ref.sum())} "
          f"tile-light pairs ({time.perf_counter() - t0:.1f} s to compute)")
    print(f"{'method':28} {'pairs':>6} {'false pos':>9} {'missed':>6}")
    args = (centers, radii, view, proj, VIEWPORT)
    rows = {
        f"circle (x{DEFAULT_CIRCLE_SAFETY}, forced)": cull_tiles(*args, method="circle").mask,
        "circle (x1.0, naive)": cull_tiles(*args, method="circle", circle_safety=1.0).mask,
        "aabb": cull_tiles(*args, method="aabb").mask,
        "auto": cull_tiles(*args).mask,
        "fullscreen (no culling)": np.ones_like(ref),
    }
    for name, mask in rows.items():
        print(f"{name:28} {int(mask.sum()):6d} {false_positives(mask, ref):9d} {missed(mask, ref):6d}")

    print("\nfalse positives of auto by circle_safety (circles chosen), 48 lights:")
    sweep = (1.0, 1.02, 1.04, 1.05, 1.06, 1.08, 1.1, 1.15)
    for name, (v, p) in (("arena", (view, proj)), ("battle", battle_camera())):
        lights = (*floor_lights(48, v, p, seed=7), v, p, VIEWPORT)
        truth = reference_tiles(*lights)
        cells = []
        for k in sweep:
            result = cull_tiles(*lights, circle_safety=k)
            assert missed(result, truth) == 0
            cells.append(f"{k}: {false_positives(result, truth)} ({result.methods.count('circle')})")
        print(f"  {name:7} " + ", ".join(cells))

    print()
    verdict("4 lights < 50 us", timing[4][0] < 50e-6,
            f"{timing[4][0] * 1e6:.1f} us, absolute, a shared machine")
    verdict("1024 lights < 2 ms", timing[1024][0] < 2e-3,
            f"{timing[1024][0] * 1e3:.2f} ms, absolute, a shared machine")
    for n, (fast, slow) in timing.items():
        verdict(f">= 50x the loop at {n} lights", slow >= 50 * fast, f"{slow / fast:.0f}x")
    lost_auto, lost_aabb = missed(rows["auto"], ref), missed(rows["aabb"], ref)
    verdict("auto and aabb miss no tile-light pair", lost_auto == lost_aabb == 0,
            f"auto {lost_auto}, aabb {lost_aabb}")
    fp_auto, fp_aabb = false_positives(rows["auto"], ref), false_positives(rows["aabb"], ref)
    verdict("auto has no more false positives than aabb", fp_auto <= fp_aabb, f"{fp_auto} vs {fp_aabb}")


if __name__ == "__main__":
    import sys

    import results  # bench/results.py: the same run, and its figures as JSON with --json PATH

    sys.exit(results.run(main, __file__))
