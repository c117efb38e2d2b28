"""One policy run and one maintenance run at a time, across workers and replicas; the rebuild's hold
on the rollups; the one order in which every writer takes its locks.

The lock order (a writer takes what it needs of these in this order, never back up it, so two
writers can wait for each other but never both at once; PostgreSQL would kill one as a deadlock):

1. the advisory locks: the policy run's (transaction), maintenance's (session), the partitions'
   (`ensure_today`, transaction);
2. `rollouts` rows, by id (the policy run locks every running one in one statement; an admin's
   start, promote, abort or pin locks the GPU's);
3. `gpu_settings` rows: the GPU's row for every release first (`_next_version`), then a release's;
4. rows inserted under a unique key: `rollouts` (one running per GPU), `settings_changes`;
5. ingest's tables, in ingest's order: `rate_buckets` (the batch's installs, in install order:
   `service.fleet_limits`), `session_keys`, `session_reports`, `rollout_installs`,
   `install_evidence`, `rollup_daily`, `version_evidence` (`analytics rebuild` locks the rollups'
   tables in this order too).

SQLite has one lock, the database's: every transaction that may write begins with BEGIN IMMEDIATE
(`service.db.make_engine`), so writers take turns and each reads what the one before committed.
A writer that waits longer than `FIDELITY_DB_LOCK_TIMEOUT_S` fails with a lock error
(`lock_failure`): the API answers 503 with Retry-After, never 500.
"""

from __future__ import annotations

from collections.abc import Iterator
from contextlib import contextmanager
from datetime import UTC, datetime

from sqlalchemy import text, update
from sqlalchemy.engine import Engine
from sqlalchemy.orm import Session

from service.store.batch import driver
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
    """Keep ingest from adding to the rollups while they are rebuilt (readers go on reading). In
    ingest's order (the module's lock order): the other way round, an ingest that held
    `session_keys` and a rebuild that held `rollup_daily` each waited for the other."""
    if s.get_bind().dialect.name == "postgresql":
        s.execute(text("LOCK TABLE session_keys, install_evidence, rollup_daily, version_evidence "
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


def bound_waits(s: Session, seconds: float) -> None:
    """PostgreSQL: a lock this transaction waits for longer than `seconds` fails it (a lock error,
    503) instead of holding the request for as long as another writer (a rebuild) holds it.
    SQLite: the connection's busy timeout does the same."""
    if s.get_bind().dialect.name == "postgresql":
        # on the driver's connection: inside `batch.pipeline` it goes with the statements after it
        driver(s).execute(f"SET LOCAL lock_timeout = '{max(1, int(seconds * 1000))}ms'")


# PostgreSQL SQLSTATEs of a lock that could not be had: deadlock, lock timeout, serialisation
_LOCK_STATES = {"40P01", "55P03", "40001"}


def lock_failure(exc: BaseException) -> bool:
    """Whether a database error says only that a lock could not be had in time (try again later):
    SQLite's "database is locked" (busy), PostgreSQL's deadlock or lock timeout."""
    orig = getattr(exc, "orig", None) or exc  # SQLAlchemy's wrapper, or the driver's own (store.batch)
    state = getattr(orig, "sqlstate", None) or getattr(orig, "pgcode", None)
    if state in _LOCK_STATES:
        return True
    msg = str(orig).lower()
    return "database is locked" in msg or "database table is locked" in msg or "database is busy" in msg
