"""The PostgreSQL pool's checks at checkout (service.db): no ping per request, yet a connection the
server closed, or one idle too long, is never handed out to fail its first statement."""

from __future__ import annotations

import time

import psycopg
import pytest
from sqlalchemy import text

from service import db
from service.testing import PG_ADMIN, create_pg_database, drop_pg_database


@pytest.fixture
def pg_url() -> object:
    name, url = create_pg_database("fidelity_pool")
    try:
        yield name, url
    finally:
        drop_pg_database(name)


def _pid(engine: object) -> int:
    with engine.connect() as c:  # type: ignore[attr-defined]
        return int(c.execute(text("SELECT pg_backend_pid()")).scalar_one())


@pytest.fixture
def pings(monkeypatch: pytest.MonkeyPatch) -> list[int]:
    """The pings sent at checkout (the check's `SELECT 1` on the driver's connection), by pid."""
    seen: list[int] = []
    orig = psycopg.Connection.execute

    def counting(self: psycopg.Connection, query: object, *a: object, **k: object) -> object:
        if query == "SELECT 1":
            seen.append(self.info.backend_pid)
        return orig(self, query, *a, **k)

    monkeypatch.setattr(psycopg.Connection, "execute", counting)
    return seen


def test_hot_connection_is_not_pinged_and_a_terminated_one_is_replaced(
        pg_url: tuple[str, str], pings: list[int]) -> None:
    _, url = pg_url
    engine = db.make_engine(url)
    try:
        first = _pid(engine)
        assert _pid(engine) == first  # the same pooled connection, taken at once: no ping
        assert pings == []
        with psycopg.connect(PG_ADMIN, autocommit=True) as admin:
            assert admin.execute("SELECT pg_terminate_backend(%s)", (first,)).fetchone() == (True,)
            for _ in range(100):  # until the backend is gone
                if not admin.execute("SELECT 1 FROM pg_stat_activity WHERE pid = %s", (first,)).fetchall():
                    break
                time.sleep(0.05)
        second = _pid(engine)  # no error: the dead connection was replaced at checkout
        assert second != first
        assert pings == [first]  # its socket had the server's goodbye to read: pinged, failed
    finally:
        engine.dispose()


def test_idle_connection_is_pinged(pg_url: tuple[str, str], monkeypatch: pytest.MonkeyPatch,
                                   pings: list[int]) -> None:
    _, url = pg_url
    monkeypatch.setattr(db, "PING_AFTER_IDLE_S", 0.0)
    engine = db.make_engine(url)
    try:
        pid = _pid(engine)
        time.sleep(0.01)
        with engine.connect() as c:
            live = c.connection.driver_connection
            assert live.info.backend_pid == pid  # pinged and alive: the same connection kept
            assert c.execute(text("SELECT 2")).scalar_one() == 2
        assert pings == [pid]
    finally:
        engine.dispose()


def test_a_connection_past_select_s_descriptor_limit_is_checked(pg_url: tuple[str, str]) -> None:
    """A busy server holds thousands of sockets: a database connection whose descriptor is past
    1024 (select's FD_SETSIZE) is checked at checkout like any other (select() raised ValueError)."""
    import os
    import resource

    soft, hard = resource.getrlimit(resource.RLIMIT_NOFILE)
    if hard != resource.RLIM_INFINITY and hard < 1200:
        pytest.fail(f"this machine allows {hard} descriptors: the test needs 1200")  # no silent skip
    resource.setrlimit(resource.RLIMIT_NOFILE, (max(soft, 1200), hard))
    fillers = [os.open(os.devnull, os.O_RDONLY) for _ in range(1100)]
    _, url = pg_url
    engine = db.make_engine(url)
    try:
        with engine.connect() as c:
            assert c.connection.driver_connection.fileno() > 1024
        assert _pid(engine) > 0  # the pooled connection's second checkout: checked, no ValueError
    finally:
        engine.dispose()
        for fd in fillers:
            os.close(fd)
        resource.setrlimit(resource.RLIMIT_NOFILE, (soft, hard))
