"""Engine and sessions; migrations through Alembic (`upgrade head` on start or `fidelity db upgrade`)."""

from __future__ import annotations

import select
import time
from pathlib import Path
from typing import Any

from alembic import command
from alembic.config import Config
from sqlalchemy import create_engine, event, exc
from sqlalchemy.engine import Engine
from sqlalchemy.orm import Session, sessionmaker

MIGRATIONS = Path(__file__).with_name("migrations")


READ_ONLY = "fidelity_read_only"  # execution option of the sessions that only read (`read_only`)
PING_AFTER_IDLE_S = 10.0  # a pooled PostgreSQL connection idle longer is pinged before it is used
RECYCLE_S = 1800  # and one older is replaced


def make_engine(url: str, lock_timeout_s: float = 30.0) -> Engine:
    """SQLite: every transaction but a read-only one (`read_only`) begins with BEGIN IMMEDIATE,
    taking the database's write lock at once: pysqlite's own BEGIN is deferred to the first write,
    so a transaction's reads (a rollout's status, the next settings version) could be of a state
    another writer was about to change, and SQLite ignores FOR UPDATE. A writer waits at most
    `lock_timeout_s` for the lock (then OperationalError: the API answers 503 with Retry-After).
    PostgreSQL: row locks in the documented order (`service.store.locks`)."""
    if url.startswith("sqlite"):
        engine = create_engine(url, connect_args={"check_same_thread": False, "timeout": lock_timeout_s})

        @event.listens_for(engine, "connect")
        def _pragmas(dbapi_conn, _record):  # type: ignore[no-untyped-def]
            cur = dbapi_conn.cursor()
            # WAL: readers do not block the writer; NORMAL sync survives a killed process
            cur.execute("PRAGMA journal_mode=WAL")
            cur.execute("PRAGMA synchronous=NORMAL")
            cur.execute(f"PRAGMA busy_timeout={int(lock_timeout_s * 1000)}")
            cur.close()
            dbapi_conn.isolation_level = None  # the driver begins nothing: `_begin` does

        @event.listens_for(engine, "begin")
        def _begin(conn):  # type: ignore[no-untyped-def]
            conn.exec_driver_sql("BEGIN" if conn.get_execution_options().get(READ_ONLY) else "BEGIN IMMEDIATE")

        return engine
    engine = create_engine(url, pool_size=10, max_overflow=20, pool_recycle=RECYCLE_S)
    _check_on_checkout(engine)
    return engine


def _check_on_checkout(engine: Engine) -> None:
    """A pooled PostgreSQL connection is checked when it is taken from the pool, without the round
    trip of SQLAlchemy's pre-ping (a `SELECT 1` per request: one of ingest's five round trips, and
    its CPU on both ends). A connection the server closed (a restart, pg_terminate_backend, an
    idle timeout) has something to read: its termination notice, or the end of the stream; a live
    idle one has nothing (the service LISTENs to nothing), so a readable socket, or one idle for
    `PING_AFTER_IDLE_S` (a peer gone without a word), is pinged first, and one that fails is
    replaced (the pool tries again with a fresh connection)."""

    @event.listens_for(engine, "checkin")
    def _idle_from(_dbapi_conn: Any, record: Any) -> None:
        record.info["idle_from"] = time.monotonic()

    @event.listens_for(engine, "checkout")
    def _alive(dbapi_conn: Any, record: Any, _proxy: Any) -> None:
        since = record.info.pop("idle_from", None)
        if dbapi_conn.closed or dbapi_conn.broken:
            raise exc.DisconnectionError("connection closed")
        # poll, not select: a busy server's descriptors pass select's FD_SETSIZE (1024)
        poller = select.poll()
        poller.register(dbapi_conn.fileno(), select.POLLIN)
        readable = bool(poller.poll(0))
        if readable or (since is not None and time.monotonic() - since > PING_AFTER_IDLE_S):
            try:
                dbapi_conn.execute("SELECT 1")
                dbapi_conn.rollback()
            except Exception as e:  # the driver's error: this connection is gone, not the database
                raise exc.DisconnectionError(f"connection failed its ping: {e}") from e


def read_only(engine: Engine) -> Engine:
    """The same engine (and pool) for transactions that only read: on SQLite they begin deferred
    and so never wait for the write lock (WAL: a reader sees the last commit)."""
    return engine.execution_options(**{READ_ONLY: True})


def session_factory(engine: Engine) -> sessionmaker[Session]:
    return sessionmaker(engine, expire_on_commit=False)


def alembic_config(url: str) -> Config:
    cfg = Config()
    cfg.set_main_option("script_location", str(MIGRATIONS))
    cfg.set_main_option("sqlalchemy.url", url.replace("%", "%%"))
    return cfg


def upgrade(url: str) -> None:
    command.upgrade(alembic_config(url), "head")
