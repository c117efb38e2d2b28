"""The policy's rules on their own (no server): one vote per install, majorities, thresholds,
hysteresis instead of a ban, battery once in a row, the fallback profile never stepped up."""

from __future__ import annotations

from datetime import UTC, datetime, timedelta

import pytest

from device_profiles.store import DEFAULT_ID
from service import store
from service.config import ServiceSettings
from service.ladder import TierLadder
from service.policy import Evidence, decide
from service.rollups import vote_changes, votes
from service.tables import SettingsChange
from simulator.workload import game_workload

# the backend matters to every test here (conftest.py: both_backends)
pytestmark = pytest.mark.both_backends

CFG = ServiceSettings(policy_min_installs=10)
LADDER = TierLadder.from_workload(game_workload())
NOW = datetime(2025, 6, 1, tzinfo=UTC)


def _cur(tier: str, profile: str = "adreno-640") -> store.Current:
    return store.Current(profile, "*", tier, 30, 5, "policy", False, NOW - timedelta(days=1))


def _change(from_tier: str, to_tier: str, reason: str, days_ago: float) -> SettingsChange:
    return SettingsChange(profile_id="adreno-640", app_version="1.0", version=4, from_tier=from_tier,
                          to_tier=to_tier, target_fps=30, reason=reason, at=NOW - timedelta(days=days_ago))


def test_the_ladder_costs_the_workload_it_is_given() -> None:
    from simulator.workload import with_pixel_work

    heavy = TierLadder.from_workload(with_pixel_work(game_workload(), 4.0))
    assert LADDER.names == heavy.names and LADDER.costs[-1] == heavy.costs[-1] == 1.0
    assert LADDER.costs != heavy.costs  # more pixel work changes the relative costs of the tiers
    assert all(0 < LADDER.up_ratio(i) < 1 for i in range(len(LADDER.names) - 1))


def test_one_install_is_one_vote_whatever_it_posts() -> None:
    # an install with 80 sessions that all missed and one with 1: each is one missed vote
    many = {"sessions": 80, "counted": 80, "missed": 80, "long": 0, "room": 0, "drain_sum": 0.0, "drain_n": 0}
    one = {**many, "sessions": 1, "counted": 1, "missed": 1}
    ballot = ("installs", "missed", "long_installs", "room", "drain_installs", "drain_over", "drain_high")
    assert [votes(many, CFG)[k] for k in ballot] == [votes(one, CFG)[k] for k in ballot]
    assert votes(many, CFG)["installs"] == 1 and votes(many, CFG)["missed"] == 1
    # the median session decides: 2 of 5 missed is not a missed install, 3 of 5 is
    assert votes({**many, "counted": 5, "missed": 2}, CFG)["missed"] == 0
    assert votes({**many, "counted": 5, "missed": 3}, CFG)["missed"] == 1
    # too short to count: no vote at all
    assert votes({**many, "counted": 0, "missed": 0}, CFG)["installs"] == 0


def test_votes_move_as_an_install_changes_its_mind() -> None:
    k = ("adreno-640", "1.0", 5, "i-1")
    before = {"sessions": 1, "counted": 1, "missed": 1, "long": 0, "room": 0, "drain_sum": 0.0, "drain_n": 0}
    added = {**dict.fromkeys(before, 0), "sessions": 2, "counted": 2}  # two good sessions
    after = {c: before[c] + added[c] for c in before}
    d = vote_changes({k: added}, {k: after}, CFG)[k[:3]]
    assert d["installs"] == 0 and d["missed"] == -1  # same install, its vote flipped to "fine"
    gone = vote_changes({}, {k: after}, CFG, sign=-1)[k[:3]]
    assert gone["installs"] == -1 and gone["missed"] == 0


def test_steps_need_distinct_installs() -> None:
    few = Evidence(installs=9, missed=9)
    assert decide(_cur("ultra"), "1.0", few, CFG, LADDER, [], NOW) is None
    enough = Evidence(installs=10, missed=4)
    d = decide(_cur("ultra"), "1.0", enough, CFG, LADDER, [], NOW)
    assert d is not None and d.to_tier == "high" and "40% of 10 installs" in d.reason
    assert decide(_cur("ultra"), "1.0", Evidence(installs=10, missed=3), CFG, LADDER, [], NOW) is None


def test_a_step_up_needs_long_sessions_from_enough_installs() -> None:
    ev = Evidence(installs=10, long_installs=10, room=10, long_sessions=19)
    assert decide(_cur("high"), "1.0", ev, CFG, LADDER, [], NOW) is None  # 2 x 10 long sessions
    ev = Evidence(installs=10, long_installs=10, room=8, long_sessions=20)
    d = decide(_cur("high"), "1.0", ev, CFG, LADDER, [], NOW)
    assert d is not None and d.to_tier == "ultra"
    assert decide(_cur("high"), "1.0", Evidence(**{**ev.__dict__, "room": 7}), CFG, LADDER, [], NOW) is None
    # the median install draining close to the limit blocks it
    hot = Evidence(**{**ev.__dict__, "drain_installs": 10, "drain_high": 5})
    assert decide(_cur("high"), "1.0", hot, CFG, LADDER, [], NOW) is None


def test_a_few_long_sessions_cannot_step_up_a_gpu_whose_installs_play_short_ones() -> None:
    """300 honest installs play 10-minute sessions on target without room (too short to count as
    long); 20 invented installs report 30-minute sessions with room. Every counted install is in
    the step-up share's denominator, and long-session installs must be a minimum share of all."""
    invented = Evidence(installs=320, long_installs=20, room=20, long_sessions=40)
    assert decide(_cur("high"), "1.0", invented, CFG, LADDER, [], NOW) is None
    # long sessions from half of the installs, all with room: short of the 80 % share of all installs
    half = Evidence(installs=40, long_installs=20, room=20, long_sessions=40)
    assert decide(_cur("high"), "1.0", half, CFG, LADDER, [], NOW) is None
    most = Evidence(installs=22, long_installs=20, room=20, long_sessions=40)
    d = decide(_cur("high"), "1.0", most, CFG, LADDER, [], NOW)
    assert d is not None and d.to_tier == "ultra" and "of 22 installs" in d.reason


def test_hysteresis_is_stronger_evidence_for_a_while_not_a_ban() -> None:
    down = [_change("ultra", "high", "step down: 60% of 10 installs missed", days_ago=2)]
    ordinary = Evidence(installs=10, long_installs=10, room=9, long_sessions=20)
    assert decide(_cur("high"), "1.0", ordinary, CFG, LADDER, down, NOW) is None
    strong = Evidence(installs=20, long_installs=20, room=19, long_sessions=40)
    d = decide(_cur("high"), "1.0", strong, CFG, LADDER, down, NOW)
    assert d is not None and d.to_tier == "ultra" and "hysteresis" in d.reason
    # a week on, the ordinary thresholds again
    later = NOW + timedelta(seconds=CFG.policy_hysteresis_s)
    d = decide(_cur("high"), "1.0", ordinary, CFG, LADDER, down, later)
    assert d is not None and d.to_tier == "ultra"


def test_battery_alone_steps_down_once_in_a_row() -> None:
    hot = Evidence(installs=10, drain_installs=10, drain_over=6)
    d = decide(_cur("ultra"), "1.0", hot, CFG, LADDER, [], NOW)
    assert d is not None and d.reason.startswith("step down: median install drain")
    again = decide(_cur("high"), "1.0", hot, CFG, LADDER, [_change("ultra", "high", d.reason, 1)], NOW)
    assert again is None


@pytest.mark.parametrize("profile", [DEFAULT_ID])
def test_the_fallback_profile_never_steps_up(profile: str) -> None:
    room = Evidence(installs=100, long_installs=100, room=100, long_sessions=200)
    assert decide(_cur("very-low", profile), "1.0", room, CFG, LADDER, [], NOW) is None
    miss = Evidence(installs=100, missed=100)
    d = decide(_cur("low", profile), "1.0", miss, CFG, LADDER, [], NOW)
    assert d is not None and d.to_tier == "very-low"  # down, when its players miss, it may


def test_the_policy_reads_a_window_of_the_history_and_what_is_in_force(database_url: str) -> None:
    """The policy read every settings change ever made (1.1 s at 50 k rows). It reads the GPUs'
    changes within the hysteresis window, and the change that made the settings in force however
    old: a battery step 30 days ago still counts as the last step ("once in a row")."""
    from sqlalchemy import text

    from service.db import make_engine, session_factory
    from service.policy import BATTERY_REASON, run_recompute

    from .servers import reset_database, seed_database, set_settings

    seed_database(database_url)
    reset_database(database_url)
    old_v = set_settings(database_url, "adreno-640", "high", 30, reason="step down: old, out of the window")
    v = set_settings(database_url, "adreno-640", "high", 30, reason=f"{BATTERY_REASON} over 50 %/h")
    engine = make_engine(database_url)
    month_ago = datetime.now(UTC) - timedelta(days=30)
    try:
        with engine.begin() as c:
            c.execute(text("UPDATE settings_changes SET at = :at WHERE profile_id = 'adreno-640'"),
                      {"at": month_ago})
            c.execute(text("UPDATE gpu_settings SET changed_at = :at WHERE profile_id = 'adreno-640'"),
                      {"at": month_ago})
            c.execute(text("INSERT INTO version_evidence (profile_id, app_version, settings_version, installs, "
                           "missed, long_installs, room, drain_installs, drain_over, drain_high, sessions, "
                           "long_sessions) VALUES ('adreno-640', '*', :v, 30, 0, 0, 0, 30, 30, 30, 30, 0)"),
                      {"v": v})
        factory = session_factory(engine)
        with factory() as s:
            week = datetime.now(UTC) - timedelta(days=7)
            got = store.changes_of(s, ["adreno-640"], week, [("adreno-640", v)])
            assert [c.version for c in got] == [v]  # the one in force; not the older one out of the window
            assert old_v not in [c.version for c in got]
        cfg = ServiceSettings(database_url=database_url, rollouts=False, policy_min_installs=10,
                              policy_cooldown_s=0)
        out = run_recompute(factory, cfg, LADDER)
        assert out.examined >= 1 and [c for c in out.changed if c.profile == "adreno-640"] == []
        with engine.begin() as c:  # the same evidence after a step that was not the battery's
            c.execute(text("UPDATE settings_changes SET reason = 'seed' WHERE profile_id = 'adreno-640' "
                           "AND version = :v"), {"v": v})
        out = run_recompute(factory, cfg, LADDER)
        assert [(c.profile, c.to_tier) for c in out.changed] == [("adreno-640", "medium")]
    finally:
        engine.dispose()
