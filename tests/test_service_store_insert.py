"""`store.insert` on both backends, below the API: what it stores reads back value for value (the
PostgreSQL path sends every column as one array literal, so text that needs quoting in one is the
case to get right), a retry is a duplicate, another report under a used id a conflict that stores
nothing of its batch, and a batch's own repeats are told apart before anything is written."""

from __future__ import annotations

from collections.abc import Iterator
from datetime import UTC, datetime

import pytest
from sqlalchemy import func, select

from contracts.frame_histogram import BUCKETS
from service import store
from service.db import make_engine, session_factory, upgrade
from service.tables import SessionKey, SessionReport

# the PostgreSQL path is its own SQL (conftest.py: both_backends)
pytestmark = pytest.mark.both_backends

# text a client may send (the schema bounds lengths and refuses NUL, nothing else)
AWKWARD = ['Adreno (TM) 530', 'say "hi"', "back\\slash", "{braces},commas", "NULL", "null", "",
           "tab\there", "new\nline", "ünïcødé ✓", "'single'", "\\\"both\\\""]


@pytest.fixture(scope="module")
def factory(database_url: str) -> Iterator[object]:
    upgrade(database_url)
    engine = make_engine(database_url)
    if engine.dialect.name == "postgresql":
        store.ensure_today(engine, datetime.now(UTC).date(), 2)
    yield session_factory(engine)
    engine.dispose()


def _row(i: int, text: str, at: datetime, **more: object) -> dict:
    counts = [0] * BUCKETS
    counts[i % BUCKETS] = 100 + i
    row = {"install_id": f"inst-{i % 3}", "session_id": f"s-{i}", "received_at": at, "profile_id": "adreno-530",
           "gpu": text, "device_model": text[::-1], "os": text, "app_version": "", "tier": "high",
           "settings_version": i, "target_fps": 30, "duration_s": 900.0 + i / 3, "avg_fps": 29.5 + i,
           "frames": sum(counts), "frame_counts": counts,
           "first_minute_counts": None if i % 2 else [c // 10 for c in counts],
           "battery_start_pct": None if i % 3 == 0 else 90.0, "battery_end_pct": None if i % 3 == 0 else 84.5,
           "charging": bool(i % 2), "drain_pct_per_h": None if i % 3 == 0 else 0.1 * i,
           "on_target": i % 4 == 0, "final_tier": None if i % 2 else "medium",
           "probe_fps": None if i % 2 else 44.25,
           # no thermal sample, one, or several (PostgreSQL: the column goes as one JSON array)
           "thermal": [{"t_s": 60.0 * k, "headroom": 0.6 + k / 8, "status": (i + k) % 7} for k in range(i % 4)],
           "content_hash": f"{i:064x}"}
    row.update(more)
    return row


def _insert(f: object, rows: list[dict]) -> tuple[list[dict], list[str]]:
    """As ingest calls it: in a pipeline, after the lock bound."""
    with f() as s, s.begin():  # type: ignore[operator]
        with store.pipeline(s):
            store.bound_waits(s, 5.0)
            return store.insert(s, rows)


def _stored(f: object, ids: list[str]) -> dict[str, dict]:
    with f() as s:  # type: ignore[operator]
        rows = s.execute(select(SessionReport).where(SessionReport.session_id.in_(ids))).scalars().all()
        cols = [c.name for c in SessionReport.__table__.columns]
        return {r.session_id: {c: getattr(r, c) for c in cols} for r in rows}


def test_every_column_reads_back_as_stored(factory: object) -> None:
    at = datetime.now(UTC).replace(microsecond=123456)
    rows = [_row(i, t, at) for i, t in enumerate(AWKWARD)]
    stored, dups = _insert(factory, rows)
    assert len(stored) == len(rows) and dups == []
    back = _stored(factory, [r["session_id"] for r in rows])
    for r in rows:
        got = back[r["session_id"]]
        for c, v in got.items():
            want = r[c]
            if c == "received_at":
                v = v if v.tzinfo else v.replace(tzinfo=UTC)  # SQLite keeps no offset
            assert v == want, (c, v, want)


def test_retry_is_a_duplicate_and_a_changed_report_a_conflict_that_stores_nothing(factory: object) -> None:
    at = datetime.now(UTC)
    first = [_row(100 + i, "retry", at) for i in range(4)]
    _insert(factory, first)
    # a retry of two of them beside two new ones: the new ones stored, the old ones duplicates
    again = [first[0], first[1], _row(200, "retry", at), _row(201, "retry", at)]
    stored, dups = _insert(factory, again)
    assert sorted(r["session_id"] for r in stored) == ["s-200", "s-201"]
    assert sorted(dups) == ["s-100", "s-101"]
    # a different report under a used id: a conflict, and the new report beside it is not stored
    changed = [_row(102, "retry", at, content_hash="f" * 64), _row(300, "retry", at)]
    with pytest.raises(store.Conflict) as exc:
        _insert(factory, changed)
    assert exc.value.session_ids == ["s-102"]
    assert _stored(factory, ["s-300"]) == {}
    # one batch repeating an id: same content once stored, the repeat a duplicate; other content a conflict
    twice = [_row(400, "x", at), _row(400, "x", at)]
    stored, dups = _insert(factory, twice)
    assert [r["session_id"] for r in stored] == ["s-400"] and dups == ["s-400"]
    with pytest.raises(store.Conflict):
        _insert(factory, [_row(500, "x", at), _row(500, "x", at, content_hash="e" * 64)])
    with factory() as s:  # type: ignore[operator]
        keys = s.scalar(select(func.count()).select_from(SessionKey).where(SessionKey.session_id.in_(
            ["s-300", "s-500"])))
    assert keys == 0
