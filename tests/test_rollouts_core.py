"""The pure core of staged rollouts: arm assignment, sequential boundaries, the two-sample
statistics, per-install evidence and the decisions (no HTTP, no database)."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest
from pydantic import ValidationError
from scipy.stats import norm, ttest_ind
from scipy.stats import t as student_t

from contracts.frame_histogram import BUCKETS, FRAME_TIME_EDGES_MS
from service.rollouts import assign
from service.rollouts.evaluate import evaluate, information
from service.rollouts.evidence import ArmSample, InstallEvidence, session_outcome
from service.rollouts.plan import RolloutPlan
from service.rollouts.sequential import boundaries, spent
from service.rollouts.stats import proportions, trimmed

TIERS = ("very-low", "low", "medium", "high", "ultra")


# -- arms ---------------------------------------------------------------------------------------
def test_an_install_keeps_its_arm_and_the_share_is_the_configured_one() -> None:
    ids = [f"install-{i}" for i in range(20000)]
    first = [assign.arm(i, "adreno-530", 7, 0.10) for i in ids]
    assert first == [assign.arm(i, "adreno-530", 7, 0.10) for i in ids]  # every game start
    share = first.count("canary") / len(ids)
    assert abs(share - 0.10) < 4 * math.sqrt(0.1 * 0.9 / len(ids))


def test_ramping_only_adds_canaries_and_each_rollout_draws_its_own() -> None:
    ids = [f"i{i}" for i in range(20000)]
    at10 = {i for i in ids if assign.arm(i, "mali-g52mp1", 1, 0.10) == "canary"}
    at50 = {i for i in ids if assign.arm(i, "mali-g52mp1", 1, 0.50) == "canary"}
    assert at10 <= at50 and abs(len(at50) / len(ids) - 0.5) < 0.02
    other = {i for i in ids if assign.arm(i, "mali-g52mp1", 2, 0.10) == "canary"}
    # independent draws overlap on about 10 % x 10 % of installs, not on the whole canary
    assert len(at10 & other) / len(ids) < 0.02
    other_gpu = {i for i in ids if assign.arm(i, "adreno-530", 1, 0.10) == "canary"}
    assert len(at10 & other_gpu) / len(ids) < 0.02


def test_no_install_id_is_control_and_control_evidence_is_never_canary_before_100() -> None:
    assert assign.arm(None, "adreno-530", 1, 0.5) == "control"
    assert assign.arm("", "adreno-530", 1, 0.5) == "control"
    assert assign.arm("x", "adreno-530", 1, 1.0) == "canary"
    for i in range(3000):
        iid = f"i{i}"
        ev = assign.evidence_arm(iid, "g", 3, 0.10, 0.5)
        if ev == "control":
            assert assign.arm(iid, "g", 3, 0.50) == "control"
        if ev == "canary":
            assert assign.arm(iid, "g", 3, 0.10) == "canary"


# -- sequential boundaries ----------------------------------------------------------------------
def test_obrien_fleming_spending_matches_the_published_boundaries() -> None:
    """Lan-DeMets O'Brien-Fleming-type spending, 4 equally spaced looks, one-sided 0.025: 4.333,
    2.963, 2.359, 2.014 (Jennison & Turnbull 2000, table 7.6; gsDesign's sfLDOF gives the same)."""
    b = boundaries([0.25, 0.5, 0.75, 1.0], 0.025, "obrien-fleming")
    assert b == pytest.approx([4.333, 2.963, 2.359, 2.014], abs=2e-3)
    assert boundaries([1.0], 0.025) == pytest.approx([1.95996], abs=1e-4)  # a fixed horizon


def test_boundaries_hold_the_error_rate_at_irregular_looks() -> None:
    """Monte Carlo of Brownian paths observed at uneven fractions: the crossing rate is alpha
    within 4 standard errors, for both spending functions, and a deadline spends the rest."""
    rng = np.random.default_rng(11)
    ts = np.array([0.13, 0.4, 0.45, 0.9])
    n = 400_000
    w = (rng.standard_normal((n, len(ts))) * np.sqrt(np.diff(np.r_[0.0, ts]))).cumsum(axis=1)
    z = w / np.sqrt(ts)
    tol = 4 * math.sqrt(0.05 * 0.95 / n)
    for kind in ("obrien-fleming", "pocock"):
        b = np.array(boundaries(ts, 0.05, kind))  # type: ignore[arg-type]
        assert abs((z >= b).any(axis=1).mean() - spent(0.9, 0.05, kind)) < tol  # type: ignore[arg-type]
        b = np.array(boundaries(ts, 0.05, kind, final=True))  # type: ignore[arg-type]
        assert abs((z >= b).any(axis=1).mean() - 0.05) < tol
    assert math.isinf(boundaries([0.001, 1.0], 0.05)[0])  # O'Brien-Fleming spends ~nothing that early


def test_boundaries_refuse_non_increasing_fractions() -> None:
    with pytest.raises(ValueError, match="increase"):
        boundaries([0.5, 0.5], 0.05)
    with pytest.raises(ValueError, match="increase"):
        boundaries([0.5, 1.2], 0.05)


# -- statistics ---------------------------------------------------------------------------------
def test_two_proportions() -> None:
    d = proportions(90, 100, 60, 100)
    assert d.effect == pytest.approx(-0.30)
    pooled = 0.75
    assert d.se_null == pytest.approx(math.sqrt(pooled * (1 - pooled) * 0.02))
    assert d.z(null_se=True) == pytest.approx(-0.30 / d.se_null)
    same = proportions(50, 50, 20, 20)  # both at 100 %: no spread, no difference, no test
    assert same.z(null_se=True) == 0.0 and same.se > 0.0  # Agresti-Caffo keeps an interval


def test_yuen_matches_scipy_and_shrugs_off_outliers() -> None:
    rng = np.random.default_rng(3)
    x, y = rng.normal(20, 3, 60), rng.normal(22, 3, 80)
    d = trimmed(x, y)
    ref = ttest_ind(y, x, trim=0.2, equal_var=False)
    assert d.effect / d.se == pytest.approx(ref.statistic, rel=1e-9)
    assert d.df == pytest.approx(ref.df, rel=1e-9)
    # on the normal scale: the same one-sided tail as Yuen's t
    assert norm.sf(d.z()) == pytest.approx(ref.pvalue / 2, rel=1e-6)
    # the interval's multiple of se: Student t's quantile of the normal tail (scipy.stats as oracle)
    assert d.t_quantile(1.96) == pytest.approx(student_t.isf(norm.sf(1.96), d.df), rel=1e-9)
    assert trimmed(y, x).z() == pytest.approx(-d.z(), rel=1e-9)  # the other tail, as precise
    y_bad = y.copy()
    y_bad[:5] = 1e6  # five absurd installs (a fabricated drain) out of 80
    assert abs(trimmed(x, y_bad).effect - d.effect) < 1.0
    assert abs(float(np.mean(y_bad)) - float(np.mean(y))) > 1e4  # where a mean would have gone
    with pytest.raises(ValueError, match="fewer than 2"):
        trimmed(np.array([1.0]), y)


# -- evidence -----------------------------------------------------------------------------------
def _counts(ms: float, n: int) -> list[int]:
    c = [0] * BUCKETS
    c[max(i for i, e in enumerate(FRAME_TIME_EDGES_MS) if e <= ms)] = n
    return c


def test_a_session_that_left_its_tier_did_not_hold_it() -> None:
    """The dashboard's two names, one meaning each: on target is the frame rate alone; a session
    whose client stepped below the tier served is on target but did not hold the tier."""
    ok = session_outcome(30.2, 30, "high", "high", TIERS, _counts(33.0, 1000), 20.0)
    left = session_outcome(30.2, 30, "high", "medium", TIERS, _counts(33.0, 1000), 20.0)
    slow = session_outcome(24.0, 30, "high", "high", TIERS, _counts(40.0, 1000), 20.0)
    assert ok.on_target and ok.held_tier and left.on_target and not left.held_tier
    assert not slow.on_target and slow.held_tier
    assert ok.slow_frames == 0 and slow.slow_frames == 1000
    with pytest.raises(ValueError, match="buckets"):
        session_outcome(30, 30, "high", None, TIERS, [1, 2, 3], None)


def test_an_install_is_one_unit_however_much_it_plays() -> None:
    good = session_outcome(30.2, 30, "high", "high", TIERS, _counts(33.0, 1000), 20.0)
    bad = session_outcome(20.0, 30, "high", "high", TIERS, _counts(50.0, 1000), 90.0)
    inst = InstallEvidence()
    for _ in range(3):
        inst = inst.add(good, max_sessions=4)
    for _ in range(10):
        inst = inst.add(bad, max_sessions=4)  # only one more counts
    assert inst.sessions == 4 and inst.on_target and inst.drain == 20.0
    heavy = InstallEvidence()
    for _ in range(16):
        heavy = heavy.add(bad, max_sessions=16)
    light = [InstallEvidence().add(good, 16) for _ in range(9)]
    arm = ArmSample.of([*light, heavy])
    assert arm.n == 10 and arm.on_target.sum() == 9
    p90 = arm.p90_ms()
    assert p90 is not None and p90 <= 34.0  # nine installs at 33-34 ms outweigh one heavy player at 50 ms


def _playing(rng: np.random.Generator, sessions: list[int], p_held: float) -> list[InstallEvidence]:
    """Installs of the given session counts, each session holding its tier with `p_held` (a miss
    leaves it a tier lower: on target by then, as a governor's step down makes it)."""
    held = session_outcome(30.2, 30, "high", "high", TIERS, _counts(33.0, 1000), 20.0)
    left = session_outcome(27.0, 30, "high", "medium", TIERS, _counts(37.0, 1000), 20.0)
    out = []
    for n in sessions:
        e = InstallEvidence()
        for _ in range(n):
            e = e.add(held if rng.random() < p_held else left, 16)
        out.append(e)
    return out


def test_installs_joining_at_a_later_stage_are_judged_like_the_controls_week_of_sessions() -> None:
    """Stage 2 of a harmless step up (bench/rollouts_attack.py's finding): the control's installs
    have played a week, most of the canary's joined at 50 % with one session each, every session
    holding its tier with the same 95 %. A majority vote per install makes the joiners 5 % worse
    (one session: 95 %; sixteen: nearly 100 %) and reverted it in most runs; each install's share
    of sessions has the same mean whatever it played."""
    plan = RolloutPlan()
    reverts = {"share": 0, "majority": 0}
    runs = 40
    for seed in range(runs):
        rng = np.random.default_rng([21, seed])
        control = _playing(rng, [12] * 160, 0.95)
        canary = _playing(rng, [8] * 28 + [1] * 80, 0.95)
        fair = ArmSample.of(control), ArmSample.of(canary)
        vote = [ArmSample(np.array([e.on_target for e in a], float), x.slow_share, x.drain, x.histogram,
                          np.array([e.held_tier for e in a], float))
                for a, x in zip((control, canary), fair, strict=True)]
        for key, (c, k) in (("share", fair), ("majority", vote)):
            d = evaluate(plan, "up", 0.5, c, k, [0.24], days=8.0, stage_days=1.0)
            reverts[key] += d.action == "revert"
    assert reverts["share"] <= 0.1 * runs, reverts  # the plan's own error rate, about alpha
    assert reverts["majority"] >= 0.3 * runs, reverts  # what the bench found (19 of these 40)


# -- decisions ----------------------------------------------------------------------------------
def _arm(rng: np.random.Generator, n: int, on: float = 0.9, slow: float = 0.004,
         drain: float = 20.0) -> ArmSample:
    return ArmSample(rng.random(n) < on, np.clip(rng.normal(slow, 0.002, n), 0, 1),
                     rng.normal(drain, 2.0, n), np.ones(BUCKETS))


def test_a_harmful_change_is_reverted_at_the_first_look_with_its_statistics() -> None:
    rng = np.random.default_rng(1)
    plan = RolloutPlan()
    d = evaluate(plan, "up", 0.1, _arm(rng, 150), _arm(rng, 60, on=0.2), [], days=2)
    assert d.action == "revert" and d.share_to == 0.0 and d.look is not None and d.look.index == 1
    m = {x.name: x for x in d.metrics}["on_target_share"]
    assert m.harmful and m.z_harm >= m.boundary_harm > 2.0
    assert m.effect < -0.5 and m.ci_low is not None and m.ci_high is not None and m.ci_high < 0
    assert m.p_harm < 1e-6 and "on_target_share" in d.reason
    json.dumps(d.to_json())  # the history and the dashboard store it as is


def test_the_on_target_interval_stays_within_what_a_difference_of_shares_can_be() -> None:
    """Control nearly all on target, canary none (the demo's tier two steps too high): the normal
    interval of the difference reached below -1; it is clamped to [-p_control, 1 - p_control]."""
    rng = np.random.default_rng(3)
    control, canary = _arm(rng, 32, on=1.0), _arm(rng, 14, on=0.0)
    control.on_target[0] = False  # 31/32 on target, as in the demo
    d = evaluate(RolloutPlan(horizon_installs=24, min_installs_per_arm=4, looks=(0.5, 1.0)), "up", 0.2,
                 control, canary, [], days=2)
    m = {x.name: x for x in d.metrics}["on_target_share"]
    assert m.control == pytest.approx(31 / 32) and m.canary == 0.0 and d.action == "revert"
    assert m.ci_low == pytest.approx(-31 / 32) and m.ci_high is not None and -31 / 32 < m.ci_high < 0
    # and on the other side: a canary all on target against a control at 0.1
    up = evaluate(RolloutPlan(horizon_installs=24, min_installs_per_arm=4, looks=(0.5, 1.0)), "up", 0.2,
                  _arm(rng, 30, on=0.0), _arm(rng, 14, on=1.0), [], days=2)
    mu = {x.name: x for x in up.metrics}["on_target_share"]
    assert mu.control == 0.0 and mu.ci_high == pytest.approx(1.0) and 0 < mu.ci_low < 1  # type: ignore[operator]


def test_a_drain_guardrail_vetoes_a_change_that_holds_its_frame_rate() -> None:
    rng = np.random.default_rng(2)
    d = evaluate(RolloutPlan(), "up", 0.1, _arm(rng, 300), _arm(rng, 120, drain=30.0), [], days=3)
    assert d.action == "revert"
    harmed = [m.name for m in d.metrics if m.harmful]
    assert harmed == ["drain_pct_per_h"]


def test_a_harmless_step_up_waits_for_the_end_of_each_stage_then_ramps() -> None:
    rng = np.random.default_rng(4)
    plan = RolloutPlan(horizon_installs=400, spending="obrien-fleming")
    c, k = _arm(rng, 250), _arm(rng, 70)
    t = information(c.n, k.n, plan.horizon_installs)
    d = evaluate(plan, "up", 0.1, c, k, [], days=2)
    assert d.look is not None and d.look.info_fraction == pytest.approx(t)
    assert d.action == "collect"  # O'Brien-Fleming: an early promotion needs overwhelming evidence
    d2 = evaluate(plan, "up", 0.1, c, k, [t], days=2.5)
    assert d2.action == "collect" and d2.look is None  # no new planned fraction passed
    # the horizon's information at the first stage ends that stage only: the ramp is not skipped
    d3 = evaluate(plan, "up", 0.1, _arm(rng, 1500), _arm(rng, 600), [t], days=9)
    assert d3.action == "promote" and d3.share_to == 0.5 and d3.look is not None
    assert not d3.look.final and d3.look.info_fraction == plan.stage_end(1) == 0.5
    looks = [t, 0.5]
    d4 = evaluate(plan, "up", 0.5, _arm(rng, 1500), _arm(rng, 1500), looks, days=9.5, stage_days=0.5)
    assert d4.action == "collect" and d4.look is not None and d4.look.info_fraction == 0.75  # a watch
    assert "has run 0.50 of its 1 days" in d4.reason
    looks.append(0.75)
    d5 = evaluate(plan, "up", 0.5, _arm(rng, 1500), _arm(rng, 1500), looks, days=10, stage_days=1.0)
    assert d5.action == "promote" and d5.share_to == 1.0 and d5.look is not None and d5.look.final


def test_the_ramp_is_walked_even_when_both_arms_are_full_at_the_first_run() -> None:
    """A popular GPU fills both arms to the cap before the first look (the audit's case): the
    default plan still takes the canary to 50 % first, and to everyone only from there."""
    rng = np.random.default_rng(12)
    plan = RolloutPlan()
    c, k = _arm(rng, plan.evidence_cap, on=0.95), _arm(rng, plan.evidence_cap, on=0.95)
    d = evaluate(plan, "up", 0.1, c, k, [], days=1.0)
    assert d.action == "promote" and (d.share_from, d.share_to) == (0.1, 0.5)
    assert d.look is not None and not d.look.final and d.look.stage == 1
    d = evaluate(plan, "up", 0.5, c, k, [d.look.info_fraction], days=2.0, stage_days=1.0)
    assert d.action == "promote" and d.share_to == 1.0 and d.look is not None and d.look.final
    assert d.look.stage == 2


def test_no_stage_is_promoted_before_its_min_days_but_harm_is_reverted_at_once() -> None:
    rng = np.random.default_rng(13)
    plan = RolloutPlan(horizon_installs=20000)
    good = evaluate(plan, "up", 0.1, _arm(rng, 20000, on=0.95), _arm(rng, 6000, on=0.95), [], days=0.1)
    assert good.action == "collect" and good.look is not None  # a look: it watches, it cannot ramp
    assert all(m.promotes for m in good.metrics) and "0.10 of its 1 days" in good.reason
    bad = evaluate(RolloutPlan(), "up", 0.1, _arm(rng, 300), _arm(rng, 120, on=0.2), [], days=0.01)
    assert bad.action == "revert"
    later = evaluate(plan, "up", 0.1, _arm(rng, 20000, on=0.95), _arm(rng, 6000, on=0.95), [], days=1.0)
    assert later.action == "promote" and later.share_to == 0.5
    with pytest.raises(ValidationError, match="min_days"):
        RolloutPlan(min_days=8.0)  # two stages of 8 days do not fit in 14
    assert RolloutPlan(min_days=0.0, max_days=1.0).min_days == 0.0


def test_a_guardrail_without_evidence_holds_the_stage_and_sinks_it_at_the_deadline() -> None:
    """No drain figures (charging or short sessions), or too few (19 canary installs report a
    canary draining +40 %/h): the stage does not end on the other metrics; at the deadline the
    change is reverted, its decision saying the drain had no evidence."""
    rng = np.random.default_rng(14)
    plan = RolloutPlan()
    c, k = _arm(rng, 200, on=0.95), _arm(rng, 200, on=0.95)
    none = ArmSample(k.on_target, k.slow_share, np.full(k.n, np.nan), k.histogram)
    few = ArmSample(k.on_target, k.slow_share, np.where(np.arange(k.n) < 19, 60.0, np.nan), k.histogram)
    for canary in (none, few):
        d = evaluate(plan, "up", 0.1, c, canary, [], days=3.0)
        assert d.action == "collect" and d.missing == ("drain_pct_per_h",)
        assert [m.name for m in d.metrics] == ["held_tier_share", "on_target_share", "slow_frame_share"]
        assert "drain: no evidence" in d.reason
        end = evaluate(plan, "up", 0.1, c, canary, [0.25], days=plan.max_days)
        assert end.action == "revert" and end.look is not None and end.look.final
        assert "drain: no evidence" in end.reason and "cannot let it through" in end.reason
    with_drain = evaluate(plan, "up", 0.1, c, k, [0.25], days=3.0)
    assert with_drain.action == "promote" and with_drain.missing == ()


def test_each_decision_quotes_the_statistic_behind_it() -> None:
    rng = np.random.default_rng(15)
    plan = RolloutPlan()
    bad = evaluate(plan, "up", 0.1, _arm(rng, 300), _arm(rng, 120, drain=30.0), [], days=3)
    assert bad.action == "revert"
    drain = {m.name: m for m in bad.metrics}["drain_pct_per_h"]
    assert f"harm z {drain.z_harm:+.2f} vs {drain.boundary_harm:.2f}" in bad.reason
    assert "promote z" not in bad.reason
    down = evaluate(plan, "down", 0.1, _arm(rng, 200, on=0.4), _arm(rng, 80, on=0.95), [], days=2)
    on = {m.name: m for m in down.metrics}["on_target_share"]
    assert down.action == "promote" and on.promotes
    assert f"promote z {on.z_promote:+.2f} vs {on.boundary_promote:.2f}, p {on.p_promote:.3g}" in down.reason
    assert "harm z" not in down.reason and on.p_promote < 1e-6
    assert on.p_promote == pytest.approx(norm.sf(on.z_promote))
    # a stage that ends with no harm shown records every metric's both tests in its reason
    end = evaluate(plan, "up", 0.5, _arm(rng, 300, on=0.95), _arm(rng, 300, on=0.95), [0.5], days=3)
    assert end.action == "promote" and end.share_to == 1.0 and "no harm shown" in end.reason
    for m in end.metrics:
        assert m.summary("both") in end.reason and "harm z" in m.summary("both")
    js = end.to_json()
    assert all("p_promote" in m for m in js["metrics"]) and json.dumps(js)


def test_overwhelming_evidence_of_no_harm_ramps_to_the_next_stage() -> None:
    rng = np.random.default_rng(5)
    plan = RolloutPlan(horizon_installs=20000)
    d = evaluate(plan, "up", 0.1, _arm(rng, 20000, on=0.95), _arm(rng, 6000, on=0.95), [], days=4)
    assert d.action == "promote" and d.share_to == 0.5 and d.look is not None and not d.look.final
    assert all(m.promotes for m in d.metrics)


def test_a_step_down_must_show_an_improvement() -> None:
    rng = np.random.default_rng(6)
    plan = RolloutPlan()
    better = evaluate(plan, "down", 0.1, _arm(rng, 200, on=0.4), _arm(rng, 80, on=0.95), [], days=2)
    assert better.action == "promote" and better.share_to == 0.5
    assert "on_target_share" in better.reason
    same = evaluate(plan, "down", 0.5, _arm(rng, 400), _arm(rng, 200), [0.5], days=15, stage_days=5)
    assert same.action == "revert" and same.look is not None and same.look.final
    assert "no improvement" in same.reason
    # fewer slow frames are a step down's gain only beyond their tolerance (1 % of frames): the
    # same share, or 0.5 % fewer, promotes nothing; 3 % fewer does, and the reason says so
    slow = {m.name: m for m in same.metrics}["slow_frame_share"]
    assert not slow.promotes and slow.p_promote > 0.5
    fewer = lambda n, s: ArmSample(np.full(n, 0.95), np.clip(rng.normal(s, 0.002, n), 0, 1),  # noqa: E731
                                   rng.normal(20.0, 2.0, n), np.ones(BUCKETS))
    small = evaluate(plan, "down", 0.1, fewer(300, 0.04), fewer(300, 0.035), [], days=2)
    assert small.action != "promote" and {m.name: m for m in small.metrics}["slow_frame_share"].effect < 0
    cut = evaluate(plan, "down", 0.1, fewer(300, 0.04), fewer(300, 0.01), [], days=2)
    assert cut.action == "promote" and "slow_frame_share" in cut.reason and "on_target" not in cut.reason
    # a drain saving counts from `drain_gain_pct_per_h` on: 0.2 %/h, however certain, is not worth a tier
    tight = lambda n, d: ArmSample(np.ones(n, bool), np.full(n, 0.003), rng.normal(d, 0.05, n),  # noqa: E731
                                   np.ones(BUCKETS))
    tiny = evaluate(plan, "down", 0.1, tight(300, 20.0), tight(300, 19.8), [], days=2)
    drain = {m.name: m for m in tiny.metrics}["drain_pct_per_h"]
    assert drain.effect == pytest.approx(-0.2, abs=0.02) and drain.p_promote > 0.5
    assert tiny.action == "revert" and "no improvement" in tiny.reason
    real = evaluate(plan, "down", 0.1, tight(300, 20.0), tight(300, 17.0), [], days=2)
    assert real.action == "promote" and "drain_pct_per_h" in real.reason
    # ... but only a saving the GPU's power model allows: 3 %/h where the model says 1 %/h at most
    # (x 1.5 slack) promotes nothing, and says why
    claim = evaluate(plan, "down", 0.1, tight(300, 20.0), tight(300, 17.0), [], days=2, drain_gain_max=1.0)
    assert claim.action != "promote" and "beyond what the GPU's power model allows" in claim.reason
    assert math.isnan({m.name: m for m in claim.metrics}["drain_pct_per_h"].z_promote)


def test_too_few_installs_collect_then_give_up_at_the_deadline() -> None:
    rng = np.random.default_rng(7)
    plan = RolloutPlan(min_installs_per_arm=30)
    d = evaluate(plan, "up", 0.1, _arm(rng, 200), _arm(rng, 10), [], days=3)
    assert d.action == "collect" and d.look is None and "30 per arm" in d.reason
    d = evaluate(plan, "up", 0.1, _arm(rng, 200), _arm(rng, 10), [], days=14)
    assert d.action == "revert" and "inconclusive" in d.reason


def test_the_plan_refuses_what_it_cannot_honour() -> None:
    with pytest.raises(ValidationError, match=r"end at 1\.0"):
        RolloutPlan(ramp=(0.1, 0.5))
    with pytest.raises(ValidationError, match="horizon"):
        RolloutPlan(looks=(0.5, 0.8))
    with pytest.raises(ValidationError, match="overlap"):
        RolloutPlan(ramp=(0.1, 0.7, 1.0), control_evidence_share=0.5)
    with pytest.raises(ValidationError):
        RolloutPlan(alpha=0.0)
    assert RolloutPlan().next_share(0.1) == 0.5 and RolloutPlan().next_share(0.5) == 1.0


def test_without_drain_figures_the_battery_guardrail_waits() -> None:
    """Charging sessions (or short ones) carry no drain: the decision goes on without that guardrail,
    and a step up is then never promoted before the horizon."""
    rng = np.random.default_rng(8)
    c, k = _arm(rng, 20000, on=0.95), _arm(rng, 6000, on=0.95)
    k = ArmSample(k.on_target, k.slow_share, np.full(k.n, np.nan), k.histogram)
    d = evaluate(RolloutPlan(horizon_installs=20000), "up", 0.1, c, k, [], days=4)
    assert [m.name for m in d.metrics] == ["held_tier_share", "on_target_share", "slow_frame_share"]
    assert d.action == "collect"


# -- the retry back-off (the store's reads on a migrated SQLite file) ----------------------------
def test_each_revert_of_the_same_step_doubles_the_wait_before_it_is_proposed_again(tmp_path) -> None:  # type: ignore[no-untyped-def]
    """The policy proposes a step by its own rule, the rollout judges it by a control group: when
    they disagree the step keeps coming back. Each revert of one (GPU, release, tier) doubles the
    wait; other tiers, releases and aborted rollouts do not count."""
    from datetime import UTC, datetime, timedelta

    from service.db import make_engine, session_factory, upgrade
    from service.rollouts.lifecycle import retry_after
    from service.rollouts.tables import Rollout

    url = f"sqlite:///{tmp_path}/r.sqlite3"
    upgrade(url)
    factory = session_factory(make_engine(url))
    t0 = datetime(2025, 3, 1, tzinfo=UTC)
    week = 7 * 86400.0

    def ended(s, i: int, status: str = "reverted", tier: str = "low", release: str = "1.0") -> None:  # type: ignore[no-untyped-def]
        s.add(Rollout(profile_id="adreno-305", app_version=release, direction="down", status=status, share=0.1,
                      control_tier="medium", control_target_fps=30, control_version=1, canary_tier=tier,
                      canary_target_fps=30, canary_version=2 + i, plan={}, looks=[], source="policy",
                      reason="step down", started_at=t0 + timedelta(days=10 * i),
                      ended_at=t0 + timedelta(days=10 * i + 1)))
        s.flush()

    with factory() as s, s.begin():
        assert retry_after(s, "adreno-305", "1.0", "low", week) is None
        ended(s, 0)
        assert retry_after(s, "adreno-305", "1.0", "low", week) == t0 + timedelta(days=1 + 7)
        ended(s, 1)
        ended(s, 2, status="aborted")  # an admin's abort is no evidence against the step
        ended(s, 3, tier="very-low")
        ended(s, 4, release="1.1")
        assert retry_after(s, "adreno-305", "1.0", "low", week) == t0 + timedelta(days=11 + 14)
        ended(s, 5)
        assert retry_after(s, "adreno-305", "1.0", "low", week) == t0 + timedelta(days=51 + 28)
        assert retry_after(s, "adreno-305", "1.0", "very-low", week) == t0 + timedelta(days=31 + 7)


def test_slow_sessions_are_a_guardrail_where_the_clients_report_them() -> None:
    """Android vitals' slow sessions (each install's share of them) veto a change that holds its
    tier and its frame rate on average; a fleet whose clients never carry their first minute apart
    has no value in either arm: the guardrail is left out, said in the reason, not missing."""
    rng = np.random.default_rng(21)

    def arm(n: int, slow_sessions: float | None) -> ArmSample:
        base = _arm(rng, n, on=0.95)
        vit = None if slow_sessions is None else np.clip(rng.normal(slow_sessions, 0.02, n), 0, 1)
        return ArmSample(base.on_target, base.slow_share, base.drain, base.histogram, base.on_target.copy(),
                         vit)

    bad = evaluate(RolloutPlan(), "up", 0.1, arm(300, 0.01), arm(120, 0.3), [], days=3)
    vit = {m.name: m for m in bad.metrics}["slow_session_share"]
    assert bad.action == "revert" and vit.harmful and "slow_session_share" in bad.reason
    assert vit.boundary_harm > {m.name: m for m in bad.metrics}["held_tier_share"].boundary_harm  # alpha/8 < /2
    old = evaluate(RolloutPlan(), "up", 0.1, arm(300, None), arm(120, None), [], days=3)
    assert "slow_session_share" not in [m.name for m in old.metrics] and old.missing == ()
    assert "slow sessions: not reported" in old.reason


def test_an_installs_held_tier_and_slow_sessions_come_from_its_sessions() -> None:
    first = [0] * BUCKETS
    first[max(i for i, e in enumerate(FRAME_TIME_EDGES_MS) if e <= 33.0)] = 1800
    whole = list(first)
    whole[max(i for i, e in enumerate(FRAME_TIME_EDGES_MS) if e <= 45.0)] = 4000  # after the minute: slow
    slow = session_outcome(25.0, 30, "high", "high", TIERS, whole, 20.0, first)
    left = session_outcome(30.2, 30, "high", "medium", TIERS, _counts(33.0, 1000), 20.0)  # no first minute
    assert slow.slow_session is True and left.slow_session is None and not left.held_tier
    inst = InstallEvidence().add(slow, 4).add(left, 4).add(left, 4)
    assert (inst.held_sessions, inst.slow_sessions, inst.judged_sessions) == (1, 1, 1)
    assert not inst.held_tier and inst.slow_session_share == 1.0
    a = ArmSample.of([inst])
    assert a.held_tier is not None and a.slow_session is not None
    assert a.held_tier[0] == pytest.approx(1 / 3) and a.slow_session[0] == 1.0  # its share of sessions


def test_equal_tenure_weights_give_the_unweighted_statistics_exactly() -> None:
    from service.rollouts.stats import kish, weighted_proportions, weighted_trimmed

    rng = np.random.default_rng(11)
    x0, x1 = rng.random(200) < 0.8, rng.random(60) < 0.6
    w0, w1 = np.full(200, 1 / 49), np.full(60, 1 / 49)
    assert weighted_proportions(x0, w0, x1, w1) == proportions(int(x0.sum()), 200, int(x1.sum()), 60)
    y0, y1 = rng.normal(20, 2, 200), rng.normal(21, 2, 60)
    assert weighted_trimmed(y0, y1, 0.2, w0, w1) == trimmed(y0, y1, 0.2)
    assert kish(w0) == 200.0
    # unequal weights: the share is the weighted one, over Kish's effective number
    d = weighted_proportions(np.array([True, False]), np.array([3.0, 1.0]), np.array([True]), np.array([1.0]))
    assert d.control == pytest.approx(0.75) and kish(np.array([3.0, 1.0])) == pytest.approx(1.6)
    # a weighted trimmed mean with integer weights is the trimmed mean of the values repeated
    vals, reps = np.array([1.0, 2.0, 3.0, 10.0, 4.0]), np.array([2, 1, 3, 1, 3])
    wt = weighted_trimmed(vals, vals, 0.2, reps.astype(float), reps.astype(float))
    assert wt.control == pytest.approx(trimmed(np.repeat(vals, reps), np.repeat(vals, reps), 0.2).control)


def _installs(n: int, on: bool, tenure: tuple[int, int]) -> list[tuple[InstallEvidence, float]]:
    from service.rollouts.evidence import tenure_weight

    plan = RolloutPlan()
    w = tenure_weight(*tenure, plan.tenure_days, plan.tenure_sessions)
    hist = [0] * BUCKETS
    hist[10] = 1000
    return [(InstallEvidence(2, 2 if on else 0, 3, 1000, (20.0, 20.0), tuple(hist)), w)] * n


def test_invented_installs_of_one_day_cannot_outvote_installs_of_weeks() -> None:
    """A bad step up: every honest canary install misses. 1,000 installs invented a day before the
    rollout (known to it, so served their arm: the attacker sees which are canary) report on target
    from the canary and misses from the control's evidence. Counted as one each, they promote it;
    weighed by tenure (1 day and 1 session of 7 and 7: 1/49 each) the 300 honest installs decide."""
    plan = RolloutPlan(horizon_installs=100, min_installs_per_arm=10, looks=(1.0,), min_days=0.0)

    def arms(weigh: bool) -> tuple[ArmSample, ArmSample]:
        canary = _installs(30, False, (30, 60)) + _installs(100, True, (1, 1))
        control = _installs(150, True, (30, 60)) + _installs(500, False, (1, 1))
        return tuple(ArmSample.of([e for e, _ in a], [w if weigh else 1.0 for _, w in a])  # type: ignore[return-value]
                     for a in (control, canary))

    naive = evaluate(plan, "up", 0.1, *arms(False), [], days=1.0)
    assert naive.action != "revert"  # the attack, counted by heads
    d = evaluate(plan, "up", 0.1, *arms(True), [], days=1.0)
    assert d.action == "revert" and d.look is not None
    on = {m.name: m for m in d.metrics}["on_target_share"]
    assert on.canary < 0.25 < 0.75 < on.control
    assert d.look.tenure < 0.5  # mostly installs without tenure: the revert doubles no retry wait


def test_a_revert_by_installs_without_tenure_does_not_double_the_retry_wait(tmp_path) -> None:  # type: ignore[no-untyped-def]
    from datetime import UTC, datetime, timedelta

    from service.db import make_engine, session_factory, upgrade
    from service.rollouts.lifecycle import retry_after
    from service.rollouts.tables import Rollout

    url = f"sqlite:///{tmp_path}/t.sqlite3"
    upgrade(url)
    factory = session_factory(make_engine(url))
    t0 = datetime(2025, 3, 1, tzinfo=UTC)
    week = 7 * 86400.0
    with factory() as s, s.begin():
        for i, tenure in enumerate((1.0, 0.05, 0.05, 0.05)):
            s.add(Rollout(profile_id="adreno-305", app_version="*", direction="up", status="reverted",
                          share=0.0, control_tier="medium", control_target_fps=30, control_version=1,
                          canary_tier="high", canary_target_fps=30, canary_version=2 + i,
                          plan=RolloutPlan().model_dump(mode="json"), looks=[], source="policy",
                          reason="step up", started_at=t0 + timedelta(days=10 * i),
                          ended_at=t0 + timedelta(days=10 * i + 1),
                          last={"action": "revert", "look": {"tenure": tenure}}))
        s.flush()
        # four reverts, one decided by installs with tenure: the base wait, not 8x
        assert retry_after(s, "adreno-305", "*", "high", week) == t0 + timedelta(days=31 + 7)
