"""Presentation to a display: when a rendered frame reaches the screen, and what composing it costs.
One model for `fidelity predict --onscreen` and for the simulator's frame loop (`engine.run_batch`
with a `Display`).

A frame is shown at a vsync (every 1000 / refresh ms), never before the GPU has finished it, and at
most one frame per vsync (a frame cap: no sooner than its budget after the previous one, on the
vsync grid).

- **double buffering** (one buffer on screen, one being drawn): the GPU cannot start the next frame
  until the flip frees a buffer, so each frame takes a whole number of vsyncs: a 17 ms frame at
  60 Hz shows every other vsync, 30 FPS.
- **triple buffering** (a third buffer queued): the GPU draws the next frame while the last one waits
  for its vsync, so the rate is the GPU's own (a 17 ms frame: about 58.8 FPS at 60 Hz), up to the
  refresh rate; single intervals are still whole vsyncs (16.7 and 33.3 ms mixed).

Android's default: triple. Since Android 4.1 the BufferQueue between a game and SurfaceFlinger holds
up to three buffers, so a game that presents as fast as it renders (as GFXBench's onscreen tests
do) is triple-buffered; the shared data's onscreen results agree (gpu_figures.csv lines 250-251:
the Nexus 6's T-Rex onscreen 26.5 and 27.5 FPS at 60 Hz, between the 30 and 20 that double buffering
allows for a steady frame time). Double buffering is there for a game that limits its queue.

**Composition** (SurfaceFlinger): where the hardware composer cannot scan the game's layer out as an
overlay, the GPU composes it, reading the frame and writing the display buffer: 2 x 4 bytes per
display pixel through DRAM at the calibrated bandwidth utilisation, added to the frame's GPU time.
`gpu` (the default: it never predicts more than the overlay path) or `overlay` (free).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Literal

import numpy as np

from device_profiles.model import GpuProfile
from simulator.cost_model import CostParams, benchmark_fps, tier_gpu_seconds
from simulator.workload import Workload

Buffering = Literal["double", "triple"]
Composition = Literal["gpu", "overlay"]
BUFFERINGS: tuple[Buffering, ...] = ("double", "triple")
COMPOSITIONS: tuple[Composition, ...] = ("gpu", "overlay")
COMPOSE_BYTES_PER_PIXEL = 8.0  # read the game's RGBA8 layer, write the display's RGBA8 buffer
_EPS = 1e-9
_SEGMENT = 1e9  # ms: separates devices' frame sequences in one flat array (a tick is 1000 ms)


@dataclass(frozen=True)
class Display:
    """What the frames are presented to."""

    resolution: tuple[int, int]
    refresh_hz: float
    buffering: Buffering = "triple"
    composition: Composition = "gpu"

    def __post_init__(self) -> None:
        if not (self.refresh_hz > 0 and math.isfinite(self.refresh_hz)):
            raise ValueError(f"refresh rate must be positive, not {self.refresh_hz}")
        if self.buffering not in BUFFERINGS or self.composition not in COMPOSITIONS:
            raise ValueError(f"buffering {self.buffering!r} / composition {self.composition!r}")

    @property
    def vsync_ms(self) -> float:
        return 1000.0 / self.refresh_hz


def composition_ms(profile: GpuProfile, display: Display, params: CostParams) -> float:
    """GPU time of composing one frame to the display (0 on the overlay path)."""
    if display.composition == "overlay":
        return 0.0
    w, h = display.resolution
    rate = profile.bandwidth_gbs.value * 1e9 * params.bw_util
    return COMPOSE_BYTES_PER_PIXEL * w * h / rate * 1e3


def intervals(work_ms: np.ndarray, vsync_ms: np.ndarray | float, budget_ms: np.ndarray | float,
              buffering: Buffering, segment: np.ndarray | None = None) -> np.ndarray:
    """Presentation interval of each frame (ms), given each frame's work (ms) in order.

    `vsync_ms` and `budget_ms` (0 = no cap) are scalars or per frame; `segment` (ascending ints, one
    per frame) separates independent sequences laid end to end (the engine's devices), each starting
    on a vsync with nothing queued."""
    work = np.asarray(work_ms, dtype=float)
    vs = np.broadcast_to(np.asarray(vsync_ms, dtype=float), work.shape)
    budget = np.broadcast_to(np.asarray(budget_ms, dtype=float), work.shape)
    # a cap shows a frame no sooner than its budget after the last one, and only at a vsync
    gap = np.maximum(np.ceil(budget / vs - _EPS), 1.0) * vs
    if buffering == "double":  # each frame starts at the flip of the previous one
        return np.maximum(np.ceil(work / vs - _EPS) * vs, gap)
    if work.size == 0:
        return work.copy()
    seg = np.zeros(work.shape, dtype=np.int64) if segment is None else np.asarray(segment)
    starts = np.flatnonzero(np.r_[True, seg[1:] != seg[:-1]])
    lengths = np.diff(np.r_[starts, work.size])
    first = np.repeat(starts, lengths)
    local = np.arange(work.size) - first
    offset = np.repeat(np.arange(len(starts), dtype=float) * _SEGMENT, lengths)

    def running(x: np.ndarray) -> np.ndarray:  # cumulative sum within each segment
        c = np.cumsum(x)
        return c - np.repeat(c[starts] - x[starts], lengths)

    def runmax(x: np.ndarray) -> np.ndarray:  # running maximum within each segment
        return np.maximum.accumulate(x + offset) - offset

    def back(x: np.ndarray, k: int) -> np.ndarray:  # x of the frame k before, 0 before the first
        out = np.zeros_like(x)
        out[k:] = x[:-k]
        out[local < k] = 0.0
        return out

    w_sum, g_sum = running(work), running(gap)
    # frame i starts when the GPU is free and a buffer is: the one frame i - 3 used, freed when frame
    # i - 2 reaches the screen. done_i = W_i + max over k <= i of (shown_(k-2) - W_(k-1)), and
    # shown_i = max(ready_i, shown_(i-1) + gap_i) = G_i + max(0, max over k <= i of ready_k - G_k):
    # two running maxima, iterated to their fixed point from "no buffer ever waited for"
    shown = np.zeros_like(work)
    for _ in range(64):
        done = w_sum + np.maximum(runmax(back(shown, 2) - (w_sum - work)), 0.0)
        ready = np.ceil(done / vs - _EPS) * vs
        new = g_sum + np.maximum(runmax(ready - g_sum), 0.0)
        if np.array_equal(new, shown):
            break
        shown = new
    return shown - back(shown, 1)


def steady_fps(gpu_ms: float, display: Display, budget_ms: float = 0.0, frames: int = 600) -> float:
    """Presented FPS of a steady frame time (GPU work, composition included) on the display."""
    out = intervals(np.full(frames, gpu_ms), display.vsync_ms, budget_ms, display.buffering)
    return float(1000.0 / out.mean())


OFFSCREEN_PIXELS = 1920 * 1080  # GFXBench's offscreen tests


def naive_onscreen_fps(offscreen_fps: float, display: Display) -> float:
    """The baseline a user would try first: the offscreen result scaled by the pixel count, capped
    at the refresh rate (no vsync steps, no composition)."""
    w, h = display.resolution
    return min(display.refresh_hz, offscreen_fps * OFFSCREEN_PIXELS / (w * h))


@dataclass(frozen=True)
class Onscreen:
    """A benchmark presented to a display: what `fidelity predict --onscreen` prints."""

    display: Display
    render_ms: float  # the GPU's frame at the display's resolution
    composition_ms: float
    fps: float
    naive_fps: float  # naive_onscreen_fps of the same prediction's offscreen figure

    def as_dict(self) -> dict[str, object]:
        d = self.display
        return {"resolution": list(d.resolution), "refresh_hz": d.refresh_hz, "buffering": d.buffering,
                "composition": d.composition, "render_ms": round(self.render_ms, 3),
                "composition_ms": round(self.composition_ms, 3), "predicted_fps": round(self.fps, 2),
                "naive_fps": round(self.naive_fps, 2)}


def benchmark_onscreen(profile: GpuProfile, workload: Workload, params: CostParams,
                       display: Display) -> Onscreen:
    """A reference benchmark rendered at the display's resolution and presented to it (GFXBench's
    onscreen tests: the scene at native resolution, then vsync and composition)."""
    scale = params.bench_scale.get(workload.name, 1.0)
    render = float(tier_gpu_seconds(profile, workload.tiers[0], display.resolution, params,
                                    np.ones(1))[0]) * scale * 1e3
    comp = composition_ms(profile, display, params)
    naive = naive_onscreen_fps(benchmark_fps(profile, workload, params), display)
    return Onscreen(display, render, comp, steady_fps(render + comp, display), naive)


@dataclass(frozen=True)
class Presentation:
    """The simulator's frame loop presenting to each device's own display (`engine.run_batch`):
    every frame waits for a vsync with this buffering, capped or not, and carries its device's
    composition cost on the GPU. Each 1 s control tick starts on a vsync with nothing queued."""

    buffering: Buffering
    compose_ms: tuple[float, ...]  # per device, in the batch's order


def presentation_for(profiles: list[GpuProfile], params: CostParams, buffering: Buffering = "triple",
                     composition: Composition = "gpu") -> Presentation:
    """Each device's reference display (native resolution and refresh) as the frame loop uses it."""
    comp = tuple(composition_ms(p, Display(p.device.resolution, float(p.device.refresh_hz), buffering,
                                           composition), params) for p in profiles)
    return Presentation(buffering, comp)
