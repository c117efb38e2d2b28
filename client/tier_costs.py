"""The tier cost ladder the game ships: each tier's GPU cost relative to the top tier on the
studio's reference GPU, which the governors scale measured FPS by (`GovernorContext.nominal_cost`).

A game does not run a cost model at start-up: it ships the five numbers. They are data here
(`client/data/tier_costs.json`, validated by `TierCostTable`), written by `write_tier_costs` from
the simulator's own `simulator.run.nominal_tier_costs` (the cost model on the reference profile);
`tests/test_play.py` recomputes them and fails when the file is stale. Refresh it with
`python -m client.tier_costs_refresh` after a change to the workload, the cost model or its calibration.

Loading the table imports pydantic and nothing of the simulator: `client.live_governor` needs only
`governors` (the governor classes), not the cost model, scipy or the device profiles.
"""

from __future__ import annotations

import json
from functools import lru_cache
from pathlib import Path
from typing import Self

from pydantic import BaseModel, ConfigDict, Field, model_validator

TABLE_FILE = Path(__file__).with_name("data") / "tier_costs.json"


class TierCostTable(BaseModel):
    model_config = ConfigDict(extra="forbid", frozen=True)

    source: str = Field(description="how the figures were computed")
    workload: str = Field(description="the game whose tiers these are")
    reference_gpu: str = Field(description="the profile the costs were computed on")
    tiers: tuple[str, ...] = Field(min_length=1, description="tier names, lowest quality first")
    quality: tuple[float, ...] = Field(description="perceived quality per tier, top = 1")
    nominal_cost: tuple[float, ...] = Field(description="GPU time per tier relative to the top tier")

    @model_validator(mode="after")
    def _check(self) -> Self:
        n = len(self.tiers)
        if len(self.quality) != n or len(self.nominal_cost) != n:
            raise ValueError("tiers, quality and nominal_cost must have one entry per tier")
        if any(not c > 0 for c in self.nominal_cost) or abs(self.nominal_cost[-1] - 1.0) > 1e-9:
            raise ValueError("nominal_cost must be positive and 1 at the top tier")
        if any(not 0 < q <= 1 for q in self.quality):
            raise ValueError("quality must be in (0, 1]")
        return self


@lru_cache(maxsize=4)
def load_tier_costs(path: Path = TABLE_FILE) -> TierCostTable:
    return TierCostTable.model_validate(json.loads(path.read_text()))
