"""Retention and scale-out: daily partitions on PostgreSQL (made ahead, dropped whole), the same
retention by deletes on SQLite, rollups kept; one policy run at a time across workers."""

from __future__ import annotations

import json
import subprocess
import threading
from collections.abc import Iterator
from datetime import UTC, datetime, timedelta

import httpx
import pytest
from sqlalchemy import create_engine, func, select, text

from service.tables import RollupDaily, SessionKey, SessionReport, SettingsChange

from .servers import (
    ADMIN_TOKEN,
    API_KEY,
    FIDELITY,
    HTTP,
    Server,
    base_env,
    reset_database,
    seed_database,
    served,
    session_report,
    set_settings,
)
from .test_service_rollups import ingest_at

# the backend matters to every test here (conftest.py: both_backends)
pytestmark = pytest.mark.both_backends


def _count(url: str, table: type, day_before: datetime | None = None) -> int:
    engine = create_engine(url)
    q = select(func.count()).select_from(table)
    if day_before is not None and table is SessionReport:
        q = q.where(SessionReport.received_at < day_before)
    with engine.connect() as c:
        n = int(c.execute(q).scalar_one())
    engine.dispose()
    return n


def _evidence_installs(url: str) -> int:
    engine = create_engine(url)
    with engine.connect() as c:
        n = int(c.execute(text("SELECT coalesce(sum(installs), 0) FROM version_evidence")).scalar_one())
    engine.dispose()
    return n


def test_raw_reports_past_the_retention_go_and_rollups_stay(database_url: str) -> None:
    seed_database(database_url)
    reset_database(database_url)
    pg = database_url.startswith("postgresql")
    # a server start makes the partitions ahead (PostgreSQL); one is enough to see it
    srv = Server(database_url, base_env())
    srv.start()
    try:
        sv = served(srv.url)
        assert HTTP.post(f"{srv.url}/v1/analytics/sessions", headers={"X-Api-Key": API_KEY},
                          json={"sessions": [session_report(f"new-{i}", sv, install_id=f"n-{i}")
                                             for i in range(4)]}).json()["accepted"] == 4
    finally:
        srv.stop()
    today = datetime.now(UTC).date()
    if pg:
        from service import store
        from service.db import make_engine

        engine = make_engine(database_url)
        with engine.connect() as c:
            days = store.partition_days(c)
        engine.dispose()
        assert {today + timedelta(days=i) for i in range(7)} <= set(days)
    old = datetime.now(UTC) - timedelta(days=40)
    assert ingest_at(database_url, [session_report(f"old-{i}", sv, install_id=f"o-{i}") for i in range(6)],
                     old) == 6
    assert _count(database_url, SessionReport) == 10 and _evidence_installs(database_url) == 10
    rollup_rows = _count(database_url, RollupDaily)

    r = subprocess.run([FIDELITY, "db", "maintain", "--database-url", database_url, "--json"],
                       capture_output=True, text=True, timeout=120, env=None)
    assert r.returncode == 0, r.stderr
    out = json.loads(r.stdout)
    if pg:  # dropped a partition at a time: the old day's, none of the recent ones
        assert old.date().isoformat() in out["dropped_partitions"] and out["deleted_rows"] == 0
        assert all(d < (today - timedelta(days=30)).isoformat() for d in out["dropped_partitions"])
    else:
        assert out["deleted_rows"] == 6 and out["dropped_partitions"] == []
    assert _count(database_url, SessionReport) == 4  # the recent reports stay
    assert _count(database_url, SessionKey) == 4  # and only their idempotency keys
    assert _count(database_url, RollupDaily) == rollup_rows  # rollups are kept
    assert out["expired_installs"] == 6 and _evidence_installs(database_url) == 4  # votes withdrawn


@pytest.fixture(scope="module")
def two_workers(database_url: str) -> Iterator[Server]:
    seed_database(database_url)
    srv = Server(database_url, base_env(), workers=2)
    srv.start()
    try:
        yield srv
    finally:
        srv.stop()


def _recompute(url: str, barrier: threading.Barrier, results: list[httpx.Response]) -> None:
    with httpx.Client(timeout=60) as c:
        barrier.wait()
        results.append(c.post(f"{url}/v1/admin/recompute", headers={"Authorization": f"Bearer {ADMIN_TOKEN}"}))


def test_one_recompute_at_a_time_across_workers(two_workers: Server) -> None:
    url = two_workers.url
    for attempt in range(3):  # the race needs overlapping calls: a few rounds of 8 at once
        reset_database(two_workers.database_url)
        set_settings(two_workers.database_url, "adreno-530", "ultra", 30)
        sv = served(url)
        misses = [session_report(f"m-{i}", sv, install_id=f"p-{i}", avg_fps=20.0) for i in range(6)]
        assert HTTP.post(f"{url}/v1/analytics/sessions", headers={"X-Api-Key": API_KEY},
                          json={"sessions": misses}).status_code == 200
        results: list[httpx.Response] = []
        barrier = threading.Barrier(8)
        threads = [threading.Thread(target=_recompute, args=(url, barrier, results)) for _ in range(8)]
        for t in threads:
            t.start()
        for t in threads:
            t.join(90)
        assert [r.status_code for r in results] == [200] * 8, [r.text[:200] for r in results]
        steps = [c for r in results for c in r.json()["changed"] if c["profile"] == "adreno-530"]
        assert len(steps) == 1, (attempt, steps)
        engine = create_engine(two_workers.database_url)
        with engine.connect() as c:
            policy_rows = c.execute(select(func.count()).select_from(SettingsChange).where(
                SettingsChange.profile_id == "adreno-530",
                SettingsChange.reason.like("step down%"))).scalar_one()
        engine.dispose()
        assert policy_rows == 1


# -- maintenance in short steps ------------------------------------------------------------------

def _probe_engine(url: str):  # type: ignore[no-untyped-def]
    """An engine whose statements give up after 2 s waiting for a lock (instead of hanging)."""
    if url.startswith("postgresql"):
        return create_engine(url, connect_args={"options": "-c lock_timeout=2000"})
    return create_engine(url, connect_args={"timeout": 2})


def _probe_ingest(engine, n: int) -> None:  # type: ignore[no-untyped-def]
    """What an ingest writes (a raw report today, its key, an install's evidence), committed."""
    from sqlalchemy import insert

    from service.tables import InstallVote

    now = datetime.now(UTC)
    with engine.begin() as c:
        c.execute(insert(SessionReport.__table__).values(
            install_id=f"probe-{n}", session_id="s", received_at=now, profile_id="adreno-530", gpu="g",
            device_model="d", os="", app_version="", tier="high", settings_version=1, target_fps=30,
            duration_s=900.0, avg_fps=30.0, frames=27000, frame_counts=[27000], battery_start_pct=None,
            battery_end_pct=None, charging=False, on_target=True, thermal=[]))
        c.execute(insert(SessionKey.__table__).values(install_id=f"probe-{n}", session_id="s",
                                                      content_hash="x", day=now.date()))
        c.execute(insert(InstallVote.__table__).values(
            profile_id="adreno-530", app_version="", settings_version=1, install_id=f"probe-{n}", sessions=1,
            counted=0, missed=0, long=0, room=0, drain_sum=0.0, drain_n=0, last_day=now.date()))  # no vote


def _drained(sv: dict, i: int, drain_pct_per_h: float, **over: object) -> dict:
    duration = float(over.get("duration_s", 900.0))  # type: ignore[arg-type]
    return session_report(f"d-{i}", sv, battery_start_pct=90.0,
                          battery_end_pct=90.0 - drain_pct_per_h * duration / 3600.0, **over)


def _votes_of_installs(url: str) -> dict[tuple, dict[str, int]]:
    """version_evidence as `service.rollups.votes` (Python) makes it from install_evidence."""
    from collections import defaultdict

    from service.config import ServiceSettings
    from service.rollups import votes
    from service.store.rollups import INSTALL_SUMS, VOTES

    cfg = ServiceSettings()
    out: dict[tuple, dict[str, int]] = defaultdict(lambda: dict.fromkeys(VOTES, 0))
    engine = create_engine(url)
    with engine.connect() as c:
        for r in c.execute(text(f"SELECT profile_id, app_version, settings_version, {', '.join(INSTALL_SUMS)} "
                                "FROM install_evidence")):
            v = votes(dict(zip(INSTALL_SUMS, r[3:], strict=True)), cfg)
            for k in VOTES:
                out[tuple(r[:3])][k] += v[k]
    engine.dispose()
    return {k: v for k, v in out.items() if any(v.values())}


def _version_evidence(url: str) -> dict[tuple, dict[str, int]]:
    from service.store.rollups import VOTES

    engine = create_engine(url)
    with engine.connect() as c:
        rows = c.execute(text(f"SELECT profile_id, app_version, settings_version, {', '.join(VOTES)} "
                              "FROM version_evidence")).all()
    engine.dispose()
    return {tuple(r[:3]): dict(zip(VOTES, r[3:], strict=True)) for r in rows if any(r[3:])}


def test_maintenance_commits_in_short_steps_and_ingest_goes_on(database_url: str) -> None:
    """Retention ran as one transaction: on PostgreSQL `DROP TABLE` of a partition held the parent
    until commit, and ingest waited for all of it (40 s at 100 k expired installs). Now each step
    commits before the next: between any two, what ingest writes goes through at once (a 2 s lock
    timeout), and each step touches at most `maintenance_batch` rows. The votes of expired
    installs are withdrawn in SQL exactly as `votes` (Python) had added them."""
    from service.config import ServiceSettings
    from service.db import make_engine, session_factory
    from service.retention import maintain

    seed_database(database_url)
    reset_database(database_url)
    pg = database_url.startswith("postgresql")
    sv_a = {"gpu": "Adreno (TM) 530", "tier": "high", "target_fps": 30,
            "settings_version": set_settings(database_url, "adreno-530", "high", 30)}
    sv_b = {"gpu": "Adreno (TM) 640", "tier": "ultra", "target_fps": 60,
            "settings_version": set_settings(database_url, "adreno-640", "ultra", 60)}
    # votes of every kind: missed or not, room (probe) or not, drain over the limit, high, low, none
    kinds = [dict(avg_fps=20.0), dict(probe_fps=90.0), dict(duration_s=120.0), dict(charging=True), {}]
    drains = [60.0, 45.0, 10.0]
    old_reports = [_drained(sv_a if i % 2 else sv_b, i, drains[i % 3], install_id=f"old-{i}", **kinds[i % 5])
                   for i in range(7)]
    new_reports = [_drained(sv_a if i % 2 else sv_b, 100 + i, drains[i % 3], install_id=f"new-{i}",
                            **kinds[i % 5]) for i in range(5)]
    old = datetime.now(UTC) - timedelta(days=40)
    assert ingest_at(database_url, old_reports, old) == 7
    assert ingest_at(database_url, new_reports, datetime.now(UTC)) == 5
    assert _version_evidence(database_url) == _votes_of_installs(database_url)
    assert sum(v["installs"] for v in _version_evidence(database_url).values()) == 12

    probe = _probe_engine(database_url)
    if pg:  # the probe sees a lock held through a transaction: a drop the old way stops it
        from sqlalchemy.exc import OperationalError

        from service.store.partitions import partition_name

        engine = create_engine(database_url)
        with engine.connect() as c:
            c.execute(text(f'DROP TABLE "{partition_name(old.date())}"'))
            with pytest.raises(OperationalError, match="lock timeout"):
                _probe_ingest(probe, -1)
            c.rollback()
        engine.dispose()
    steps: list[tuple[str, int]] = []

    def step(what: str, n: int) -> None:
        steps.append((what, n))
        _probe_ingest(probe, len(steps))  # mid-way through the maintenance: not blocked

    engine = make_engine(database_url)
    try:
        res = maintain(engine, session_factory(engine), ServiceSettings(database_url=database_url,
                                                                        maintenance_batch=3), on_step=step)
    finally:
        engine.dispose()
    probe.dispose()
    kinds_done = [w for w, _ in steps]
    if pg:
        assert old.date() in res.dropped and "partition" in kinds_done and "reports" not in kinds_done
    else:  # 7 old rows in batches of 3
        assert [n for w, n in steps if w == "reports"] == [3, 3, 1] and res.deleted_rows == 7
    assert [n for w, n in steps if w == "keys"] == [3, 3, 1] and res.deleted_keys == 7
    assert [n for w, n in steps if w == "installs"] == [3, 3, 1] and res.expired_installs == 7
    # the probes' rows (today) and the recent installs stay; the votes left are exactly theirs
    assert _count(database_url, SessionReport) == 5 + len(steps)
    assert _version_evidence(database_url) == _votes_of_installs(database_url)
    ev = _version_evidence(database_url)
    assert ev and sum(v["installs"] for v in ev.values()) == 5  # the probes wrote no votes
    assert any(v["drain_over"] for v in ev.values()) and any(v["missed"] for v in ev.values())


def _check(url: str, reports: list[dict], at: datetime, **cfg: object) -> list[dict]:
    """The rows ingest would store for `reports` received at `at` (its plausibility checks)."""
    from service.config import ServiceSettings
    from service.deps import ServiceState
    from service.ingest import check
    from service.schemas import SessionReportIn

    state = ServiceState.build(ServiceSettings(database_url=url, **cfg))  # type: ignore[arg-type]
    try:
        state.cache.refresh()
        return check([SessionReportIn.model_validate(r) for r in reports], state.resolve_gpu,
                     state.display_hz, state.cache.served, state.ladder, state.cfg, at)
    finally:
        state.engine.dispose()


def test_a_replay_after_the_retention_is_refused_not_stored_again(database_url: str) -> None:
    """Idempotency keys go with the raw rows: a report replayed after the retention was stored as
    new. A report says when its session started, and one that started before the retention is
    refused (its key is kept a day longer than its raw row, the clock ahead allowed)."""
    from service.config import ServiceSettings
    from service.db import make_engine, session_factory
    from service.ingest import Implausible
    from service.retention import maintain

    seed_database(database_url)
    reset_database(database_url)
    sv = {"gpu": "Adreno (TM) 530", "tier": "high", "target_fps": 30,
          "settings_version": set_settings(database_url, "adreno-530", "high", 30)}
    now = datetime.now(UTC)
    started = (now - timedelta(minutes=20)).isoformat()
    report = session_report("replayed", sv, install_id="i-1", started_at=started)
    assert ingest_at(database_url, [report], now) == 1
    later = now + timedelta(days=32)  # 30 days kept: the raw row and its key are gone by then
    engine = make_engine(database_url)
    try:
        maintain(engine, session_factory(engine), ServiceSettings(database_url=database_url),
                 today=later.date())
    finally:
        engine.dispose()
    assert _count(database_url, SessionKey) == 0
    with pytest.raises(Implausible, match="before the raw retention"):
        _check(database_url, [report], later)
    # within the retention it passes (its key, still there, makes it a duplicate)
    assert _check(database_url, [report], now + timedelta(days=29))
    # a clock more than a day ahead is refused; without started_at (deprecated) only when required
    ahead = session_report("ahead", sv, started_at=(now + timedelta(days=2)).isoformat())
    with pytest.raises(Implausible, match="ahead of the server's clock"):
        _check(database_url, [ahead], now)
    bare = session_report("bare", sv)
    assert _check(database_url, [bare], now)
    with pytest.raises(Implausible, match="started_at is required"):
        _check(database_url, [bare], now, require_started_at=True)


def test_the_simulated_fleet_says_when_its_sessions_started(database_url: str) -> None:
    """`fidelity fleet --server` and the demos post what the game posts, started_at included: a
    service that requires it takes their reports, and a replay of one after the retention is
    refused as any other."""
    from client.fleet import report
    from device_profiles import get_profile
    from service.ingest import Implausible
    from simulator.run import RunConfig, simulate_many

    seed_database(database_url)
    reset_database(database_url)
    sv = {"gpu": "Adreno (TM) 530", "tier": "high", "target_fps": 30,
          "settings_version": set_settings(database_url, "adreno-530", "high", 30)}
    cfg = RunConfig(governor="fidelity", minutes=2.0, seed=3)
    run = simulate_many([get_profile("adreno-530")], cfg)[0]
    now = datetime.now(UTC)
    rep = report(run, cfg, sv, "i-fleet", 1, ended_at=now)
    assert datetime.fromisoformat(rep["started_at"]) == now - timedelta(minutes=2)
    assert len(_check(database_url, [rep], now, require_started_at=True)) == 1
    with pytest.raises(Implausible, match="before the raw retention"):
        _check(database_url, [rep], now + timedelta(days=32))


def test_a_skipped_policy_run_says_so() -> None:
    """PostgreSQL: a run that finds another holding the lock skips; it answered 200 with
    examined 0 like a run with nothing to do."""
    from service.config import ServiceSettings
    from service.db import make_engine, session_factory
    from service.ladder import TierLadder
    from service.policy import run_recompute
    from service.store.locks import _LOCK_KEY
    from simulator.workload import game_workload

    from .servers import create_pg_database, drop_pg_database

    name, url = create_pg_database("fidelity_skip")
    try:
        seed_database(url)
        engine = make_engine(url)
        cfg = ServiceSettings(database_url=url, rollouts=False)
        ladder = TierLadder.from_workload(game_workload(cfg.workload))
        factory = session_factory(engine)
        assert run_recompute(factory, cfg, ladder).skipped is False
        with engine.connect() as holder:
            holder.execute(text("SELECT pg_advisory_xact_lock(:k)"), {"k": _LOCK_KEY})  # the policy's
            out = run_recompute(factory, cfg, ladder)
            holder.rollback()
        assert out.skipped is True and out.examined == 0 and out.changed == []
        engine.dispose()
    finally:
        drop_pg_database(name)
