"""Acknowledged ingest survives SIGKILL: a 2xx means committed, and retries store nothing twice.

Per backend, four client threads post batches of unique session reports to a real
`fidelity serve` while the test SIGKILLs the server's whole process group twice mid-ingest and
restarts it on the same port and database. Clients retry a batch on connection errors until it
is acknowledged (ingest is idempotent on session_id). Afterwards the table must hold exactly the
acknowledged ids: none lost, none twice, none that was never sent."""

from __future__ import annotations

import threading
import time
import uuid
from collections.abc import Iterator
from dataclasses import dataclass, field

import httpx
import pytest
from sqlalchemy import create_engine, func, select

from service.tables import SessionReport

from .servers import API_KEY, Server, base_env, seed_database, served, session_report

# the backend matters to every test here (conftest.py: both_backends)
pytestmark = pytest.mark.both_backends

THREADS = 4
BATCH = 20
KILLS = 2
ACKS_BETWEEN_KILLS = 300  # reports acknowledged after each (re)start before the next kill
MAX_BATCHES_PER_THREAD = 2000  # bounds the client loops should the stop signal never come
BATCH_DEADLINE_S = 30.0  # how long one batch may take to be acknowledged, retries included
PROGRESS_DEADLINE_S = 20.0


@dataclass
class Ledger:
    """What the clients sent and what the server acknowledged, shared by the client threads."""

    lock: threading.Lock = field(default_factory=threading.Lock)
    sent: set[str] = field(default_factory=set)
    acked: set[str] = field(default_factory=set)
    transport_errors: int = 0
    server_errors: list[str] = field(default_factory=list)
    retried_batches: int = 0
    duplicates_on_retry: int = 0
    problems: list[str] = field(default_factory=list)

    def acked_count(self) -> int:
        with self.lock:
            return len(self.acked)


def _post_until_acked(client: httpx.Client, url: str, ids: list[str], ledger: Ledger, sv: dict) -> None:
    body = {"sessions": [session_report(sid, sv, install_id=f"inst-{sid[-1]}") for sid in ids]}
    with ledger.lock:
        ledger.sent.update(ids)
    deadline = time.monotonic() + BATCH_DEADLINE_S
    attempts = 0
    while time.monotonic() < deadline:
        attempts += 1
        try:
            r = client.post(url, json=body, headers={"X-Api-Key": API_KEY})
        except httpx.TransportError:  # killed mid-request, or down: the same batch again
            with ledger.lock:
                ledger.transport_errors += 1
            time.sleep(0.05)
            continue
        if r.status_code >= 500:
            with ledger.lock:
                ledger.server_errors.append(f"{r.status_code} {r.text[:200]}")
            time.sleep(0.05)
            continue
        if r.status_code != 200:
            raise AssertionError(f"batch {ids[0]}: {r.status_code} {r.text[:300]}")
        out = r.json()
        dups = out["duplicates"]
        if not set(dups) <= set(ids) or out["accepted"] + len(dups) != len(ids):
            raise AssertionError(f"batch {ids[0]}: inconsistent answer {out}")
        if attempts == 1 and dups:  # never sent before, so nothing of it can be stored yet
            raise AssertionError(f"batch {ids[0]}: first attempt reported duplicates {dups}")
        with ledger.lock:
            ledger.acked.update(ids)
            if attempts > 1:
                ledger.retried_batches += 1
                ledger.duplicates_on_retry += len(dups)
        return
    raise AssertionError(f"batch {ids[0]} not acknowledged within {BATCH_DEADLINE_S} s")


def _client(url: str, prefix: str, stop: threading.Event, ledger: Ledger, sv: dict) -> None:
    try:
        with httpx.Client(timeout=10) as client:
            for n in range(MAX_BATCHES_PER_THREAD):
                if stop.is_set():
                    return
                ids = [f"{prefix}-b{n}-{i}" for i in range(BATCH)]
                _post_until_acked(client, f"{url}/v1/analytics/sessions", ids, ledger, sv)
    except Exception as exc:
        with ledger.lock:
            ledger.problems.append(f"{prefix}: {type(exc).__name__}: {exc}")


def _wait_for_acks(ledger: Ledger, target: int, threads: list[threading.Thread]) -> None:
    deadline = time.monotonic() + PROGRESS_DEADLINE_S
    while ledger.acked_count() < target:
        assert ledger.problems == [], ledger.problems
        assert any(t.is_alive() for t in threads), "every client stopped early"
        assert time.monotonic() < deadline, f"ingest stalled at {ledger.acked_count()} of {target}"
        time.sleep(0.02)


def _restart(srv: Server) -> None:
    """Start again on the same port and database; the port may take a moment to be free."""
    if srv.proc is not None and srv.proc.stderr is not None:
        srv.proc.stderr.close()  # the killed process's pipe; start() opens a new one
    for attempt in range(20):
        try:
            srv.start()
            return
        except RuntimeError:
            if srv.proc is not None and srv.proc.poll() is None:
                srv.kill()
            if attempt == 19:
                raise
            time.sleep(0.25)


@pytest.fixture
def killable_server(database_url: str) -> Iterator[Server]:
    seed_database(database_url)
    # two uvicorn workers on PostgreSQL (both die with the group), one on SQLite
    srv = Server(database_url, base_env(), workers=2 if database_url.startswith("postgresql") else 1)
    srv.start()
    try:
        yield srv
    finally:
        srv.stop()


def _stored_ids(url: str) -> tuple[list[str], int]:
    engine = create_engine(url)
    try:
        with engine.connect() as c:
            ids = list(c.scalars(select(SessionReport.session_id)))
            count = int(c.execute(select(func.count()).select_from(SessionReport)).scalar_one())
    finally:
        engine.dispose()
    return ids, count


def test_acknowledged_reports_survive_sigkill(killable_server: Server) -> None:
    srv = killable_server
    ledger = Ledger()
    stop = threading.Event()
    run = uuid.uuid4().hex[:8]
    sv = served(srv.url)
    threads = [threading.Thread(target=_client, args=(srv.url, f"dur-{run}-t{t}", stop, ledger, sv),
                                daemon=True) for t in range(THREADS)]
    for t in threads:
        t.start()
    try:
        for _ in range(KILLS):
            _wait_for_acks(ledger, ledger.acked_count() + ACKS_BETWEEN_KILLS, threads)
            assert all(t.is_alive() for t in threads), "a client finished before the kill"
            errors_before = ledger.transport_errors
            srv.kill()  # mid-ingest: four clients are posting right now
            assert srv.proc is not None and srv.proc.returncode == -9
            time.sleep(0.3)  # down for a moment: clients see refused connections and retry
            _restart(srv)
            assert ledger.transport_errors > errors_before, "the kill went unnoticed by the clients"
        _wait_for_acks(ledger, ledger.acked_count() + ACKS_BETWEEN_KILLS, threads)
    finally:
        stop.set()
        for t in threads:
            t.join(BATCH_DEADLINE_S + 15)
    assert not any(t.is_alive() for t in threads), "a client is still running"
    assert ledger.problems == [], ledger.problems
    assert ledger.server_errors == [], ledger.server_errors[:5]
    assert ledger.retried_batches >= KILLS  # at least the batches in flight at each kill

    ids, count = _stored_ids(srv.database_url)
    stored = set(ids)
    assert len(ids) == len(stored) == count  # every row once
    assert ledger.acked <= stored, f"acknowledged but lost: {sorted(ledger.acked - stored)[:10]}"
    assert stored <= ledger.sent, f"stored but never sent: {sorted(stored - ledger.sent)[:10]}"
    assert ledger.sent == ledger.acked  # each client retried its batch until acknowledged
    assert count == len(ledger.acked) >= (KILLS + 1) * ACKS_BETWEEN_KILLS
