"""Where the tier ladder spans 30 FPS on this machine: the basis of `fidelity play`'s default size.

For each candidate output size and unit model, every tier is built as `fidelity play` builds it
(anisotropy as its driver workaround sets it) and rendered in interleaved rounds at moving scene
times (a noisy neighbour slows every tier alike); each figure is the median work per frame
(render to finish, no read-back), as FPS. The ladder "spans" the target when the bottom tier
clears 1.3 x 30 = 39 FPS (the talk's headroom) and the top tier does not reach 30: then the
governor has a real choice to make (the target, a verdict: at `fidelity play`'s default size and
model, judged on llvmpipe, the renderer the default is chosen for). Also: one frame that
llvmpipe's anisotropic filtering turns into seconds, with it on and off (why play turns it off on
llvmpipe), as a ratio.

    python bench/play_ladder.py [--quick]
"""

from __future__ import annotations

import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from bench.results import verdict
from client.cli import PLAY_MODEL, PLAY_SIZE
from client.play import anisotropy_for
from renderer.arena_renderer import ArenaRenderer
from renderer.context import describe, shared_context
from renderer.tiers import get_tier, tier_names

SIZES = ((160, 90), (256, 144), (320, 180), (480, 270), (640, 360))
MODELS = (PLAY_MODEL, None)  # the generated unit, and the arena's default (CesiumMan with the assets)
ROUNDS = 9
TARGET, MARGIN = 30.0, 1.3
# a frame that anisotropic filtering makes pathological on llvmpipe (Mesa 22.3): tier, size, scene time
ANISO_CASE = ("low", (160, 90), 7.0)


def ladder(ctx, size: tuple[int, int], model: str | None, aniso: float, rounds: int) -> dict[str, float]:  # type: ignore[no-untyped-def]
    names = tier_names()
    rs = {n: ArenaRenderer(ctx, get_tier(n), size, unit_model=model, anisotropy=aniso) for n in names}
    for r in rs.values():
        r.render(0.0, read_back=False)
    times: dict[str, list[float]] = {n: [] for n in names}
    for k in range(rounds):
        for n in names:
            t0 = time.perf_counter()
            rs[n].render(0.37 * k + 0.11, read_back=False)
            times[n].append((time.perf_counter() - t0) * 1e3)
    for r in rs.values():
        r.release()
    return {n: float(np.median(v)) for n, v in times.items()}


def main(argv: list[str]) -> int:
    quick = "--quick" in argv
    ctx = shared_context()
    gl = describe(ctx)["renderer"]
    aniso = anisotropy_for(gl)
    names = tier_names()
    print(f"renderer: {gl}; anisotropy {aniso:g} (fidelity play's setting for it)")
    print(f"median work per frame over {ROUNDS} interleaved rounds, as FPS; spans = bottom >= "
          f"{MARGIN * TARGET:.0f} FPS and top < {TARGET:.0f} FPS")
    print(f"{'size':>9} {'model':10} " + " ".join(f"{n:>9}" for n in names) + "  spans")
    sizes = ((320, 180),) if quick else SIZES
    default_spans: bool | None = None
    default_fps: list[float] = []
    for model in MODELS:
        for size in sizes:
            ms = ladder(ctx, size, model, aniso, 3 if quick else ROUNDS)
            fps = [1000.0 / ms[n] for n in names]
            spans = fps[0] >= MARGIN * TARGET and fps[-1] < TARGET
            tag = " (default)" if f"{size[0]}x{size[1]}" == PLAY_SIZE and model == PLAY_MODEL else ""
            if tag:
                default_spans = spans
                default_fps = fps
            print(f"{size[0]:>4}x{size[1]:<4} {model or 'arena':10} " + " ".join(f"{f:9.1f}" for f in fps)
                  + f"  {'yes' if spans else 'no'}{tag}", flush=True)
    if not quick:
        tier, size, t = ANISO_CASE
        out = {}
        for a in (4.0, 1.0):
            r = ArenaRenderer(ctx, get_tier(tier), size, unit_model=PLAY_MODEL, anisotropy=a)
            r.render(t - 0.5, read_back=False)
            t0 = time.perf_counter()
            r.render(t, read_back=False)
            out[a] = (time.perf_counter() - t0) * 1e3
            r.release()
        print(f"anisotropy on {tier} {size[0]}x{size[1]} at t={t:g} s: 4x {out[4.0]:.0f} ms, off "
              f"{out[1.0]:.0f} ms ({out[4.0] / out[1.0]:.0f}x)")
    if default_spans is not None:
        # fidelity play's default size is chosen for llvmpipe (client/cli.py); a GPU clears 30 FPS on
        # every tier at it, which says nothing about the choice
        on_llvmpipe = "llvmpipe" in gl.lower()
        verdict(f"the ladder spans {TARGET:.0f} FPS at fidelity play's default ({PLAY_SIZE}, {PLAY_MODEL})",
                default_spans if on_llvmpipe else None,
                f"bottom {default_fps[0]:.1f} FPS, top {default_fps[-1]:.1f} FPS",
                cannot_judge="" if on_llvmpipe else f"the default is chosen for llvmpipe; GL_RENDERER is {gl}")
    return 0


if __name__ == "__main__":
    import sys

    import results  # bench/results.py: the same run, and its figures as JSON with --json PATH

    sys.exit(results.run(main, __file__, takes_argv=True))
