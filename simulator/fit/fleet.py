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
from governors import REGISTRY, GovernorContext
from governors.targets import MARGIN, choose_target
from simulator import device_model
from simulator.cost_model import CostParams, pass_times
from simulator.engine import run_batch
from simulator.fit.measurements import SETTLED_FROM_MINUTES, SETTLED_MINUTES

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
    settled_share: np.ndarray  # (steps,) share of minutes 20-30 at each DVFS step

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
        tier, target, holds = talk_tier(settled, d.refresh_hz)
        out.append(ProfilePrediction(p, fps[:, -1], settled, target, tier, holds,
                                     _bound_by(p, w, params, float(d.cpu_ms[-1])), share))
    return out


def talk_tier(settled: np.ndarray, refresh_hz: int) -> tuple[int, int, bool]:
    """(tier, target, holds) by the talk's rule from settled FPS per tier (..., tiers): the target
    from the top tier, then the best tier holding MARGIN x it (the lowest when none does)."""
    target = choose_target(float(settled[-1]), refresh_hz)
    ok = np.nonzero(settled >= MARGIN * target)[0]
    return (int(ok[-1]) if len(ok) else 0), target, bool(len(ok))


def bootstrap_tiers(base: Workload, preds: list[ProfilePrediction], xs: np.ndarray,
                    params: CostParams) -> np.ndarray:
    """(B, profiles) the talk's tier of every profile under each bootstrap refit's log factors
    `xs` (B, 4) of `base`. Each refit reuses the fitted game's settled clocks per profile
    (`settled_share`) instead of simulating the fleet again for each (a second per refit): played
    uncapped, a GPU-bound game keeps the GPU saturated whatever its weight, and the power model
    charges a saturated GPU the same, so its clocks settle the same (a profile a refit turns
    CPU-bound is the exception: its GPU idles some and runs cooler, so its tier here is, if
    anything, conservative)."""
    from simulator.fit.model import ladder_design

    top = len(base.tiers)
    d = ladder_design([p.profile for p in preds], base, params)
    share = np.zeros((len(preds), d.cfrac.shape[1]))
    for i, p in enumerate(preds):
        share[i, : len(p.settled_share)] = p.settled_share
    out = np.zeros((len(xs), len(preds)), dtype=int)
    for b, x in enumerate(np.asarray(xs, dtype=float)):
        fps = d.step_fps(x).reshape(len(preds), top, -1)  # (profiles, tiers, steps)
        settled = np.einsum("pts,ps->pt", fps, share)
        for i, p in enumerate(preds):
            out[b, i] = talk_tier(settled[i], p.profile.device.refresh_hz)[0]
    return out


def tier_stability(preds: list[ProfilePrediction], tiers: np.ndarray) -> np.ndarray:
    """(profiles,) share of the bootstrap refits that give each profile its fitted tier."""
    want = np.array([p.tier for p in preds])
    return (tiers == want[None, :]).mean(axis=0) if len(tiers) else np.full(len(preds), np.nan)


def tier_share_interval(w: Workload, tiers: np.ndarray, lo: float = 16.0,
                        hi: float = 84.0) -> dict[str, tuple[float, float]]:
    """68 % bootstrap interval of the share of profiles on each tier."""
    if not len(tiers):
        return {}
    n = len(w.tiers)
    shares = np.stack([np.bincount(t, minlength=n) / tiers.shape[1] for t in tiers])  # (B, tiers)
    q = np.percentile(shares, [lo, hi], axis=0)
    return {t.name: (round(float(q[0, i]), 4), round(float(q[1, i]), 4))
            for i, t in enumerate(w.tiers)}


def tier_share(w: Workload, preds: list[ProfilePrediction]) -> dict[str, float]:
    """Share of the profiles on each tier (every profile counts once: the fleet per GPU model)."""
    counts = np.bincount([p.tier for p in preds], minlength=len(w.tiers))
    n = max(len(preds), 1)
    return {t.name: round(float(c) / n, 4) for t, c in zip(w.tiers, counts, strict=True)}
