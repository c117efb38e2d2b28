"""One policy run and one maintenance run at a time, across workers and replicas; the rebuild's hold
on the rollups."""

from __future__ import annotations

from collections.abc import Iterator
from contextlib import contextmanager
from datetime import UTC, datetime

from sqlalchemy import text, update
from sqlalchemy.engine import Engine
from sqlalchemy.orm import Session

from service.tables import PolicyLock

_LOCK_KEY = 0x66696465  # advisory lock id of the policy run ("fide")
_MAINTENANCE_KEY = 0x6D61696E  # ... of maintenance ("main")


def take_policy_lock(s: Session) -> bool:
    """Hold the policy lock for the rest of the transaction. PostgreSQL: an advisory lock, False
    (skip this run) when another run holds it. SQLite: a write to `policy_lock` as the run's first
    statement takes the database's write lock, so an overlapping run (another worker, another
    admin call) waits for this one to commit and then sees its changes, never the state before
    them: no step is taken twice."""
    if s.get_bind().dialect.name == "postgresql":
        return bool(s.execute(text("SELECT pg_try_advisory_xact_lock(:k)"), {"k": _LOCK_KEY}).scalar())
    s.execute(update(PolicyLock).where(PolicyLock.id == 1).values(at=datetime.now(UTC)))
    return True


def lock_rollups(s: Session) -> None:
    """Keep ingest from adding to the rollups while they are rebuilt (readers go on reading)."""
    if s.get_bind().dialect.name == "postgresql":
        s.execute(text("LOCK TABLE rollup_daily, install_evidence, version_evidence, session_keys "
                       "IN EXCLUSIVE MODE"))
    else:
        s.execute(update(PolicyLock).where(PolicyLock.id == 1).values(at=datetime.now(UTC)))


@contextmanager
def maintenance_lock(engine: Engine) -> Iterator[bool]:
    """Held (True) for the whole of a maintenance run, whose steps are many short transactions:
    PostgreSQL, a session advisory lock on a connection of its own, outside any transaction
    (False: another worker is at it, skip). SQLite: True; every step takes the write lock
    (`write_lock`) as its first statement, so steps of overlapping runs take turns, each on what
    the one before left."""
    if engine.dialect.name != "postgresql":
        yield True
        return
    with engine.connect().execution_options(isolation_level="AUTOCOMMIT") as c:
        held = bool(c.execute(text("SELECT pg_try_advisory_lock(:k)"), {"k": _MAINTENANCE_KEY}).scalar())
        try:
            yield held
        finally:
            if held:
                c.execute(text("SELECT pg_advisory_unlock(:k)"), {"k": _MAINTENANCE_KEY})


def write_lock(s: Session) -> None:
    """SQLite: take the database's write lock now (a transaction's reads then see what it will
    write over). PostgreSQL: nothing (row locks do it)."""
    if s.get_bind().dialect.name != "postgresql":
        s.execute(update(PolicyLock).where(PolicyLock.id == 1).values(at=datetime.now(UTC)))
