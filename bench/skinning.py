"""Skinning 40 units at 1280x720: CPU skinning + upload vs GPU matrix palette vs GPU dual quaternions.

All in the same run on the same context: numpy skinning of every unit every frame with a vertex
buffer upload, then the GPU paths (matrix palette with 6 fetches and with 3 filtered reads, dual
quaternions with 2 filtered reads, and DQ blending two animations), each one instanced draw call of
the 40 units. A frame = per-frame upload + draw into a 1280x720 depth target, timed to ctx.finish();
"CPU ms" is the time until the draw call returned. Medians of FRAMES frames after WARMUP. Prints ms
per frame, FPS, ratios and the bytes uploaded per frame, and judges the targets (exit 1 on a miss).

On llvmpipe the "GPU" is these same CPU cores (its vertex stage runs inside the draw call), so the
ratios here understate what a phone's GPU gives, and it filters half floats in software: there the
GPU-over-CPU and DQ-against-palette targets are NO VERDICT, naming the renderer (GL_RENDERER); on
a GPU they are PASS or MISS: `bench/gpu_device.sh` runs this bench on a GPU machine of the device
tool, where a task is lent one.
"""

from __future__ import annotations

import math
import statistics
import sys
import time
from pathlib import Path

import moderngl
import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from bench.results import verdict
from renderer.context import describe, shared_context
from renderer.skinning import bake, models
from renderer.skinning.cpu_skinning import CpuSkinnedCrowd
from renderer.skinning.gpu import SkinnedCrowd, Variant

SIZE = (1280, 720)
UNITS = 40
RATE = 15
WARMUP, FRAMES = 3, 15
SEED = 0
# GL_RENDERER of rasterizers that run on the CPU: a "GPU" path there shares the cores the CPU path
# uses, so a GPU-over-CPU target cannot be judged on them (Mesa's llvmpipe, softpipe, swrast;
# Google's SwiftShader; Windows' WARP)
CPU_RASTERIZERS = ("llvmpipe", "softpipe", "swrast", "swiftshader", "microsoft basic render")


def cpu_rasterizer(gl_renderer: str) -> bool:
    return any(name in gl_renderer.lower() for name in CPU_RASTERIZERS)


def view_proj() -> np.ndarray:
    """The arena's battle camera: 18 up, 55 degrees down at the centre, 60 degree vertical FOV."""
    pitch, aspect, near, far = math.radians(55.0), SIZE[0] / SIZE[1], 0.5, 100.0
    eye = np.array([0.0, 18.0, 18.0 / math.tan(pitch)])
    fwd = -eye / np.linalg.norm(eye)
    side = np.cross(fwd, (0.0, 1.0, 0.0))
    side /= np.linalg.norm(side)
    view = np.eye(4)
    view[0, :3], view[1, :3], view[2, :3] = side, np.cross(side, fwd), -fwd
    view[:3, 3] = -view[:3, :3] @ eye
    f = 1.0 / math.tan(math.radians(30.0))
    proj = np.array([[f / aspect, 0, 0, 0], [0, f, 0, 0],
                     [0, 0, (far + near) / (near - far), 2 * far * near / (near - far)], [0, 0, -1, 0]])
    return proj @ view


class Crowd:
    """40 units on rings around the centre, each at its own phase of the clip."""

    def __init__(self, clip: bake.ClipLayout) -> None:
        rng = np.random.default_rng(SEED)
        self.clip = clip
        self.ring = rng.uniform(4.0, 15.0, UNITS)
        self.angle = rng.uniform(0.0, 2 * math.pi, UNITS)
        self.phase = rng.uniform(0.0, clip.duration, UNITS)

    def instances(self, t: float) -> np.ndarray:
        a = self.angle + 0.2 * t
        return np.stack([self.ring * np.cos(a), self.ring * np.sin(a), -a,
                         self.clip.u(self.phase + t)], axis=1).astype(np.float32)

    def blend(self, t: float) -> np.ndarray:
        return np.stack([self.clip.u(self.phase + 0.5 * self.clip.duration + t),
                         np.full(UNITS, 0.3)], axis=1).astype(np.float32)


def run(name: str, crowd_obj: object, crowd: Crowd, fbo: moderngl.Framebuffer, ctx: moderngl.Context,
        vp: np.ndarray, blend: bool) -> dict[str, float]:
    cpu, frame, sent = [], [], 0
    for i in range(WARMUP + FRAMES):
        t = i / 30.0
        start = time.perf_counter()
        fbo.clear(depth=1.0)
        if blend:
            sent = crowd_obj.update(crowd.instances(t), crowd.blend(t))  # type: ignore[attr-defined]
        else:
            sent = crowd_obj.update(crowd.instances(t))  # type: ignore[attr-defined]
        crowd_obj.render(vp)  # type: ignore[attr-defined]
        mid = time.perf_counter()
        ctx.finish()
        end = time.perf_counter()
        if i >= WARMUP:
            cpu.append(1e3 * (mid - start))
            frame.append(1e3 * (end - start))
    ms = statistics.median(frame)
    return {"name": name, "frame_ms": ms, "cpu_ms": statistics.median(cpu), "fps": 1e3 / ms, "bytes": sent,
            "draw_calls": crowd_obj.draw_calls}  # type: ignore[attr-defined,dict-item]


def main() -> int:
    ctx = shared_context()
    model = models.arena_unit()
    mesh = model.mesh
    mp, dq = bake.bake(model, "matrix", RATE), bake.bake(model, "dq", RATE)  # RGBA16F, the tiers' format
    mp32, dq32 = bake.bake(model, "matrix", RATE, half=False), bake.bake(model, "dq", RATE, half=False)
    crowd = Crowd(mp.clip())
    color = ctx.renderbuffer(SIZE, 4)
    depth = ctx.depth_renderbuffer(SIZE)
    fbo = ctx.framebuffer([color], depth)
    fbo.use()
    ctx.enable(moderngl.DEPTH_TEST)
    vp = view_proj()
    info = describe(ctx)
    print(f"renderer {info['renderer']} ({info['version']}); model {model.name} "
          f"({mesh.vertex_count} vertices, {model.joint_count} joints); {UNITS} units at {SIZE[0]}x{SIZE[1]}, "
          f"{RATE} samples/s; median of {FRAMES} frames")
    def gpu_crowd(b: bake.Bake, variant: Variant):  # type: ignore[no-untyped-def]
        return lambda: SkinnedCrowd(ctx, mesh, b, UNITS, variant)

    cases = [
        ("cpu skinning + upload", lambda: CpuSkinnedCrowd(ctx, mesh, mp, UNITS), False),
        ("gpu mp (6 fetches)", gpu_crowd(mp, Variant("matrix")), False),
        ("gpu mp filtered (3)", gpu_crowd(mp, Variant("matrix", filtered=True)), False),
        ("gpu dq (2 filtered)", gpu_crowd(dq, Variant("dq", True, dq.scaled)), False),
        ("gpu dq + blend (4)", gpu_crowd(dq, Variant("dq", True, dq.scaled, blend=True)), True),
        # the same filtered reads from RGBA32F (desktop GL, or ES with OES_texture_float_linear)
        ("gpu mp filtered, f32", gpu_crowd(mp32, Variant("matrix", filtered=True)), False),
        ("gpu dq, f32", gpu_crowd(dq32, Variant("dq", True, dq32.scaled)), False),
    ]
    results = {}
    print(f"{'path':<24} {'frame ms':>9} {'fps':>7} {'cpu ms':>8} {'draws':>5} {'bytes/frame':>12}")
    for name, make, blend in cases:
        obj = make()
        r = run(name, obj, crowd, fbo, ctx, vp, blend)
        obj.release()  # type: ignore[attr-defined]
        results[name] = r
        print(f"{name:<24} {r['frame_ms']:>9.2f} {r['fps']:>7.1f} {r['cpu_ms']:>8.2f} {r['draw_calls']:>5} "
              f"{int(r['bytes']):>12}")
    cpu, mpr, dqr = (results[k] for k in ("cpu skinning + upload", "gpu mp (6 fetches)", "gpu dq (2 filtered)"))
    print(f"ratios: dq/cpu {dqr['fps'] / cpu['fps']:.2f}x fps, dq/mp {dqr['fps'] / mpr['fps']:.2f}x, "
          f"mp/cpu {mpr['fps'] / cpu['fps']:.2f}x; cpu-ms cpu/dq {cpu['cpu_ms'] / dqr['cpu_ms']:.2f}x")
    print(f"bake textures: mp {mp.total_bytes} bytes ({mp.width}x{mp.height} x3), dq {dq.total_bytes} bytes "
          f"({dq.width}x{dq.height} x{len(dq.textures)}), {mp.format}")
    dq32r = results["gpu dq, f32"]
    print(f"filtered reads from RGBA16F cost {dq32r['fps'] / dqr['fps']:.2f}x those from RGBA32F here (dq)")
    speedup = dqr["fps"] / cpu["fps"]
    on_cpu = cpu_rasterizer(info["renderer"])
    verdict("GPU DQ >= 5x the CPU path's frame rate", None if on_cpu else speedup >= 5, f"{speedup:.2f}x",
            cannot_judge=f"GL_RENDERER {info['renderer']} is a CPU rasterizer: its vertex stage runs on the "
                         "cores the CPU path uses" if on_cpu else "")
    # a GPU's texture units filter RGBA16F at full rate; a CPU rasterizer filters in software, so
    # there the 2 filtered reads against the 6 fetches measure its code (seen here: 1.64x, then
    # 0.85x in another run of the same commit), not what the paths cost on a GPU
    verdict("GPU DQ at least as fast as the matrix palette", None if on_cpu else dqr["fps"] >= mpr["fps"],
            f"{dqr['fps'] / mpr['fps']:.2f}x",
            cannot_judge=f"GL_RENDERER {info['renderer']} is a CPU rasterizer: it filters the half-float "
                         "textures in software" if on_cpu else "")
    most = max(int(r["bytes"]) for k, r in results.items() if k.startswith("gpu"))
    verdict("GPU bytes uploaded per frame < 1 KiB", most < 1024, f"at most {most} bytes")
    if "llvmpipe" in info["renderer"]:
        print("note: llvmpipe runs the vertex stage on the same CPU cores as numpy: GPU ratios are a floor;\n"
              "      and it filters half floats in software, where a phone GPU filters RGBA16F at full rate\n"
              "      with half the bytes of RGBA32F")
    ctx.detect_framebuffer(0).use()
    for obj in (fbo, color, depth):
        obj.release()
    return 0


if __name__ == "__main__":
    import sys

    import results  # bench/results.py: the same run, and its figures as JSON with --json PATH

    sys.exit(results.run(main, __file__))
