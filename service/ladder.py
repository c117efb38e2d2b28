"""The game's quality tiers as the service serves and judges them: names in order, each tier's
knobs, and each tier's cost, relative to the top tier: the reference GPU's table (from the workload
the service is given, costed on the studio's reference GPU: the table a game ships and scales its
measured FPS by) and, where the GPU has a profile, that GPU's own table from the same cost model.
The policy predicts a GPU's FPS on the next tier with its own table: the reference table promised an
Adreno 304 50 FPS on `low` where it measures 39, and the policy stepped it up only to step it down
again at the next look."""

from __future__ import annotations

from dataclasses import dataclass, field

from contracts.workload import Workload
from device_profiles import get_profile
from simulator.run import device_tier_costs, workload_tier_costs


@dataclass(frozen=True)
class TierLadder:
    names: tuple[str, ...]
    knobs: dict[str, dict[str, str | int | float | bool]]
    costs: tuple[float, ...]  # relative GPU time per tier on the reference GPU, top tier = 1
    workload: Workload | None = field(default=None, compare=False, repr=False)
    # per profile id, its own table (None: no stored profile, the reference table serves); bounded
    # by the number of profiles, filled on first use
    _per_gpu: dict[str, tuple[float, ...] | None] = field(default_factory=dict, compare=False, repr=False)

    @classmethod
    def from_workload(cls, w: Workload) -> TierLadder:
        return cls(tuple(t.name for t in w.tiers), {t.name: dict(t.knobs) for t in w.tiers},
                   workload_tier_costs(w), w)

    def index(self, name: str) -> int:
        return self.names.index(name)

    def gpu_costs(self, profile_id: str | None) -> tuple[float, ...]:
        """The table of one GPU: its own where it has a stored profile and the ladder its workload,
        else the reference GPU's (a scaled or unknown GPU, a ladder built from names alone)."""
        if profile_id is None or self.workload is None:
            return self.costs
        if profile_id not in self._per_gpu:
            try:  # a SoC's settings row (`service.soc_settings`) plays its GPU's table
                profile = get_profile(profile_id.split("@", 1)[0])
            except KeyError:
                own = None
            else:
                own = device_tier_costs(self.workload, profile) if profile.supported else None
            self._per_gpu[profile_id] = own
        return self._per_gpu[profile_id] or self.costs

    def up_ratio(self, idx: int, profile_id: str | None = None) -> float:
        """FPS at tier idx+1 per FPS at tier idx (< 1), on that GPU's table (`gpu_costs`)."""
        costs = self.gpu_costs(profile_id)
        return costs[idx] / costs[idx + 1]
