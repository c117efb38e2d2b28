"""Engine and sessions; migrations through Alembic (`upgrade head` on start or `fidelity db upgrade`)."""

from __future__ import annotations

from pathlib import Path

from alembic import command
from alembic.config import Config
from sqlalchemy import create_engine, event
from sqlalchemy.engine import Engine
from sqlalchemy.orm import Session, sessionmaker

MIGRATIONS = Path(__file__).with_name("migrations")


READ_ONLY = "fidelity_read_only"  # execution option of the sessions that only read (`read_only`)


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
    return create_engine(url, pool_size=10, max_overflow=20, pool_pre_ping=True)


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
