"""Seeds: a device's numbers depend on its seed and nothing else (not on the rest of the batch)."""

from __future__ import annotations

import json

from device_profiles import get_profile
from simulator.run import RunConfig, simulate_many, summarize


def _json(ids: list[str], cfg: RunConfig) -> list[str]:
    runs = simulate_many([get_profile(i) for i in ids], cfg)
    return [json.dumps(summarize(r, cfg)) for r in runs]


def test_a_device_gives_the_same_numbers_alone_and_in_a_fleet() -> None:
    cfg = RunConfig(governor="fidelity", minutes=5, seed=11)
    alone = _json(["adreno-530"], cfg)[0]
    fleet = _json(["adreno-330", "adreno-530", "apple-a13"], cfg)[1]
    assert alone == fleet


def test_repeat_runs_are_identical_and_seeds_matter() -> None:
    cfg = RunConfig(governor="feedback", minutes=4, seed=3)
    assert _json(["mali-t760mp8"], cfg) == _json(["mali-t760mp8"], cfg)
    other = RunConfig(governor="feedback", minutes=4, seed=4)
    assert _json(["mali-t760mp8"], cfg) != _json(["mali-t760mp8"], other)
