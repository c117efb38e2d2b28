"""The game's quality tiers as the service serves and judges them: names in order, each tier's
knobs, and each tier's nominal GPU cost (from the workload the service is given, costed on the
studio's reference GPU: the table a game ships and scales its measured FPS by)."""

from __future__ import annotations

from dataclasses import dataclass

from contracts.workload import Workload
from simulator.run import workload_tier_costs


@dataclass(frozen=True)
class TierLadder:
    names: tuple[str, ...]
    knobs: dict[str, dict[str, str | int | float | bool]]
    costs: tuple[float, ...]  # relative GPU time per tier, top tier = 1

    @classmethod
    def from_workload(cls, w: Workload) -> TierLadder:
        return cls(tuple(t.name for t in w.tiers), {t.name: dict(t.knobs) for t in w.tiers},
                   workload_tier_costs(w))

    def index(self, name: str) -> int:
        return self.names.index(name)

    def up_ratio(self, idx: int) -> float:
        """FPS at tier idx+1 per FPS at tier idx (by the cost table; < 1)."""
        return self.costs[idx] / self.costs[idx + 1]
