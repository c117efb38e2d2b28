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
    Server,
    base_env,
    reset_database,
    seed_database,
    served,
    session_report,
    set_settings,
)
from .test_service_rollups import ingest_at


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
        assert httpx.post(f"{srv.url}/v1/analytics/sessions", headers={"X-Api-Key": API_KEY},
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
        assert httpx.post(f"{url}/v1/analytics/sessions", headers={"X-Api-Key": API_KEY},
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
