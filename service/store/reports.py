"""Session reports: the idempotent insert of ingest (per-install session ids, duplicates and
conflicts told apart by a content hash), the streaming read of `analytics rebuild`."""

from __future__ import annotations

import json
from collections.abc import Iterator
from datetime import date, datetime, timedelta
from typing import Any

from pydantic_core import to_json
from sqlalchemy import JSON, select, tuple_
from sqlalchemy import insert as sql_insert
from sqlalchemy.orm import Session

from service.store.batch import array_literal, driver, many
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
    pg = s.get_bind().dialect.name == "postgresql"
    ordered = [first[k] for k in sorted(first)]  # lock order
    if pg:
        new = _insert_pg(s, ordered)
    else:
        keys = [{"install_id": r["install_id"], "session_id": r["session_id"],
                 "content_hash": r["content_hash"], "day": r["received_at"].date()} for r in ordered]
        new = {tuple(k) for k in many(s, "keys", _keys_stmt, keys, returning=True)}
    old = [k for k in first if k not in new]
    if old:  # (PostgreSQL has stored the new ones already: a conflict rolls them back with the rest)
        # a statement of its own, after the insert: it sees a key another batch committed meanwhile
        held = _held_pg(s, old) if pg else dict(((i, sid), h) for i, sid, h in s.execute(
            select(SessionKey.install_id, SessionKey.session_id, SessionKey.content_hash)
            .where(tuple_(SessionKey.install_id, SessionKey.session_id).in_(old))))
        conflicts = [sid for (i, sid) in old if held.get((i, sid)) != first[(i, sid)]["content_hash"]]
        if conflicts:
            raise Conflict(conflicts)
        dups += [sid for (_, sid) in old]
    stored = [first[k] for k in first if k in new]
    if stored and not pg:  # one statement executed over the rows: the driver batches them (executemany)
        s.execute(sql_insert(SessionReport.__table__), [{c: r[c] for c in _RAW if c in r} for r in stored])
    return stored, dups


_RAW = tuple(c.name for c in SessionReport.__table__.columns)
_JSON = frozenset(c.name for c in SessionReport.__table__.columns if isinstance(c.type, JSON))
_PER_ROW = tuple(c for c in _RAW if c != "received_at")  # received_at: one value for the batch
_INSERT_PG: list[str] = []  # built once
# JSON columns sent as one JSON array of the batch's values (json_array_elements, zipped with the
# other columns' unnest by ROWS FROM), not as an array of JSON texts: thermal samples are objects,
# and in an array literal every quote of every sample was escaped here and unescaped there (180
# samples a report: about 700 KB a batch). Only columns never null (first_minute_counts may be, and
# would come back from the array as JSON null rather than SQL NULL). Written by pydantic-core's
# to_json (compact, the same values: 2.9 ms for 18,000 samples, json.dumps 11.6)
_WHOLE_JSON = frozenset({"thermal"})


def _insert_sql() -> str:
    if not _INSERT_PG:
        from sqlalchemy.dialects import postgresql

        dialect = postgresql.dialect()
        t = SessionReport.__table__
        cols = (*_PER_ROW, "content_hash")
        types = {**{c: t.c[c].type.compile(dialect) for c in _PER_ROW}, "content_hash": "VARCHAR(64)"}
        columns = ", ".join(f"json_array_elements(%({c})s::JSON)" if c in _WHOLE_JSON
                            else f"unnest(%({c})s::{types[c]}[])" for c in cols)
        _INSERT_PG.append(
            f"WITH src AS (SELECT * FROM ROWS FROM ({columns}) AS u({', '.join(cols)})), "
            "k AS (INSERT INTO session_keys (install_id, session_id, content_hash, day) "
            "SELECT install_id, session_id, content_hash, %(day)s::DATE FROM src "
            "ON CONFLICT (install_id, session_id) DO NOTHING RETURNING install_id, session_id), "
            f"r AS (INSERT INTO session_reports (received_at, {', '.join(_PER_ROW)}) "
            f"SELECT %(received_at)s::TIMESTAMP WITH TIME ZONE, {', '.join('src.' + c for c in _PER_ROW)} "
            "FROM src JOIN k USING (install_id, session_id)) "
            "SELECT install_id, session_id FROM k")
    return _INSERT_PG[0]


def _insert_pg(s: Session, rows: list[dict]) -> set[tuple[str, str]]:
    """PostgreSQL: the keys and the raw rows of the keys that were new, in one statement (keys
    first: the lock order), the rows as one array per column (`batch`); returns the new keys.
    Profiled per batch of 100: an executemany of the raw INSERT cost the server a statement per
    row (each routed to its day's partition) and the driver a parameter set per row, a third of
    the batch's CPU; COPY halved that but cannot share a round trip (`batch.pipeline`) with
    anything, and a round trip costs a busy worker up to a GIL switch interval. The JSON columns
    hold the text SQLAlchemy's JSON type writes (json.dumps; thermal compact, `_WHOLE_JSON`): a row
    reads back as it did."""
    params: dict[str, Any] = {
        c: to_json([r[c] for r in rows]).decode() if c in _WHOLE_JSON else array_literal(
            json_texts([r.get(c) for r in rows]) if c in _JSON else [r.get(c) for r in rows])
        for c in (*_PER_ROW, "content_hash")}
    params["received_at"] = rows[0]["received_at"]
    params["day"] = rows[0]["received_at"].date()
    if any(r["received_at"] != params["received_at"] for r in rows):
        raise ValueError("one batch, one received_at")
    with driver(s).cursor() as cur:
        cur.execute(_insert_sql(), params)
        return {(i, sid) for i, sid in cur.fetchall()}


def json_texts(values: list[Any]) -> list[str | None]:
    """json.dumps of each value (None stays None), for lists (the JSON columns hold lists): one
    json.dumps of them all cut at each "], [" between two of them, instead of a call per value (a
    fifth of the insert's CPU). Exact whenever every cut is one between values: a value's own text
    holding "], [" makes one cut more than there are values, and then each is dumped alone."""
    there = [v for v in values if v is not None]
    if not there or not all(isinstance(v, list) for v in there):
        return [None if v is None else json.dumps(v) for v in values]
    text = json.dumps(there)
    parts = text[1:-1].split("], [")
    if len(parts) != len(there):
        return [None if v is None else json.dumps(v) for v in values]
    if len(parts) > 1:
        parts = [parts[0] + "]", *("[" + p + "]" for p in parts[1:-1]), "[" + parts[-1]]
    it = iter(parts)
    return [None if v is None else next(it) for v in values]


def _held_pg(s: Session, keys: list[tuple[str, str]]) -> dict[tuple[str, str], str]:
    """The hashes stored under `keys`, on the driver's connection (the caller may be inside
    `batch.pipeline`, where the session's own statements must not run)."""
    with driver(s).cursor() as cur:
        cur.execute("SELECT k.install_id, k.session_id, k.content_hash FROM session_keys k JOIN "
                    "unnest(%s::VARCHAR(64)[], %s::VARCHAR(64)[]) AS u(install_id, session_id) "
                    "USING (install_id, session_id)", ([i for i, _ in keys], [sid for _, sid in keys]))
        return {(i, sid): h for i, sid, h in cur.fetchall()}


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
