"""Simulated device-frames per second of the fleet engine, against two baselines in the same run.

The fleet: every profile but the conservative fallback (113 devices), 20 simulated minutes, the
`fidelity` governor, seed 0: what `fidelity fleet` and the tier rule simulate. Every frame is sampled,
every device runs its own governor each control tick.

- The engine (`simulator.engine.run_batch`): the tick of every device compiled (numba), governors
  in Python.
- Baseline 1, a straightforward per-device loop: the numpy engine (`simulator.engine_numpy`, the
  reference) run on one device at a time, a sample of the fleet: the same model, the same
  governor per device, every frame, vectorised over one device's frames of a tick. Its frame counts
  must equal the engine's for the same devices (a device's numbers do not depend on its batch), so
  the two did the same work: the bench checks it.
- Baseline 2, the previous engine: the same numpy engine on the whole fleet at once (vectorised
  across devices; the engine before it was compiled).

Targets: >= 20 M device-frames/s (absolute, so it depends on the machine's load, printed beside
it) and >= 3x the previous engine in the same run (load-independent).
"""

from __future__ import annotations

import os
import sys
import time
from collections.abc import Callable
from pathlib import Path
from typing import TypeVar

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from bench.results import figure, verdict
from device_profiles import load_profiles
from device_profiles.store import DEFAULT_ID
from simulator import engine_numpy
from simulator.run import RunConfig, simulate_many

TARGET_FRAMES_PER_S = 20e6
TARGET_OVER_PREVIOUS = 3.0
T = TypeVar("T")
REPEAT = 3
BASELINE_SAMPLE = 6  # devices of the per-device loop (it runs at a small fraction of the engine's rate)


def _timed(fn: Callable[[], T]) -> tuple[T, float]:
    t0 = time.perf_counter()
    out = fn()
    return out, time.perf_counter() - t0


def _numpy_engine(profiles: list, cfg: RunConfig) -> list:
    import simulator.run as run

    compiled = run.run_batch
    run.run_batch = engine_numpy.run_batch  # type: ignore[assignment]
    try:
        return simulate_many(profiles, cfg)
    finally:
        run.run_batch = compiled  # type: ignore[assignment]


def main() -> int:
    profiles = [p for p in load_profiles() if p.id != DEFAULT_ID]
    cfg = RunConfig(governor="fidelity", minutes=20.0, seed=0)
    simulate_many(profiles[:2], RunConfig(minutes=0.5))  # warm caches, imports and the compiled tick
    _numpy_engine(profiles[:2], RunConfig(minutes=0.5))

    # best of REPEAT for the engine and the previous engine (the machine is shared: the fastest run is
    # the one least disturbed); the per-device loop, the slowest by far, runs once
    runs, eng_s = min((_timed(lambda: simulate_many(profiles, cfg)) for _ in range(REPEAT)),
                      key=lambda r: r[1])
    eng_frames = sum(r.frames for r in runs)
    eng_rate = eng_frames / eng_s

    prev, prev_s = min((_timed(lambda: _numpy_engine(profiles, cfg)) for _ in range(REPEAT)),
                       key=lambda r: r[1])
    prev_rate = sum(r.frames for r in prev) / prev_s
    same_prev = [r.frames for r in prev] == [r.frames for r in runs]

    sample = profiles[:: max(len(profiles) // BASELINE_SAMPLE, 1)][:BASELINE_SAMPLE]
    by_id = {r.device.id: r for r in runs}
    loop_frames, loop_s, same_loop = 0, 0.0, True
    for p in sample:
        (one,), s = _timed(lambda p=p: _numpy_engine([p], cfg))
        loop_frames += one.frames
        loop_s += s
        same_loop &= one.frames == by_id[p.id].frames and bool((one.hist == by_id[p.id].hist).all())
    loop_rate = loop_frames / loop_s

    load = os.getloadavg()[0]
    print(f"fleet: {len(profiles)} devices x {cfg.minutes:.0f} simulated minutes, governor {cfg.governor}, "
          f"seed {cfg.seed}; load average {load:.1f} on {os.cpu_count()} cores")
    print(f"best of {REPEAT} for the engines; the per-device loop once")
    print(f"engine (compiled tick)         : {eng_frames:>10,} frames in {eng_s:6.2f} s = "
          f"{eng_rate / 1e6:6.2f} M frames/s")
    print(f"previous engine (numpy, fleet) : {sum(r.frames for r in prev):>10,} frames in {prev_s:6.2f} s = "
          f"{prev_rate / 1e6:6.2f} M frames/s (same frames per device: {same_prev})")
    print(f"per-device loop (numpy, {len(sample):>2} dev): {loop_frames:>10,} frames in {loop_s:6.2f} s = "
          f"{loop_rate / 1e6:6.2f} M frames/s (same frames and frame times as the engine's: {same_loop})")
    over_prev = eng_rate / prev_rate
    over_loop = eng_rate / loop_rate
    print(f"engine / previous engine       : {over_prev:6.2f} x")
    print(f"engine / per-device loop       : {over_loop:6.2f} x"
          " (the same model and governor, one device at a time)")
    figure("simulated device-frames per second", eng_rate / 1e6, "M/s",
           f"{len(profiles)} devices x 20 min, fidelity governor; load {load:.1f} on {os.cpu_count()} cores")
    figure("engine over the previous (numpy) engine", over_prev, "x", "whole fleet, same run")
    figure("engine over a per-device numpy loop", over_loop, "x",
           f"same model and governor, {len(sample)} devices one at a time, same run")

    verdict(f">= {TARGET_FRAMES_PER_S / 1e6:.0f} M device-frames/s", eng_rate >= TARGET_FRAMES_PER_S,
            f"{eng_rate / 1e6:.2f} M; absolute, at load average {load:.1f} on {os.cpu_count()} cores")
    verdict(f">= {TARGET_OVER_PREVIOUS:g}x the previous (numpy) engine, same run",
            over_prev >= TARGET_OVER_PREVIOUS, f"{over_prev:.2f}x")
    verdict("the baselines did the engine's work (same frames per device)", same_prev and same_loop,
            f"whole fleet {same_prev}, per-device loop {same_loop}")
    return 0

if __name__ == "__main__":
    from bench import results  # the same run, and its figures as JSON with --json PATH

    sys.exit(results.run(main, __file__))
