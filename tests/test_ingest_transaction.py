"""The shape of ingest's work: its transaction committed in the round trip of its last upserts
(PostgreSQL), and at most `ingest_concurrency` batches at once per worker process."""

from __future__ import annotations

import asyncio
import threading
import time
from types import SimpleNamespace
from typing import Any

import pytest
from sqlalchemy import create_engine, insert, select

from service import store
from service.db import session_factory, upgrade
from service.routers import analytics
from service.tables import Release


@pytest.mark.both_backends
def test_commit_in_pipeline_commits_before_the_session_does(database_url: str) -> None:
    """PostgreSQL: another connection sees the row as soon as the pipeline is done, before the
    session's own commit, which then has nothing to do; SQLite: the session commits as before."""
    upgrade(database_url)
    engine, other = create_engine(database_url), create_engine(database_url)
    pg = engine.dialect.name == "postgresql"
    try:
        factory = session_factory(engine)

        def seen() -> bool:
            with other.connect() as c:
                return c.execute(select(Release.app_version).where(Release.app_version == "9.9.9")).first() \
                    is not None

        with factory() as s, s.begin():
            s.execute(insert(Release).values(app_version="9.9.9"))
            with store.pipeline(s):
                store.commit_in_pipeline(s)
            assert seen() is pg
        assert seen()
    finally:
        engine.dispose()
        other.dispose()


@pytest.mark.both_backends
def test_commit_in_pipeline_refuses_changes_the_session_has_not_flushed(database_url: str) -> None:
    """An ORM change still pending would be flushed by the session's commit, after the COMMIT
    (outside the transaction and its locks): refused before anything is sent, nothing stored."""
    upgrade(database_url)
    engine = create_engine(database_url)
    try:
        factory = session_factory(engine)
        with pytest.raises(ValueError, match="not flushed"), factory() as s, s.begin():
            s.execute(insert(Release).values(app_version="8.8.8"))
            s.add(Release(app_version="8.8.9"))
            with store.pipeline(s):
                store.commit_in_pipeline(s)
        with engine.connect() as c:
            assert c.execute(select(Release.app_version).where(Release.app_version.in_(["8.8.8", "8.8.9"]))
                             ).all() == []
    finally:
        engine.dispose()


def _state(concurrency: int) -> Any:
    return SimpleNamespace(cfg=SimpleNamespace(ingest_concurrency=concurrency), ingest_slots=None)


@pytest.mark.parametrize("concurrency", [1, 2, 8])
def test_a_worker_runs_at_most_ingest_concurrency_batches_at_once(monkeypatch: pytest.MonkeyPatch,
                                                                  concurrency: int) -> None:
    """Eight batches posted at once: `ingest_concurrency` of them in threads at a time, the rest
    waiting their turn, and every one answered."""
    lock, running, most = threading.Lock(), [0], [0]

    def batch(state: Any, key: str, payload: Any) -> str:
        with lock:
            running[0] += 1
            most[0] = max(most[0], running[0])
        time.sleep(0.05)
        with lock:
            running[0] -= 1
        return payload

    monkeypatch.setattr(analytics, "ingest_batch", batch)
    state = _state(concurrency)

    async def all_at_once() -> list[Any]:
        return await asyncio.gather(*(analytics.ingest(state, "k", f"batch {i}") for i in range(8)))

    assert asyncio.run(all_at_once()) == [f"batch {i}" for i in range(8)]
    assert most[0] == concurrency
