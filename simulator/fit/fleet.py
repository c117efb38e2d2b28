"""What a workload does on every profile: cold and thermally settled FPS per tier, and the tier the
talk's rule gives (target 30 or 60 from the settled FPS at the top tier, then the best tier that
holds 30 % over the target), with the share of the fleet on each tier.

Settled = minutes 20-30 of the top tier played uncapped in the simulator (`engine.run_batch`):
the time at each DVFS step there weighs every tier's FPS at that step (an uncapped GPU-bound game
keeps the GPU saturated whatever its tier, so the clocks it settles at are the top tier's).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from contracts.workload import Workload
from device_profiles.model import GpuProfile
from simulator import device_model
from simulator.cost_model import CostParams, pass_times
from simulator.engine import run_batch
from simulator.fit.measurements import SETTLED_FROM_MINUTES, SETTLED_MINUTES
from simulator.governors import REGISTRY, GovernorContext
from simulator.governors.targets import MARGIN, choose_target

LIMITS = ("alu", "tex", "mem", "cpu")


@dataclass(frozen=True)
class ProfilePrediction:
    profile: GpuProfile
    peak_fps: np.ndarray  # (tiers,) cold start, top DVFS step
    settled_fps: np.ndarray  # (tiers,)
    target_fps: int
    tier: int  # recommended
    holds: bool  # the recommended tier holds 1.3 x target once settled
    bound_by: str  # the limit that costs the top tier most: alu, tex, mem or cpu

    def as_dict(self, w: Workload) -> dict[str, object]:
        names = [t.name for t in w.tiers]
        return {
            "profile": self.profile.id,
            "name": self.profile.name,
            "peak_fps": {n: round(float(v), 1) for n, v in zip(names, self.peak_fps, strict=True)},
            "settled_fps": {n: round(float(v), 1)
                            for n, v in zip(names, self.settled_fps, strict=True)},
            "target_fps": self.target_fps,
            "tier": names[self.tier],
            "holds_margin": self.holds,
            "bound_by": self.bound_by,
        }


def _bound_by(profile: GpuProfile, w: Workload, params: CostParams, cpu_ms: float) -> str:
    t = pass_times(profile, w.tiers[-1], w.resolution or profile.device.resolution, params)
    if cpu_ms > 1e3 * float(t.seconds(np.ones(1))[0]):
        return "cpu"
    per_pass = np.stack([t.alu, t.tex, t.mem])  # (3, passes): each pass costs its largest
    which = per_pass.argmax(axis=0)
    totals = [float(per_pass[k][which == k].sum()) for k in range(3)]
    return LIMITS[int(np.argmax(totals))]


def predict_fleet(w: Workload, profiles: list[GpuProfile], params: CostParams,
                  seed: int = 0) -> list[ProfilePrediction]:
    devices = [device_model.build(p, w, params) for p in profiles]
    top = len(w.tiers) - 1
    govs = [REGISTRY["fixed"](GovernorContext(
        tier_names=tuple(t.name for t in w.tiers), quality=tuple(t.quality for t in w.tiers),
        nominal_cost=(1.0,) * len(w.tiers), refresh_hz=d.refresh_hz, tier=top)) for d in devices]
    runs = run_batch(devices, govs, SETTLED_MINUTES, seed)
    out = []
    for p, d, run in zip(profiles, devices, runs, strict=True):
        fps = 1000.0 / np.maximum(d.gpu_ms, d.cpu_ms[:, None])  # (tiers, steps)
        tl = run.timeline
        sel = tl.t_s > SETTLED_FROM_MINUTES * 60.0
        steps = np.searchsorted(d.clocks_mhz, tl.clock_mhz[sel])
        share = np.bincount(steps, minlength=len(d.clocks_mhz)) / max(int(sel.sum()), 1)
        settled = fps @ share
        target = choose_target(float(settled[-1]), d.refresh_hz)
        ok = np.nonzero(settled >= MARGIN * target)[0]
        tier = int(ok[-1]) if len(ok) else 0
        out.append(ProfilePrediction(p, fps[:, -1], settled, target, tier, bool(len(ok)),
                                     _bound_by(p, w, params, float(d.cpu_ms[-1]))))
    return out


def tier_share(w: Workload, preds: list[ProfilePrediction]) -> dict[str, float]:
    """Share of the profiles on each tier (every profile counts once: the fleet per GPU model)."""
    counts = np.bincount([p.tier for p in preds], minlength=len(w.tiers))
    n = max(len(preds), 1)
    return {t.name: round(float(c) / n, 4) for t, c in zip(w.tiers, counts, strict=True)}
