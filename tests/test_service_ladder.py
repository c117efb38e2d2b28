"""The policy predicts a GPU's FPS on the next tier with that GPU's own tier costs, and a probe
outranks the client's own step up: a GPU on the margin is not stepped up only to be stepped down."""

from __future__ import annotations

from datetime import UTC, datetime

import pytest

from service.config import ServiceSettings
from service.ladder import TierLadder
from service.rollups import flags
from simulator.run import RunConfig, device_tier_costs, simulate_many, summarize
from simulator.workload import game_workload, with_pixel_work

CFG = ServiceSettings()
HEAVY = with_pixel_work(game_workload(), 3.0)  # the demo's game: the arena x3 pixel work


def test_a_gpus_own_table_predicts_its_next_tier_where_the_reference_table_does_not(tmp_path) -> None:
    from device_profiles import get_profile
    from simulator.workload import save_workload

    path = str(save_workload(HEAVY, tmp_path / "arena-x3.toml"))
    ladder = TierLadder.from_workload(game_workload(path))
    own, ref = ladder.up_ratio(0, "adreno-304"), ladder.up_ratio(0)
    assert ladder.gpu_costs("adreno-304") == device_tier_costs(HEAVY, get_profile("adreno-304"))

    def fps(tier: str) -> float:
        cfg = RunConfig(governor="fixed", tier=tier, minutes=2.0, seed=1, workload=path)
        return float(summarize(simulate_many([get_profile("adreno-304")], cfg)[0], cfg)["summary"]["avg_fps"])

    measured = fps("low") / fps("very-low")
    # the simulated phone's FPS ratio between its two lowest tiers, against each table's: its own
    # within 5 % (what thermal and DVFS add over two minutes), the reference's over 20 % off
    assert own == pytest.approx(measured, rel=0.05)
    assert ref > 1.2 * measured


def test_unknown_and_derived_gpus_fall_back_to_the_reference_table() -> None:
    ladder = TierLadder.from_workload(HEAVY)
    assert ladder.gpu_costs("no-such-gpu") == ladder.costs
    assert ladder.gpu_costs("mali-g52-mc5-scaled") == ladder.costs
    assert ladder.gpu_costs(None) == ladder.costs
    bare = TierLadder(ladder.names, ladder.knobs, ladder.costs)  # built from names and costs alone
    assert bare.gpu_costs("adreno-304") == ladder.costs


def _report(probe: float | None, final: str) -> dict:
    return {"tier": "very-low", "final_tier": final, "target_fps": 30, "on_target": True,
            "probe_fps": probe, "duration_s": 3600.0, "profile_id": "adreno-304",
            "received_at": datetime(2026, 1, 1, tzinfo=UTC)}


def test_a_probe_outranks_the_clients_step_up() -> None:
    ladder = TierLadder.from_workload(HEAVY)
    bar = CFG.policy_margin * CFG.policy_up_slack * 30
    # an Adreno 304 measuring 90 FPS on very-low: 90 x its own ratio (0.43) = 39, under the bar
    # (43.7); the reference table would say 90 x 0.55 = 50, and its governor stepped up on that
    assert 90.0 * ladder.up_ratio(0, "adreno-304") < bar <= 90.0 * ladder.up_ratio(0)
    assert not flags(_report(90.0, "low"), ladder, CFG).room
    # the same report with a probe that clears the bar by its own table has room, whatever the
    # client did; without a probe, the client's step up is the only evidence and counts
    assert flags(_report(1.05 * bar / ladder.up_ratio(0, "adreno-304"), "very-low"), ladder, CFG).room
    assert flags(_report(None, "low"), ladder, CFG).room
    assert not flags(_report(None, "very-low"), ladder, CFG).room
