"""Retention of raw reports. PostgreSQL: `session_reports` is partitioned by UTC day of
`received_at` (declarative range partitions named `session_reports_pYYYYMMDD`), created ahead
and dropped a whole partition at a time once older than the retention. SQLite: the same
retention, by deleting rows. The idempotency keys of dropped reports go with them."""

from __future__ import annotations

import re
from datetime import UTC, date, datetime, timedelta

from sqlalchemy import delete, text
from sqlalchemy.engine import Connection, Engine

from service.tables import SessionKey, SessionReport

PARENT = "session_reports"
_NAME = re.compile(rf"^{PARENT}_p(\d{{8}})$")


def partition_name(day: date) -> str:
    return f"{PARENT}_p{day:%Y%m%d}"


def is_partitioned(c: Connection) -> bool:
    if c.dialect.name != "postgresql":
        return False
    return bool(c.execute(text("SELECT count(*) FROM pg_partitioned_table p JOIN pg_class c "
                               "ON c.oid = p.partrelid WHERE c.relname = :t"), {"t": PARENT}).scalar())


def partition_days(c: Connection) -> list[date]:
    names = c.execute(text("SELECT c.relname FROM pg_inherits i JOIN pg_class c ON c.oid = i.inhrelid "
                           "JOIN pg_class p ON p.oid = i.inhparent WHERE p.relname = :t"), {"t": PARENT})
    out = []
    for (name,) in names:
        m = _NAME.match(name)
        if m:
            out.append(datetime.strptime(m.group(1), "%Y%m%d").date())
    return sorted(out)


def ensure_partitions(c: Connection, first: date, last: date) -> list[date]:
    """Create the daily partitions of `first`..`last` that do not exist; returns those created."""
    if not is_partitioned(c):
        return []
    have = set(partition_days(c))
    made = []
    d = first
    while d <= last:
        if d not in have:
            lo = datetime(d.year, d.month, d.day, tzinfo=UTC)
            hi = lo + timedelta(days=1)
            c.execute(text(f'CREATE TABLE IF NOT EXISTS "{partition_name(d)}" PARTITION OF {PARENT} '
                           f"FOR VALUES FROM ('{lo.isoformat()}') TO ('{hi.isoformat()}')"))
            made.append(d)
        d += timedelta(days=1)
    return made


def drop_before(c: Connection, cutoff: date) -> tuple[list[date], int]:
    """Raw reports received before `cutoff` (UTC): (partitions dropped, rows deleted)."""
    dropped: list[date] = []
    rows = 0
    start = datetime(cutoff.year, cutoff.month, cutoff.day, tzinfo=UTC)
    if is_partitioned(c):
        for d in partition_days(c):
            if d < cutoff:
                c.execute(text(f'DROP TABLE IF EXISTS "{partition_name(d)}"'))
                dropped.append(d)
    else:
        rows = c.execute(delete(SessionReport).where(SessionReport.received_at < start)).rowcount or 0
    c.execute(delete(SessionKey).where(SessionKey.day < cutoff))
    return dropped, rows


def ensure_today(engine: Engine, today: date, ahead: int) -> list[date]:
    """Partitions from yesterday to `ahead` days on, in their own transaction (DDL)."""
    with engine.begin() as c:
        return ensure_partitions(c, today - timedelta(days=1), today + timedelta(days=ahead))
