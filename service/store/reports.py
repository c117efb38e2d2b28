"""Session reports: the idempotent insert of ingest (per-install session ids, duplicates and
conflicts told apart by a content hash), the streaming read of `analytics rebuild`."""

from __future__ import annotations

import json
from collections.abc import Iterator
from datetime import date, datetime, timedelta
from typing import Any

from sqlalchemy import JSON, select, tuple_
from sqlalchemy import insert as sql_insert
from sqlalchemy.orm import Session

from service.store.batch import many
from service.tables import SessionKey, SessionReport

# the raw columns the rollups are derived from (the rebuild reads only these)
DERIVE_COLUMNS = ("install_id", "session_id", "received_at", "profile_id", "app_version", "tier",
                  "settings_version", "target_fps", "duration_s", "avg_fps", "frames", "frame_counts",
                  "drain_pct_per_h", "on_target", "final_tier", "probe_fps", "first_minute_counts")


class Conflict(Exception):
    """Reports under session ids the install already used, with different content."""

    def __init__(self, session_ids: list[str]) -> None:
        super().__init__(f"{len(session_ids)} session ids already hold a different report")
        self.session_ids = session_ids


def _keys_stmt(ins: Any) -> Any:
    return (ins(SessionKey).on_conflict_do_nothing(index_elements=["install_id", "session_id"])
            .returning(SessionKey.install_id, SessionKey.session_id))


def insert(s: Session, rows: list[dict]) -> tuple[list[dict], list[str]]:
    """Store the reports whose (install, session) is new; returns (stored rows, duplicate session
    ids). Raises `Conflict` (the caller's transaction then stores nothing) when an id already holds
    a different report, in the database or earlier in the same batch. Each row carries
    `content_hash` (for the key) besides the raw columns."""
    first: dict[tuple[str, str], dict] = {}
    dups: list[str] = []
    conflicts: list[str] = []
    for r in rows:
        k = (r["install_id"], r["session_id"])
        seen = first.get(k)
        if seen is None:
            first[k] = r
        elif seen["content_hash"] == r["content_hash"]:
            dups.append(r["session_id"])
        else:
            conflicts.append(r["session_id"])
    if conflicts:
        raise Conflict(conflicts)
    if not first:
        return [], dups
    keys = [{"install_id": i, "session_id": sid, "content_hash": r["content_hash"],
             "day": r["received_at"].date()} for (i, sid), r in sorted(first.items())]  # lock order
    new = {tuple(k) for k in many(s, "keys", _keys_stmt, keys, returning=True)}
    old = [k for k in first if k not in new]
    if old:
        held = dict(((i, sid), h) for i, sid, h in s.execute(
            select(SessionKey.install_id, SessionKey.session_id, SessionKey.content_hash)
            .where(tuple_(SessionKey.install_id, SessionKey.session_id).in_(old))))
        conflicts = [sid for (i, sid) in old if held.get((i, sid)) != first[(i, sid)]["content_hash"]]
        if conflicts:
            raise Conflict(conflicts)
        dups += [sid for (_, sid) in old]
    stored = [first[k] for k in first if k in new]
    if stored:
        if s.get_bind().dialect.name == "postgresql":
            _copy(s, stored)
        else:  # one statement executed over the rows: the driver batches them (executemany)
            s.execute(sql_insert(SessionReport.__table__), [{c: r[c] for c in _RAW if c in r} for r in stored])
    return stored, dups


_RAW = tuple(c.name for c in SessionReport.__table__.columns)
_JSON = frozenset(c.name for c in SessionReport.__table__.columns if isinstance(c.type, JSON))
_COPY = f"COPY {SessionReport.__tablename__} ({', '.join(_RAW)}) FROM STDIN"


def _copy(s: Session, rows: list[dict]) -> None:
    """PostgreSQL: the raw rows by COPY, on the session's connection (its transaction). An
    executemany of the INSERT cost the server a statement per row (each routed to its day's
    partition) and the driver a parameter set per row: about a third of a batch's ingest. The JSON
    columns go as the text SQLAlchemy's JSON type writes (json.dumps), so a row reads back as it did."""
    cols = [(c, c in _JSON) for c in _RAW]
    raw = s.connection().connection.driver_connection
    with raw.cursor() as cur, cur.copy(_COPY) as copy:  # type: ignore[union-attr]
        for r in rows:
            copy.write_row([(None if r.get(c) is None else json.dumps(r[c])) if j else r.get(c)
                            for c, j in cols])


def days_with_reports(s: Session) -> list[date]:
    """The UTC days that still have raw reports, oldest first."""
    first = s.scalar(select(SessionReport.received_at).order_by(SessionReport.received_at).limit(1))
    last = s.scalar(select(SessionReport.received_at).order_by(SessionReport.received_at.desc()).limit(1))
    if first is None or last is None:
        return []
    d0, d1 = _utc_day(first), _utc_day(last)
    return [d0 + timedelta(days=i) for i in range((d1 - d0).days + 1)]


def _utc_day(t: datetime) -> date:
    from datetime import UTC

    return (t if t.tzinfo is None else t.astimezone(UTC)).date()


def rows_of_day(s: Session, day: date, chunk: int = 20000) -> Iterator[list[dict]]:
    """The derive columns of one UTC day's reports, `chunk` rows at a time (server-side cursor)."""
    from datetime import UTC

    start = datetime(day.year, day.month, day.day, tzinfo=UTC)
    cols = [SessionReport.__table__.c[c] for c in DERIVE_COLUMNS]
    q = (select(*cols).where(SessionReport.received_at >= start,
                             SessionReport.received_at < start + timedelta(days=1))
         .execution_options(yield_per=chunk))
    result = s.execute(q)
    for part in result.partitions(chunk):
        yield [dict(zip(DERIVE_COLUMNS, r, strict=True)) for r in part]
