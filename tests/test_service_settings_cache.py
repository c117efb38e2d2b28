"""The settings cache off the request path: a request that finds it stale is answered from the
snapshot while one reload runs (stale-while-revalidate), one reload at a time, and a write through
the server is served from its next request on. The reload is made slow for real: in process, a
session factory over a real database that waits at a gate; on a real server, a PostgreSQL lock
on the settings table that the reload's query waits behind. (What it buys in tail latency is
measured by bench/service_latency.py.)"""

from __future__ import annotations

import threading
import time
from collections.abc import Iterator
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path
from typing import Any

import httpx
import psycopg
import pytest

from service import store
from service.db import make_engine, read_only, session_factory

from .servers import (
    ADMIN,
    HTTP,
    PG_ADMIN,
    Server,
    base_env,
    create_pg_database,
    drop_pg_database,
    seed_database,
)

GPU = "Adreno (TM) 530"


class GatedFactory:
    """A real session factory whose sessions wait at `gate` before they open (a slow reload), and
    that counts how many wait or read at once."""

    def __init__(self, url: str) -> None:
        self.engine = make_engine(url)
        self.real = session_factory(read_only(self.engine))
        self.gate = threading.Event()
        self.gate.set()
        self.lock = threading.Lock()
        self.inside = 0
        self.most_inside = 0
        self.entered = 0

    def __call__(self) -> Any:
        outer = self

        class _Session:
            def __enter__(self) -> Any:
                with outer.lock:
                    outer.inside += 1
                    outer.entered += 1
                    outer.most_inside = max(outer.most_inside, outer.inside)
                outer.gate.wait(60)
                self.s = outer.real()
                return self.s.__enter__()

            def __exit__(self, *exc: object) -> None:
                self.s.__exit__(*exc)
                with outer.lock:
                    outer.inside -= 1

        return _Session()


def wait_for(cond: Any, what: str) -> None:
    deadline = time.monotonic() + 30
    while not cond():
        if time.monotonic() > deadline:
            raise AssertionError(f"not within 30 s: {what}")
        time.sleep(0.01)


@pytest.fixture(scope="module")
def sqlite_url(tmp_path_factory: pytest.TempPathFactory) -> str:
    url = f"sqlite:///{tmp_path_factory.mktemp('cache') / 'service.sqlite3'}"
    seed_database(url)
    return url


def test_requests_during_a_slow_reload_get_the_snapshot_and_start_one_reload(sqlite_url: str) -> None:
    factory = GatedFactory(sqlite_url)
    cache = store.SettingsCache(factory, ttl_s=1e-6)  # type: ignore[arg-type]
    assert not cache.serves_stale()  # nothing loaded: the first request must wait for the load
    cache.ensure()
    assert cache.reloads == 1 and cache.serves_stale()
    first = cache.peek("adreno-530")
    assert first is not None
    time.sleep(0.01)
    assert cache.stale()
    factory.gate.clear()  # from here every reload waits

    def request(_: int) -> store.Current | None:
        cache.ensure()  # what every settings request and every ingest batch does first
        return cache.peek("adreno-530")

    with ThreadPoolExecutor(16) as pool:
        got = list(pool.map(request, range(200)))
    # every one answered, from the snapshot, while the reload it started is still held at the gate
    assert got == [first] * 200
    assert factory.inside == 1 and factory.entered == 2 and cache.reloads == 1
    factory.gate.set()
    wait_for(lambda: cache.reloads == 2, "the background reload swaps its snapshot in")
    assert cache.background_reloads == 1 and factory.most_inside == 1
    factory.engine.dispose()


def test_a_write_waits_for_the_running_reload_then_reads_anew(sqlite_url: str) -> None:
    factory = GatedFactory(sqlite_url)
    cache = store.SettingsCache(factory, ttl_s=1e-6)  # type: ignore[arg-type]
    cache.refresh()
    time.sleep(0.01)
    factory.gate.clear()
    assert cache.revalidate()  # a background reload, held at the gate
    assert not cache.revalidate()  # one at a time: a second is not started
    wait_for(lambda: factory.entered == 2, "the background reload reaches the gate")
    writer = threading.Thread(target=cache.invalidate)  # an admin change: its own reload after it
    writer.start()
    time.sleep(0.3)  # room for a writer that would not wait to open a session beside the reload
    assert factory.entered == 2 and writer.is_alive()  # it waits for the running reload
    factory.gate.set()
    writer.join(30)
    assert not writer.is_alive()
    assert factory.entered == 3 and factory.most_inside == 1 and cache.reloads == 3
    factory.engine.dispose()


def test_no_staleness_allowed_every_request_reloads(sqlite_url: str) -> None:
    """`FIDELITY_SETTINGS_CACHE_S=0` (the test servers): each request sees the database as it is."""
    factory = GatedFactory(sqlite_url)
    cache = store.SettingsCache(factory, ttl_s=0)  # type: ignore[arg-type]
    for n in range(1, 4):
        cache.ensure()
        assert cache.reloads == n and not cache.serves_stale()
    factory.engine.dispose()


# -- a real server ------------------------------------------------------------------------------

@pytest.fixture(scope="module")
def pg_server(tmp_path_factory: pytest.TempPathFactory) -> Iterator[tuple[Server, str]]:
    name, url = create_pg_database()
    try:
        seed_database(url)
        log = Path(tmp_path_factory.mktemp("serve")) / "serve.log"
        with Server(url, base_env(FIDELITY_SETTINGS_CACHE_S="0.2"), log_path=log) as srv:
            yield srv, name
    finally:
        drop_pg_database(name)


def test_a_real_server_answers_from_the_snapshot_while_its_one_reload_waits_on_a_lock(
        pg_server: tuple[Server, str]) -> None:
    srv, dbname = pg_server
    first = HTTP.get(f"{srv.url}/v1/settings", params={"gpu": GPU}, timeout=30)
    assert first.status_code == 200
    params = dict(p.split("=", 1) for p in PG_ADMIN.split())
    with psycopg.connect(**{**params, "dbname": dbname}) as locker:
        # every reload reads gpu_settings first: it waits here for as long as the lock is held
        locker.execute("LOCK TABLE gpu_settings IN ACCESS EXCLUSIVE MODE")
        time.sleep(0.3)  # past settings_cache_s: the next requests find the cache stale

        def get(_: int) -> httpx.Response:
            return HTTP.get(f"{srv.url}/v1/settings", params={"gpu": GPU}, timeout=30)

        with ThreadPoolExecutor(16) as pool:
            got = list(pool.map(get, range(160)))
        assert [r.status_code for r in got] == [200] * 160
        assert {r.content for r in got} == {first.content}  # the snapshot's answer
        with psycopg.connect(PG_ADMIN, autocommit=True) as admin:
            def waiting() -> list[str]:
                return [q for (q,) in admin.execute(
                    "SELECT query FROM pg_stat_activity WHERE datname = %s AND wait_event_type = 'Lock'",
                    (dbname,))]

            wait_for(lambda: len(waiting()) >= 1, "the reload waits on the lock")
            assert len(waiting()) == 1 and "gpu_settings" in waiting()[0]  # one reload, not one each
        locker.rollback()  # the lock goes; the reload finishes
    again = HTTP.get(f"{srv.url}/v1/settings", params={"gpu": GPU}, timeout=30)
    assert again.status_code == 200 and again.json()["tier"] == first.json()["tier"]


@pytest.mark.parametrize("backend", ["sqlite", "postgresql"])
def test_an_admin_pin_is_served_by_the_next_request_with_a_long_cache(
        backend: str, tmp_path: Path) -> None:
    name = None
    if backend == "sqlite":
        url = f"sqlite:///{tmp_path / 'service.sqlite3'}"
    else:
        name, url = create_pg_database()
    try:
        seed_database(url)
        with Server(url, base_env(FIDELITY_SETTINGS_CACHE_S="3600"), log_path=tmp_path / "serve.log") as srv:
            before = HTTP.get(f"{srv.url}/v1/settings", params={"gpu": GPU}, timeout=30).json()
            tier = "low" if before["tier"] != "low" else "medium"
            r = HTTP.put(f"{srv.url}/v1/admin/gpus/adreno-530/settings", headers=ADMIN, timeout=30,
                          json={"tier": tier, "target_fps": 30, "reason": "test"})
            assert r.status_code == 200, r.text
            after = HTTP.get(f"{srv.url}/v1/settings", params={"gpu": GPU}, timeout=30).json()
            assert (after["tier"], after["match"], after["target_fps"]) == (tier, "override", 30)
            assert after["settings_version"] > before["settings_version"]
            r = HTTP.delete(f"{srv.url}/v1/admin/gpus/adreno-530/settings", headers=ADMIN, timeout=30)
            assert r.status_code == 200, r.text
            back = HTTP.get(f"{srv.url}/v1/settings", params={"gpu": GPU}, timeout=30).json()
            assert back["tier"] == before["tier"] and back["match"] == before["match"]
    finally:
        if name:
            drop_pg_database(name)
