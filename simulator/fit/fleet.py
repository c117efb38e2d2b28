"""A fitted game across the fleet: the tier the one tier rule (`simulator.tier_rule`: the talk's
30 % margin on thermally settled FPS) gives every profile under each bootstrap refit, how stable
each profile's tier is, and the share of the fleet on each tier.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from contracts.workload import Workload
from device_profiles.model import GpuProfile
from device_profiles.socs import SocLevel, soc_level, socs_of, with_soc
from simulator.cost_model import CostParams
from simulator.tier_rule import ProfilePrediction, tier_from_settled


def bootstrap_tiers(base: Workload, preds: list[ProfilePrediction], xs: np.ndarray,
                    params: CostParams) -> np.ndarray:
    """(B, profiles) the tier rule's tier of every profile under each bootstrap refit's log factors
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
            out[b, i] = tier_from_settled(settled[i], p.profile.device.refresh_hz)[0]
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


@dataclass(frozen=True)
class SocPrediction:
    """A profile as it ships in one SoC (`device_profiles.socs`: that SoC's GPU clock and CPU
    single-core score), the tier rule's answer there, and whether its tier or target differs from
    the profile's own."""

    soc: str
    level: SocLevel
    prediction: ProfilePrediction
    differs: bool

    def as_dict(self, w: Workload) -> dict[str, object]:
        d = self.prediction.as_dict(w)
        d.update(soc=self.soc, soc_level=self.level.as_dict(), differs_from_profile=self.differs)
        return d


def predict_socs(w: Workload, preds: list[ProfilePrediction], params: CostParams,
                 seed: int = 0) -> list[SocPrediction]:
    """Every predicted profile at each SoC it ships in (the tier rule, `choose_tiers`, on the
    profile costed at that SoC; one batch of simulations)."""
    from simulator.tier_rule import choose_tiers

    todo: list[tuple[ProfilePrediction, SocLevel, GpuProfile]] = []
    for p in preds:
        for soc in socs_of(p.profile.id):
            level = soc_level(p.profile, soc)
            if level is None:
                continue
            costed = with_soc(p.profile, level)
            if costed is not p.profile:
                todo.append((p, level, costed))
    if not todo:
        return []
    runs = choose_tiers(w, [c for *_, c in todo], params, seed)
    return [SocPrediction(level.soc, level, r, (r.tier, r.target_fps) != (p.tier, p.target_fps))
            for (p, level, _), r in zip(todo, runs, strict=True)]
