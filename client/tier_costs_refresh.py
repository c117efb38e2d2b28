"""Refreshing `client/data/tier_costs.json` from the simulator's cost model (build time only: the
game ships the file, and `client.tier_costs` reads it without the simulator):
`python -m client.tier_costs_refresh` after a change to the workload, the cost model or its
calibration."""

from __future__ import annotations

import json
from pathlib import Path

from client.tier_costs import TABLE_FILE, TierCostTable, load_tier_costs

WORKLOAD = "arena"  # the game `fidelity play` renders: the renderer's measured arena
DIGITS = 6  # relative costs; the governors use them as ratios of FPS, far coarser than this


def compute_tier_costs(workload: str = WORKLOAD) -> TierCostTable:
    """The table from the simulator (the cost model: scipy, the profiles); build time only."""
    from simulator.run import REFERENCE_GPU, nominal_tier_costs
    from simulator.workload import game_workload

    w = game_workload(workload)
    return TierCostTable(
        source=f"simulator.run.nominal_tier_costs({workload!r}): the calibrated cost model on "
        f"{REFERENCE_GPU}, each tier's GPU time over the top tier's (python -m client.tier_costs)",
        workload=workload, reference_gpu=REFERENCE_GPU, tiers=tuple(t.name for t in w.tiers),
        quality=tuple(t.quality for t in w.tiers),
        nominal_cost=tuple(round(c, DIGITS) for c in nominal_tier_costs(workload)))


def write_tier_costs(path: Path = TABLE_FILE, workload: str = WORKLOAD) -> TierCostTable:
    table = compute_tier_costs(workload)
    path.write_text(json.dumps(table.model_dump(mode="json"), indent=2) + "\n")
    load_tier_costs.cache_clear()
    return table


if __name__ == "__main__":
    print(f"wrote {TABLE_FILE}: {write_tier_costs().nominal_cost}")
