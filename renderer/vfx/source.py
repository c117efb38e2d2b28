"""The source effect: a swirling magic vortex simulated at a high frame rate, with the flow that moves it.

Owns the ground truth. The effect is a ring of noisy, spiral-armed glow carried by a 2D flow field: a
Gaussian vortex plus divergence-free curl noise (the curl of a few drifting sinusoids) and a slow updraft.
The flow is analytic in (position, time), so the baker can integrate the exact trajectories that become
the motion vectors: they come from the source's own flow, never from optical flow on its frames.

Transport is semi-Lagrangian on the *backward map* (for every pixel, where its content was at t = 0)
instead of on the colours: the map is smooth, so resampling it every step costs no detail, and the
colour is then shaded from the map with full-resolution noise. Positions and velocities are in frame-UV
units (0..1 across the frame; u to the right, v down the image, i.e. PNG row order), velocities per
second. Frames are float32 RGBA with premultiplied alpha. Everything is deterministic in the seed.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence

import numpy as np
from numpy.typing import NDArray
from scipy.ndimage import gaussian_filter, map_coordinates

F64 = NDArray[np.float64]
F32 = NDArray[np.float32]
Arr = NDArray[np.floating]

SIM_RATE = 120  # simulation steps (and native ground-truth frames) per second of effect
DURATION_S = 1.0
NOISE_RES = 256  # the noise is a fixed texture so the effect looks the same at every frame size
CACHE_BYTES = 96 * 2**20  # the backward maps kept by a caching source: all 121 steps up to 256 px
N_MODES = 6

Progress = Callable[[int], None]


def smoothstep(e0: float, e1: float, x: Arr | float) -> Arr:
    s = np.clip((np.asarray(x) - e0) / (e1 - e0), 0.0, 1.0)
    return s * s * (3.0 - 2.0 * s)


def pixel_grid(size: int, dtype: type = np.float64) -> tuple[Arr, Arr]:
    """UV of the pixel centres of a size x size frame, as (u, v) arrays indexed [row, column]."""
    c = ((np.arange(size, dtype=np.float64) + 0.5) / size).astype(dtype)
    v, u = np.meshgrid(c, c, indexing="ij")
    return u, v


class SwirlSource:
    """One seeded effect at one frame size; `render(times)` gives ground-truth frames at any times."""

    def __init__(self, seed: int = 0, size: int = 256, duration: float = DURATION_S, sim_rate: int = SIM_RATE,
                 cache: bool = False):
        """`cache` keeps the backward map of every step (within CACHE_BYTES) for repeated `render`s."""
        if size < 2:
            raise ValueError(f"frame size must be at least 2 px, got {size}")
        self.seed, self.size, self.duration, self.sim_rate = seed, size, float(duration), int(sim_rate)
        rng = np.random.default_rng(seed)
        self.center = (0.5 + rng.uniform(-0.02, 0.02), 0.52 + rng.uniform(-0.02, 0.02))
        # ~3 rad/s at the core: 5-8 px per flipbook interval at 256 px and 16 frames, enough that a
        # cross-fade visibly ghosts while the trajectories stay nearly straight over one interval
        self.omega = float(rng.uniform(2.6, 3.4) * rng.choice([-1.0, 1.0]))
        self.vortex_radius = 0.24
        self.updraft = 0.05
        angle = rng.uniform(0.0, 2.0 * math.pi, N_MODES)
        k = 2.0 * math.pi * rng.uniform(2.5, 5.0, N_MODES)
        self.k = np.stack([k * np.cos(angle), k * np.sin(angle)], axis=1)
        self.amp = 0.07 / k  # each mode's speed amplitude is a|k| = 0.07 UV/s
        self.freq = 2.0 * math.pi * rng.uniform(0.3, 1.0, N_MODES)
        self.phase = rng.uniform(0.0, 2.0 * math.pi, N_MODES)
        self.noise = _fbm(rng, NOISE_RES)
        if size < NOISE_RES:
            # band-limit the detail to the frame size: point samples of finer noise alias, and aliased
            # frames are not the smooth image a bilinear texture read reconstructs
            self.noise = gaussian_filter(self.noise, 0.6 * NOISE_RES / size, mode="wrap")
        self.hue_shift = float(rng.uniform(0.0, 2.0 * math.pi))
        self._cache: dict[int, tuple[Arr, Arr]] | None = {} if cache else None

    # -- the flow -----------------------------------------------------------------------------
    def velocity(self, u: Arr, v: Arr, t: float) -> tuple[Arr, Arr]:
        """Flow velocity in UV/s; divergence-free, so transport neither piles up nor thins the glow.

        Computed in the dtype of u and v: the simulation runs in float32, where numpy's cos is SIMD and
        ten times faster, with errors far below the 8-bit sheets' quantisation.
        """
        dx, dy = u - self.center[0], v - self.center[1]
        swirl = self.omega * np.exp((dx * dx + dy * dy) * (-0.5 / self.vortex_radius**2))
        vu, vv = -swirl * dy, swirl * dx - self.updraft
        for i in range(N_MODES):
            # stream function a sin(k.x + w t + p); velocity = (d/dy, -d/dx)
            kx, ky = float(self.k[i, 0]), float(self.k[i, 1])
            c = float(self.amp[i]) * np.cos(kx * u + ky * v + float(self.freq[i] * t + self.phase[i]))
            vu = vu + c * ky
            vv = vv - c * kx
        return vu, vv

    def _rk2(self, u: Arr, v: Arr, t: float, dt: float) -> tuple[Arr, Arr]:
        """One midpoint step of dx/dt = vel(x, t) from time t by dt (dt < 0 goes back in time)."""
        ku, kv = self.velocity(u, v, t)
        mu, mv = self.velocity(u + 0.5 * dt * ku, v + 0.5 * dt * kv, t + 0.5 * dt)
        return u + dt * mu, v + dt * mv

    def trajectories(self, u: Arr, v: Arr, t0: float, t1: float) -> tuple[Arr, Arr]:
        """Where the content at (u, v) at time t0 is at time t1, at the simulation's step size."""
        n = max(1, math.ceil(abs(t1 - t0) * self.sim_rate - 1e-9))
        dt = (t1 - t0) / n
        for i in range(n):
            u, v = self._rk2(u, v, t0 + i * dt, dt)
        return u, v

    def displacement(self, t0: float, t1: float) -> F64:
        """(size, size, 2) UV offset from each pixel centre at t0 to where its content is at t1."""
        u, v = pixel_grid(self.size, np.float32)
        u1, v1 = self.trajectories(u, v, t0, t1)
        return np.stack([u1 - u, v1 - v], axis=-1).astype(np.float64)

    # -- transport and shading ----------------------------------------------------------------
    def render(self, times: Sequence[float], progress: Progress | None = None) -> F32:
        """Ground-truth frames (len(times), size, size, 4) at any times in [0, duration], in input order.

        One pass over the fixed step grid; a time between two steps gets a partial step from the step
        before it, so a frame never depends on which other times were asked for.
        """
        ts = np.asarray(times, dtype=np.float64)
        if ts.size and (ts.min() < -1e-12 or ts.max() > self.duration + 1e-9):
            raise ValueError(f"times must lie in [0, {self.duration}] s")
        out = np.empty((ts.size, self.size, self.size, 4), dtype=np.float32)
        u, v = pixel_grid(self.size, np.float32)
        du, dv = np.zeros_like(u), np.zeros_like(v)  # backward map minus identity: smooth, starts at 0
        order = np.argsort(ts, kind="stable")
        step, dt = 0, 1.0 / self.sim_rate
        steps = round(self.duration * self.sim_rate)
        for idx in order:
            t = float(ts[idx])
            target = min(math.floor(t * self.sim_rate + 1e-9), steps)
            if self._cache:
                ahead = [k for k in self._cache if step < k <= target]
                if ahead:
                    if progress:
                        progress(max(ahead) - step)
                    step = max(ahead)
                    du, dv = self._cache[step]
            while step < target:
                du, dv = self._advect_map(u, v, du, dv, step * dt, dt)
                step += 1
                if self._cache is not None and (len(self._cache) + 1) * 2 * du.nbytes <= CACHE_BYTES:
                    self._cache[step] = (du, dv)
                if progress:
                    progress(1)
            rem = t - step * dt
            pu, pv = (du, dv) if rem <= 1e-12 else self._advect_map(u, v, du, dv, step * dt, rem)
            out[idx] = self._shade(u + pu, v + pv, t)
        if progress and step < steps:
            progress(steps - step)  # the bar always ends full
        return out

    def _advect_map(self, u: Arr, v: Arr, du: Arr, dv: Arr, t: float, dt: float) -> tuple[Arr, Arr]:
        """The backward map at t + dt: trace each pixel back by dt, read the old map there."""
        bu, bv = self._rk2(u, v, t + dt, -dt)
        coords = np.stack([bv * self.size - 0.5, bu * self.size - 0.5])
        # 'nearest' extends the edge displacement outward; the glow never reaches the frame edge
        ou = map_coordinates(du, coords, order=1, mode="nearest")
        ov = map_coordinates(dv, coords, order=1, mode="nearest")
        return bu + ou - u, bv + ov - v

    def _shade(self, pu: Arr, pv: Arr, t: float) -> F32:
        """Premultiplied RGBA of the content whose t = 0 position is (pu, pv)."""
        dx, dy = pu - self.center[0], pv - self.center[1]
        r = np.sqrt(dx * dx + dy * dy)
        theta = np.arctan2(dy, dx)
        ring = smoothstep(0.05, 0.13, r) * (1.0 - smoothstep(0.28, 0.40, r))
        arms = 0.5 + 0.5 * np.cos(3.0 * theta + 14.0 * r)
        coords = np.stack([pv * NOISE_RES - 0.5, pu * NOISE_RES - 0.5])
        n = map_coordinates(self.noise, coords, order=1, mode="grid-wrap")
        d = ring * (0.25 + 0.75 * arms) * n
        # fades in over 0.15 s and out to 35 % at the end, so a looping quad does not pop hard
        fade_in = 0.4 + 0.6 * smoothstep(0.0, 0.15, t)
        envelope = fade_in * (1.0 - 0.65 * smoothstep(0.55, 1.0, t / self.duration))
        alpha = np.clip(1.8 * d - 0.08, 0.0, 1.0) * envelope
        w = 0.5 + 0.5 * np.cos(theta + self.hue_shift + 6.0 * r)
        base = np.stack([0.95 - 0.7 * w, 0.25 + 0.6 * w, 1.0 - 0.05 * w], axis=-1)
        hot = np.clip(d * d * 2.0, 0.0, 1.0)[..., None]
        rgb = base + (1.0 - base) * hot
        return np.concatenate([rgb * alpha[..., None], alpha[..., None]], axis=-1).astype(np.float32)


def _fbm(rng: np.random.Generator, res: int) -> F64:
    """Periodic fractal noise in [0, 1]: three octaves of blurred white noise, strong mid frequencies."""
    total = np.zeros((res, res))
    for sigma, weight in ((10.0, 0.45), (5.0, 0.35), (2.5, 0.2)):
        octave = gaussian_filter(rng.standard_normal((res, res)), sigma, mode="wrap")
        total += weight * octave / octave.std()
    return 0.5 + 0.5 * np.tanh(1.2 * total)
