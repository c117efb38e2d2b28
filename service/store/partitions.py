"""Retention of raw reports. PostgreSQL: `session_reports` is partitioned by UTC day of
`received_at` (declarative range partitions named `session_reports_pYYYYMMDD`), created ahead
and dropped a whole partition at a time once older than the retention. SQLite: the same
retention, by deleting rows. The idempotency keys go one day after their raw rows
(`service.ingest` refuses a report that started before the retention, and allows a client clock
one day ahead: a replay is refused, never stored again, once its key is gone).

Nothing here holds a lock that ingest waits for longer than one short statement: a partition is
detached (CONCURRENTLY where the server has it: PostgreSQL 14 and later, outside a transaction)
and then dropped on its own, and every delete runs over at most `limit` rows in its caller's
short transaction. `DROP TABLE` of an attached partition would take ACCESS EXCLUSIVE on the parent
until commit: every insert of ingest waited for the whole maintenance (40 s on 100 k expired
installs and 300 k old keys, in one transaction, before)."""

from __future__ import annotations

import re
from datetime import UTC, date, datetime, timedelta

from sqlalchemy import delete, select, text, tuple_
from sqlalchemy.engine import Connection, Engine
from sqlalchemy.orm import Session

from service.tables import SessionKey, SessionReport

PARENT = "session_reports"
_NAME = re.compile(rf"^{PARENT}_p(\d{{8}})$")
KEYS_EXTRA_DAYS = 1  # keys outlive their raw rows by the client clock ahead ingest allows


def partition_name(day: date) -> str:
    return f"{PARENT}_p{day:%Y%m%d}"


def is_partitioned(c: Connection) -> bool:
    if c.dialect.name != "postgresql":
        return False
    return bool(c.execute(text("SELECT count(*) FROM pg_partitioned_table p JOIN pg_class c "
                               "ON c.oid = p.partrelid WHERE c.relname = :t"), {"t": PARENT}).scalar())


def partition_days(c: Connection) -> list[date]:
    """Days with a partition, attached or with a detach pending (an interrupted CONCURRENTLY)."""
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


def partitioned(engine: Engine) -> bool:
    with engine.connect() as c:
        return is_partitioned(c)


def partitions_before(engine: Engine, cutoff: date) -> list[date]:
    """The days of the partitions older than `cutoff` (none on SQLite, or unpartitioned)."""
    with engine.connect() as c:
        return [d for d in partition_days(c) if d < cutoff] if is_partitioned(c) else []


def drop_partition(engine: Engine, day: date) -> None:
    """Detach one day's partition, then drop the detached table: each in its own transaction,
    neither holding the parent in a mode that blocks inserts (but PostgreSQL < 14's plain DETACH:
    a short one)."""
    name = partition_name(day)
    with engine.connect().execution_options(isolation_level="AUTOCOMMIT") as c:
        concurrent = _concurrent(c)
        pending = "i.inhdetachpending" if concurrent else "false"  # the column is 14's
        attached = c.execute(text(f"SELECT {pending} FROM pg_inherits i JOIN pg_class c ON c.oid = i.inhrelid "
                                  "WHERE c.relname = :n"), {"n": name}).first()
        if attached is not None:
            if not concurrent:
                c.execute(text(f'ALTER TABLE {PARENT} DETACH PARTITION "{name}"'))
            elif attached[0]:  # an earlier CONCURRENTLY was interrupted: complete it
                c.execute(text(f'ALTER TABLE {PARENT} DETACH PARTITION "{name}" FINALIZE'))
            else:  # waits for transactions that use the parent; blocks none of them
                c.execute(text(f'ALTER TABLE {PARENT} DETACH PARTITION "{name}" CONCURRENTLY'))
        c.execute(text(f'DROP TABLE IF EXISTS "{name}"'))  # detached: no lock on the parent


def _concurrent(c: Connection) -> bool:
    return int(c.execute(text("SHOW server_version_num")).scalar_one()) >= 140000


def delete_reports_before(s: Session, cutoff: date, limit: int) -> int:
    """Delete at most `limit` raw reports received before `cutoff` (UTC; unpartitioned tables:
    SQLite). Returns the rows deleted (fewer than `limit`: the last batch)."""
    start = datetime(cutoff.year, cutoff.month, cutoff.day, tzinfo=UTC)
    t = SessionReport
    key = (t.install_id, t.session_id, t.received_at)
    batch = select(*key).where(t.received_at < start).limit(limit)
    return s.execute(delete(t).where(tuple_(*key).in_(batch))).rowcount or 0


def delete_keys_before(s: Session, cutoff: date, limit: int) -> int:
    """Delete at most `limit` idempotency keys of reports received before `cutoff` -
    `KEYS_EXTRA_DAYS`; returns how many."""
    last = cutoff - timedelta(days=KEYS_EXTRA_DAYS)
    key = (SessionKey.install_id, SessionKey.session_id)
    batch = select(*key).where(SessionKey.day < last).limit(limit)
    return s.execute(delete(SessionKey).where(tuple_(*key).in_(batch))).rowcount or 0


_PARTITIONS_KEY = 0x70617274  # advisory lock id of partition making ("part")


def ensure_today(engine: Engine, today: date, ahead: int) -> list[date]:
    """Partitions from yesterday to `ahead` days on, in their own transaction (DDL), one maker at a
    time (a transaction advisory lock, waited for): two workers creating the same partition at once
    had one fail (CREATE TABLE IF NOT EXISTS checks before it creates)."""
    with engine.begin() as c:
        if c.dialect.name == "postgresql":
            c.execute(text("SELECT pg_advisory_xact_lock(:k)"), {"k": _PARTITIONS_KEY})
        return ensure_partitions(c, today - timedelta(days=1), today + timedelta(days=ahead))
