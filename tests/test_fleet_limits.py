"""The shared buckets of `service.fleet_limits` on a real PostgreSQL database, without a server:
a refused batch takes nothing (its transaction's rollback), concurrent failures from many
connections count each one, and maintenance prunes only buckets that are full again. Across two
real server processes: tests/test_service_replicas.py."""

from __future__ import annotations

from collections.abc import Iterator
from concurrent.futures import ThreadPoolExecutor

import pytest
from sqlalchemy import text
from sqlalchemy.engine import Engine

from service.config import ServiceSettings
from service.db import make_engine, session_factory, upgrade
from service.fleet_limits import SharedFailures, SharedInstalls, prune

from .servers import create_pg_database, drop_pg_database


@pytest.fixture(scope="module")
def engine() -> Iterator[Engine]:
    name, url = create_pg_database("fidelity_fleet_limits")
    upgrade(url)
    e = make_engine(url)
    try:
        yield e
    finally:
        e.dispose()
        drop_pg_database(name)


def _tokens(engine: Engine, scope: str, name: str) -> float | None:
    with engine.connect() as c:
        got = c.execute(text("SELECT tokens FROM rate_buckets WHERE scope = :s AND name = :n"),
                        {"s": scope, "n": name}).scalar()
    return None if got is None else float(got)


def test_installs_take_within_a_transaction_and_a_refusal_takes_nothing(engine: Engine) -> None:
    lim = SharedInstalls(per_h=3.6, burst=5)  # one token per 1,000 s: no refill within the test
    factory = session_factory(engine)
    with factory() as s, s.begin():
        assert lim.take(s, {"a": 3, "b": 1}) is None
    assert _tokens(engine, "install", "a") == pytest.approx(2, abs=0.01)
    with factory() as s, s.begin():
        wait = lim.take(s, {"a": 4, "b": 1})  # a has 2: short by 2 tokens, 2,000 s
        assert wait == pytest.approx(2000, rel=0.01)
        s.rollback()  # as the router does: the batch is refused whole
    assert _tokens(engine, "install", "a") == pytest.approx(2, abs=0.01)
    assert _tokens(engine, "install", "b") == pytest.approx(4, abs=0.01)  # b's token came back too
    with factory() as s, s.begin():
        assert lim.take(s, {"a": 2}) is None
        assert lim.take(s, {"a": 1}) is not None


def test_concurrent_failures_from_many_connections_each_count(engine: Engine) -> None:
    lim = SharedFailures(engine, per_s=0.001, burst=10)
    assert lim.blocked("203.0.113.9") is None  # never seen: a full bucket
    with ThreadPoolExecutor(8) as ex:
        list(ex.map(lambda _: lim.failed("203.0.113.9"), range(8)))
    assert _tokens(engine, "auth", "203.0.113.9") == pytest.approx(2, abs=0.01)
    assert lim.blocked("203.0.113.9") is None
    for _ in range(2):
        lim.failed("203.0.113.9")
    wait = lim.blocked("203.0.113.9")
    assert wait is not None and wait == pytest.approx(1000, rel=0.01)
    for _ in range(30):  # in-flight guesses counted after the check: at most a burst below zero
        lim.failed("203.0.113.9")
    assert _tokens(engine, "auth", "203.0.113.9") == pytest.approx(-10, abs=0.01)
    assert lim.blocked("203.0.113.10") is None  # another source is not held by it


def test_prune_deletes_only_buckets_full_again(engine: Engine) -> None:
    cfg = ServiceSettings(rate_install_per_h=360.0, rate_install_burst=5)  # a token per 10 s
    factory = session_factory(engine)
    with factory() as s, s.begin():
        s.execute(text("DELETE FROM rate_buckets"))  # the other tests' buckets
        SharedInstalls(cfg.rate_install_per_h, cfg.rate_install_burst).take(s, {"old": 1, "new": 5})
        s.execute(text("UPDATE rate_buckets SET at = at - interval '60 seconds' WHERE name = 'old'"))
    with factory() as s, s.begin():
        assert prune(s, cfg, 100) == 1  # old refilled; new is 5 short (50 s to go)
    assert _tokens(engine, "install", "old") is None and _tokens(engine, "install", "new") is not None


def test_installs_take_later_in_ingests_pipeline_reads_after_it(engine: Engine) -> None:
    """Sent inside `store.pipeline` (ingest's round trip) and read after it: the same answer as
    `take`, and a rollback gives the tokens back."""
    from service import store

    lim = SharedInstalls(per_h=3.6, burst=3)
    factory = session_factory(engine)
    with factory() as s, s.begin():
        with store.pipeline(s):
            read = lim.take_later(s, {"p-1": 2, "p-2": 3})
        assert read() is None
    with factory() as s, s.begin():
        with store.pipeline(s):
            read = lim.take_later(s, {"p-1": 2})  # 1 left: short by 1 token, 1,000 s
        assert read() == pytest.approx(1000, rel=0.01)
        s.rollback()
    assert _tokens(engine, "install", "p-1") == pytest.approx(1, abs=0.01)
