"""A small, seeded bench/rollouts.py: simulator-derived installs judged by the server's evaluation.
The full figures (200 rollouts of each kind) are the bench's; this keeps its claims from rotting."""

from __future__ import annotations

import importlib.util
import sys
from pathlib import Path

import pytest

from service.rollouts.plan import RolloutPlan

BENCH = Path(__file__).resolve().parents[1] / "bench" / "rollouts.py"


def _load(name: str, path: Path):  # type: ignore[no-untyped-def]
    spec = importlib.util.spec_from_file_location(name, path)
    assert spec is not None and spec.loader is not None
    mod = importlib.util.module_from_spec(spec)
    sys.modules[spec.name] = mod  # its dataclasses look their module up
    spec.loader.exec_module(mod)
    return mod


@pytest.fixture(scope="module")
def bench():  # type: ignore[no-untyped-def]
    return _load("bench_rollouts", BENCH)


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
    res = bench.run(cases, (400, 1500), rollouts=40, plan=plan, seed=5)
    assert len(res["bad"].outcomes) == 40
    # 40 A/A rollouts at alpha 5 %: about 2 wrong decisions expected; 4 would be out of line
    assert res["aa_up"].rate("revert") <= 0.1
    assert res["aa_down"].rate("promote") <= 0.1
    assert res["aa_up"].rate("promote") >= 0.85  # a harmless step up goes through
    # the frame rate sinks a tier too high; only a guardrail sees the other two (same on-target share)
    for kind, guard in (("bad", None), ("drain", "drain_pct_per_h"), ("slow", "slow_frame_share")):
        assert res[kind].rate("revert") >= 0.9, kind
        for o in res[kind].outcomes:
            assert o.decision.look is not None and o.day <= plan.max_days
            if o.action == "revert" and guard is not None:
                harmed = {m.name for m in o.decision.metrics if m.harmful}
                assert guard in harmed, (kind, harmed)
    for o in res["aa_up"].outcomes:  # promoted stage by stage: never to everyone at a first look
        if o.action == "promote":
            assert o.decision.share_from == plan.ramp[-2] and o.decision.look is not None
            assert o.decision.look.index >= 2 and o.day >= plan.stages * plan.min_days
    lines = bench.report(res, plan)
    assert any("false revert" in ln for ln in lines) and any("drain +6%/h" in ln for ln in lines)


def test_the_guardrail_sweep_finds_where_detection_reaches_90(bench, cases) -> None:  # type: ignore[no-untyped-def]
    """A drain within the tolerance is not a harm; twice the tolerance is caught: detection grows
    with the effect and crosses 90 % between the two."""
    plan = RolloutPlan()
    res = bench.sweep(cases, (1500,), 12, plan, 7, "drain", (2.0, 8.0))
    assert res[2.0].rate("revert") <= 0.25 and res[8.0].rate("revert") >= 0.9
    assert bench.at_90(res) == 8.0
    line = bench.sweep_report("drain", " %/h", res, plan.drain_tolerance_pct_per_h)
    assert "reaches 90 % at +8 %/h" in line[1]


def test_the_bench_is_deterministic(bench, cases) -> None:  # type: ignore[no-untyped-def]
    a = bench.run(cases[:1], (400,), rollouts=4, plan=RolloutPlan(), seed=9)
    b = bench.run(cases[:1], (400,), rollouts=4, plan=RolloutPlan(), seed=9)
    for key in a:
        assert [(o.action, o.day, o.installs_canary) for o in a[key].outcomes] == \
               [(o.action, o.day, o.installs_canary) for o in b[key].outcomes]


def test_the_attack_bench_holds_its_targets_where_counting_heads_does_not(capsys) -> None:  # type: ignore[no-untyped-def]
    """A small bench/rollouts_attack.py (SQLite, one change, 1,000 aimed invented installs): the
    tenure-weighted evidence reverts the useless step down (a drain saving claimed only by the
    invented canary installs), the same attack on a plan that counts each known install as one
    promotes it to everyone; the bench exits 0 (its targets met). (The bad step up no longer makes
    this contrast: it is reverted at the first stage under either weighting.)"""
    mod = _load("bench_rollouts_attack", BENCH.with_name("rollouts_attack.py"))
    assert mod.main(["--backends", "sqlite", "--counts", "1000", "--cases", "useless step down"]) == 0
    table = [line for line in capsys.readouterr().out.splitlines() if line.startswith("| sqlite")]
    got = {line.split(" | ")[3]: line.split(" | ")[5] for line in table}  # attack -> promoted
    assert got == {"none": "no", "aimed": "no", "blind": "no", "aimed, by heads": "yes"}, table


@pytest.mark.parametrize("backend", ["sqlite", "postgresql"])
def test_the_attack_bench_promotes_a_good_step_up_that_a_few_aimed_installs_attack(  # type: ignore[no-untyped-def]
        capsys, backend: str) -> None:
    """The bench's own finding: its honest fleet reverted a good step up at the 50 % stage (joiners
    with one session against the control's week, judged by a majority of each install's sessions).
    Now the honest fleet promotes it, and 10 aimed invented installs do not revert it. On
    PostgreSQL too: the bench's history of several days once went to `store.insert` as one batch,
    which takes one `received_at` (as ingest posts it), and the bench stopped there."""
    mod = _load(f"bench_rollouts_attack_up_{backend}", BENCH.with_name("rollouts_attack.py"))
    assert mod.main(["--backends", backend, "--counts", "10", "--cases", "good step up"]) == 0
    table = [line for line in capsys.readouterr().out.splitlines() if line.startswith(f"| {backend}")]
    got = {line.split(" | ")[3]: line.split(" | ")[4] for line in table}  # attack -> outcome
    assert got["none"] == "promoted" and got["aimed"] == "promoted" and got["blind"] == "promoted", table


def test_aa_on_gpus_that_hold_their_tier_in_part_of_their_sessions(bench) -> None:  # type: ignore[no-untyped-def]
    """The A/A premise that exercises the primary test: the right tier held in 60-90 % of sessions
    (not 100 %, where the test cannot revert); each test's error rates are counted apart and stay
    small; the primary test's power grows with the effect; same seed, same outcomes."""
    cases = bench.build_cases(bench.IMPERFECT_GPUS, seeds=1, minutes=10.0, levels=bench.CLIMATE_C, seed=0,
                              log=lambda *_: None)
    assert [c.gpu for c in cases] == list(bench.IMPERFECT_GPUS)
    for c in cases:
        assert 0.6 <= c.pools[c.right].held <= 0.9, (c.gpu, c.pools[c.right].held)
    plan = RolloutPlan()
    res = bench.run(cases, (400, 1500), 16, plan, 1, ("aa_up", "aa_down"), bench.CLIMATE_JITTER)
    rows = bench.per_test(res)
    by = {(key, name): (k, n, judged) for key, name, k, n, judged in rows}
    assert by[("aa_up", "held_tier_share")][2] and by[("aa_down", "held_tier_share")][2]  # exercised
    assert not by[("aa_up", "slow_session_share")][2]  # the simulated clients report no first minute apart
    for (key, name), (k, n, _) in by.items():
        assert n == 16 and k <= 2, (key, name, k)  # 16 rollouts: 2 crossings of one test would be far out
    # a rollout's false revert is a crossing of some test at some look
    for o in res["aa_up"].outcomes:
        if o.action == "revert" and "inconclusive" not in o.decision.reason:
            assert o.harmed
    lines = bench.imperfect_report(res, plan)
    assert any(ln.startswith("A/A step up") and "Wilson 95 % CI" in ln for ln in lines)
    assert sum("held_tier_share" in ln for ln in lines) == 2
    power = bench.held_sweep(cases, (1500,), 8, plan, 2, (0.0, 0.2), bench.CLIMATE_JITTER)
    assert power[0.0].rate("revert") <= 0.25 and power[0.2].rate("revert") >= 0.85
    again = bench.held_sweep(cases, (1500,), 8, plan, 2, (0.2,), bench.CLIMATE_JITTER)
    assert [(o.action, o.day) for o in again[0.2].outcomes] == [(o.action, o.day) for o in power[0.2].outcomes]
