"""A small, seeded bench/rollouts.py: simulator-derived installs judged by the server's evaluation.
The full figures (200 rollouts of each kind) are the bench's; this keeps its claims from rotting."""

from __future__ import annotations

import importlib.util
import sys
from pathlib import Path

import pytest

from service.rollouts.plan import RolloutPlan

BENCH = Path(__file__).resolve().parents[1] / "bench" / "rollouts.py"


@pytest.fixture(scope="module")
def bench():  # type: ignore[no-untyped-def]
    spec = importlib.util.spec_from_file_location("bench_rollouts", BENCH)
    assert spec is not None and spec.loader is not None
    mod = importlib.util.module_from_spec(spec)
    sys.modules[spec.name] = mod  # its dataclasses look their module up
    spec.loader.exec_module(mod)
    return mod


@pytest.fixture(scope="module")
def cases(bench):  # type: ignore[no-untyped-def]
    return bench.build_cases(("adreno-302", "mali-t604"), seeds=2, minutes=5.0, levels=(24.0, 35.0),
                             seed=3, log=lambda *_: None)


def test_the_simulated_too_high_tier_is_one_the_governor_cannot_hold(cases) -> None:  # type: ignore[no-untyped-def]
    assert [c.gpu for c in cases] == ["adreno-302", "mali-t604"]
    for c in cases:
        assert c.pools[c.too_high].held < c.pools[c.right].held


def test_aa_rollouts_rarely_decide_wrongly_and_bad_ones_are_reverted(bench, cases) -> None:  # type: ignore[no-untyped-def]
    plan = RolloutPlan()
    res = bench.run(cases, (400, 1500), rollouts=60, plan=plan, seed=5)
    assert len(res["bad"].outcomes) == 60
    assert res["bad"].rate("revert") >= 0.9
    # 60 A/A rollouts at alpha 5 %: about 3 wrong decisions expected; 6 would be out of line
    assert res["aa_up"].rate("revert") <= 0.1
    assert res["aa_down"].rate("promote") <= 0.1
    assert res["aa_up"].rate("promote") >= 0.85  # a harmless step up goes through
    for o in res["bad"].outcomes:
        assert o.decision.look is not None and any(m.harmful for m in o.decision.metrics)
        assert o.day <= plan.max_days
    lines = bench.report(res, plan)
    assert any("false revert" in ln for ln in lines) and any("detected" in ln for ln in lines)


def test_the_bench_is_deterministic(bench, cases) -> None:  # type: ignore[no-untyped-def]
    a = bench.run(cases[:1], (400,), rollouts=4, plan=RolloutPlan(), seed=9)
    b = bench.run(cases[:1], (400,), rollouts=4, plan=RolloutPlan(), seed=9)
    for key in a:
        assert [(o.action, o.day, o.installs_canary) for o in a[key].outcomes] == \
               [(o.action, o.day, o.installs_canary) for o in b[key].outcomes]
