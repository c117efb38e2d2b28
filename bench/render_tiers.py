"""Milliseconds per frame of every renderer tier at 1280x720 on this machine, as ratios to ultra.

All tiers are built first and then rendered in interleaved rounds (very-low, low, ..., ultra, again),
so a noisy neighbour slows every tier alike; each figure is the median over the rounds. Frame time is
submit-to-finish (ctx.finish()), without the image read-back. Targets: every tier strictly cheaper
than the one above it, and `low` at least 3x cheaper than `ultra`.
"""

from __future__ import annotations

import itertools
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from renderer.arena_renderer import ArenaRenderer
from renderer.context import describe, shared_context
from renderer.tiers import get_tier, tier_names

SIZE = (1280, 720)
ROUNDS = 9
CAMERA = "battle"


def main() -> int:
    ctx = shared_context()
    print(f"renderer: {describe(ctx)['renderer']}  ({describe(ctx)['version']})")
    names = tier_names()
    renderers = {n: ArenaRenderer(ctx, get_tier(n), SIZE) for n in names}
    for r in renderers.values():  # warm-up: shader compilation, first uploads
        r.render(0.5, CAMERA, read_back=False)
    times: dict[str, list[float]] = {n: [] for n in names}
    for k in range(ROUNDS):
        for n in names:
            t0 = time.perf_counter()
            renderers[n].render(1.0 + k / 30.0, CAMERA, read_back=False)
            times[n].append((time.perf_counter() - t0) * 1e3)
    for r in renderers.values():
        r.release()
    med = {n: float(np.median(times[n])) for n in names}
    top = med["ultra"]
    print(f"{SIZE[0]}x{SIZE[1]}, camera {CAMERA}, median of {ROUNDS} interleaved rounds")
    print(f"{'tier':10} {'ms/frame':>9} {'vs ultra':>9} {'ultra / tier':>13}")
    for n in names:
        print(f"{n:10} {med[n]:9.1f} {med[n] / top:9.3f} {top / med[n]:12.2f}x")
    down = all(med[a] < med[b] for a, b in itertools.pairwise(names))
    ok_low = top / med["low"] >= 3.0
    print(f"{'PASS' if down else 'FAIL'} every tier strictly cheaper going down")
    print(f"{'PASS' if ok_low else 'FAIL'} low at least 3x cheaper than ultra ({top / med['low']:.2f}x)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
