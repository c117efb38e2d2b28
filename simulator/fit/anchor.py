"""The default game: the arena's measured tier ladder, scaled to the talk's example on the studio's
reference phone.

The measured arena is light: the talk's rule puts most of the profiles that can run it on its top
tier (about 5 in 6; the README gives the day's count, which moves as profiles are added) and more
than half at a 60 FPS target, so a governor has little to decide. Real games are heavier: Genshin
Impact, fitted to its published frame rates (`fidelity workload fit`, README), costs 7-18x the
arena's DRAM and texture limits where its data identify them. The talk's own example fixes the
weight of the game it was made for: a device that stabilises at 25 FPS at its starting quality
gets a 30 FPS target and needs a setting that holds 40. The anchor puts that device at the
studio's reference phone (`simulator.run.REFERENCE_GPU`, whose tier costs ship with the game): the
arena's every GPU limit (ALU, texture, DRAM) times one factor, so that it settles at ANCHOR_FPS at
the top tier, played uncapped.

`python -m simulator.fit.anchor` rewrites the file: run it after a new arena export
(contracts/data/arena_workload.toml) or a recalibration of the cost model or the reference
profile. A test checks that the file is the arena scaled by the factor it states ("stale"
otherwise) and that the anchor holds to ANCHOR_TOLERANCE_FPS.
"""

from __future__ import annotations

import math
import re
from pathlib import Path

from contracts.workload import Workload, write_workload
from device_profiles import get_profile
from simulator.cost_model import CostParams
from simulator.fit.model import Factors, scaled_workload
from simulator.tier_rule import choose_tiers

ANCHOR_FPS = 25.0
# what the test allows: the bisection lands far closer (24 halvings of a x400 range, the factor then
# rounded to 3 decimals); 0.5 FPS keeps the talk's 30 FPS target and "holds 40" unambiguous
ANCHOR_TOLERANCE_FPS = 0.5
NAME = "arena-anchored"
FILE = Path(__file__).resolve().parents[1] / "data" / f"{NAME}_workload.toml"
_FACTOR = re.compile(r"every GPU limit x([0-9.]+)")


def settled_top_fps(w: Workload, profile_id: str, params: CostParams, seed: int = 0) -> float:
    return float(choose_tiers(w, [get_profile(profile_id)], params, seed)[0].settled_fps[-1])


def anchored(base: Workload, profile_id: str, params: CostParams,
             fps: float = ANCHOR_FPS) -> tuple[Workload, float]:
    """The base x one factor on every GPU limit such that `profile_id` settles at `fps` at the
    top tier (bisection on the log factor: settled FPS falls monotonically with it)."""
    lo, hi = 0.0, 6.0  # log factor: x1 .. x400
    for _ in range(24):
        mid = 0.5 * (lo + hi)
        s = math.exp(mid)
        w = scaled_workload(base, Factors(s, s, s, 1.0), NAME, "", "")
        if settled_top_fps(w, profile_id, params) > fps:
            lo = mid
        else:
            hi = mid
    s = round(math.exp(0.5 * (lo + hi)), 3)
    return _document(base, s, profile_id), s


def _document(base: Workload, s: float, profile_id: str) -> Workload:
    p = get_profile(profile_id)
    provenance = (
        f"the {base.name} tier ladder with every GPU limit x{s} (ALU, texture and DRAM work of "
        f"every pass; CPU as measured) so that the studio's reference phone ({profile_id}, "
        f"{p.device.name}) settles at {ANCHOR_FPS:g} FPS at the top tier played uncapped (minutes "
        f"20-30 of the simulator): the talk's example of a device that stabilises at 25 FPS at its "
        f"starting quality, gets a 30 FPS target and needs a setting that holds 40. Written by "
        f"`python -m simulator.fit.anchor`. Base: {base.provenance}"
    )
    return scaled_workload(base, Factors(s, s, s, 1.0), NAME,
                           f"{base.description}; weighted as the talk's game (anchored)",
                           provenance)


def stated_factor(w: Workload) -> float:
    m = _FACTOR.search(w.provenance)
    if m is None:
        raise ValueError(f"{w.name}: no anchor factor in the provenance")
    return float(m.group(1))


def rebuild(base: Workload, profile_id: str, s: float) -> Workload:
    """The anchored game for a stated factor (what the file must equal)."""
    return _document(base, s, profile_id)


def main() -> None:
    from simulator.run import REFERENCE_GPU, params
    from simulator.workload import game_workload

    w, s = anchored(game_workload("arena"), REFERENCE_GPU, params())
    write_workload(w, FILE, header="Written by `python -m simulator.fit.anchor`: the default "
                   "game (see simulator/fit/anchor.py). Re-run it after a new arena export or a "
                   "recalibration.")
    print(f"{FILE}: arena x{s}; {REFERENCE_GPU} settles at "
          f"{settled_top_fps(w, REFERENCE_GPU, params()):.1f} FPS at the top tier")


if __name__ == "__main__":
    main()
