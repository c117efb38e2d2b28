"""Milliseconds per frame of every renderer tier at 1280x720 on this machine, as ratios to ultra.

All tiers are built first and then rendered in interleaved rounds (very-low, low, ..., ultra, again),
so a noisy neighbour slows every tier alike; each figure is the median over the rounds. Frame time is
submit-to-finish (ctx.finish()), without the image read-back, beside the GPU time of the frame's timer
query. `ultra 1x` is ultra without its 4x MSAA, in the same rounds: the multisampling's measured cost.
Targets: every tier strictly cheaper than the one above it, and `low` at least 3x cheaper than `ultra`.
"""

from __future__ import annotations

import itertools
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from bench.results import verdict
from renderer.arena_renderer import ArenaRenderer
from renderer.context import describe, shared_context
from renderer.tiers import get_tier, tier_names

SIZE = (1280, 720)
ROUNDS = 9
CAMERA = "battle"
NO_MSAA = "ultra 1x"


def main() -> int:
    ctx = shared_context()
    print(f"renderer: {describe(ctx)['renderer']}  ({describe(ctx)['version']})")
    names = tier_names()
    tiers = {n: get_tier(n) for n in names}
    tiers[NO_MSAA] = tiers["ultra"].model_copy(update={"msaa": 1})
    renderers = {n: ArenaRenderer(ctx, t, SIZE) for n, t in tiers.items()}
    for r in renderers.values():  # warm-up: shader compilation, first uploads
        r.render(0.5, CAMERA, read_back=False)
    times: dict[str, list[float]] = {n: [] for n in tiers}
    gpu: dict[str, list[float]] = {n: [] for n in tiers}
    for k in range(ROUNDS):
        for n in tiers:
            t0 = time.perf_counter()
            frame = renderers[n].render(1.0 + k / 30.0, CAMERA, read_back=False)
            times[n].append((time.perf_counter() - t0) * 1e3)
            if frame.gpu_ms is not None:
                gpu[n].append(frame.gpu_ms)
    for r in renderers.values():
        r.release()
    med = {n: float(np.median(times[n])) for n in tiers}
    gmed = {n: float(np.median(gpu[n])) if gpu[n] else float("nan") for n in tiers}
    top = med["ultra"]
    print(f"{SIZE[0]}x{SIZE[1]}, camera {CAMERA}, median of {ROUNDS} interleaved rounds")
    print(f"{'tier':10} {'ms/frame':>9} {'vs ultra':>9} {'ultra / tier':>13} {'GPU ms':>8}")
    for n in tiers:
        print(f"{n:10} {med[n]:9.1f} {med[n] / top:9.3f} {top / med[n]:12.2f}x {gmed[n]:8.1f}")
    print(f"4x MSAA on ultra: {top / med[NO_MSAA]:.2f}x the frame time of ultra at 1x "
          f"({gmed['ultra'] / gmed[NO_MSAA]:.2f}x its GPU time)")
    down = all(med[a] < med[b] for a, b in itertools.pairwise(names))
    verdict("every tier strictly cheaper going down", down,
            " > ".join(f"{n} {med[n]:.1f}" for n in reversed(names)) + " ms")
    verdict("low at least 3x cheaper than ultra", top / med["low"] >= 3.0, f"{top / med['low']:.2f}x")
    return 0


if __name__ == "__main__":
    import sys

    import results  # bench/results.py: the same run, and its figures as JSON with --json PATH

    sys.exit(results.run(main, __file__))
