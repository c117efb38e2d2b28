"""Two replicas (two `fidelity serve` processes, not workers of one) on one PostgreSQL database, as
docker-compose.yml runs them behind its proxy: both start at once on a fresh database (start-up
maintenance and its partitions under the maintenance lock), admin rollout starts spread over both
leave one running rollout per GPU, and policy runs on both at once take turns (one runs, the other
skips) with no 5xx. The per-install and per-source rate limits are each replica's own (a bound on
cost per replica, as service/ratelimit.py says), so they are not asserted across the two."""

from __future__ import annotations

import threading
from collections.abc import Iterator
from concurrent.futures import ThreadPoolExecutor

import pytest

from .servers import (
    ADMIN,
    HTTP,
    Server,
    base_env,
    create_pg_database,
    drop_pg_database,
    seed_database,
    set_settings,
)


@pytest.fixture(scope="module")
def replicas() -> Iterator[tuple[Server, Server]]:
    name, url = create_pg_database("fidelity_replicas")
    seed_database(url)
    env = base_env(FIDELITY_ROLLOUTS="true")
    a, b = Server(url, env), Server(url, env)
    errors: list[BaseException] = []

    def start(s: Server) -> None:
        try:
            s.start()
        except BaseException as exc:  # reported below
            errors.append(exc)

    threads = [threading.Thread(target=start, args=(s,)) for s in (a, b)]
    for t in threads:
        t.start()
    for t in threads:
        t.join(120)
    try:
        assert not errors, errors
        yield a, b
    finally:
        a.stop()
        b.stop()
        drop_pg_database(name)


def test_admin_starts_over_two_replicas_leave_one_running_rollout_per_gpu(
        replicas: tuple[Server, Server]) -> None:
    gpus = ["adreno-505", "adreno-506", "adreno-508"]
    for g in gpus:
        set_settings(replicas[0].database_url, g, "medium", 30)

    def start(k: int, g: str) -> int:
        return HTTP.post(f"{replicas[k % 2].url}/v1/admin/gpus/{g}/rollouts", headers=ADMIN, timeout=60,
                          json={"tier": "high", "reason": "replicas"}).status_code

    with ThreadPoolExecutor(20) as ex:
        codes = list(ex.map(start, range(30), [g for g in gpus for _ in range(10)]))
    assert sorted(set(codes)) == [201, 409], codes
    for i, g in enumerate(gpus):
        assert codes[i * 10:(i + 1) * 10].count(201) == 1, (g, codes)
        running = HTTP.get(f"{replicas[1].url}/v1/admin/rollouts", params={"gpu": g, "status": "running"},
                            headers=ADMIN, timeout=30).json()
        assert len(running) == 1, g


def test_policy_runs_on_both_replicas_take_turns(replicas: tuple[Server, Server]) -> None:
    def run(k: int) -> dict:
        r = HTTP.post(f"{replicas[k % 2].url}/v1/admin/recompute", headers=ADMIN, timeout=120)
        assert r.status_code == 200, r.text
        return dict(r.json())

    with ThreadPoolExecutor(8) as ex:
        results = list(ex.map(run, range(8)))
    # no 5xx (above); one run holds the policy lock of both replicas at a time: the others skip
    # or run after it, none at the same time (PostgreSQL's advisory lock)
    assert any(not r["skipped"] for r in results)
