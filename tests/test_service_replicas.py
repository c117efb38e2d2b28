"""Two replicas (two `fidelity serve` processes, not workers of one) on one PostgreSQL database, as
docker-compose.yml runs them behind its proxy: both start at once on a fresh database (start-up
maintenance and its partitions under the maintenance lock), admin rollout starts spread over both
leave one running rollout per GPU, policy runs on both at once take turns (one runs, the other
skips) with no 5xx, and the limits hold for the pair, not for each: failed credentials split over
both are throttled at the fleet's allowance, an install's reports split over both at its one
limit (both in PostgreSQL: service.fleet_limits), and the per-source settings limit is each
replica's share of the fleet's (FIDELITY_REPLICAS=2), so the pair allows the configured burst."""

from __future__ import annotations

import threading
from collections.abc import Iterator
from concurrent.futures import ThreadPoolExecutor
from datetime import UTC, datetime, timedelta

import pytest
from sqlalchemy import text

from service.db import make_engine
from service.store.partitions import partition_days

from .servers import (
    ADMIN,
    ADMIN_TOKEN,
    HTTP,
    KEY,
    Server,
    base_env,
    create_pg_database,
    drop_pg_database,
    seed_database,
    served,
    session_report,
    set_settings,
)

# the fleet's limits (each slow enough that no token comes back during a test): failed
# credentials per source, reports per install, settings requests per source (the pair's total)
FAIL_BURST = 6
INSTALL_BURST = 5
SOURCE_BURST = 16


@pytest.fixture(scope="module")
def replicas(tmp_path_factory: pytest.TempPathFactory) -> Iterator[tuple[Server, Server]]:
    name, url = create_pg_database("fidelity_replicas")
    seed_database(url)
    env = base_env(FIDELITY_ROLLOUTS="true", FIDELITY_REPLICAS="2", FIDELITY_TRUSTED_PROXIES="127.0.0.1",
                   FIDELITY_AUTH_FAILURES_BURST=str(FAIL_BURST), FIDELITY_AUTH_FAILURES_PER_MIN="0.1",
                   FIDELITY_RATE_INSTALL_BURST=str(INSTALL_BURST), FIDELITY_RATE_INSTALL_PER_H="0.36",
                   FIDELITY_RATE_SOURCE_BURST=str(SOURCE_BURST), FIDELITY_RATE_SOURCE_PER_S="0.002")
    logs = tmp_path_factory.mktemp("replicas")
    a, b = Server(url, env, log_path=logs / "a.log"), Server(url, env, log_path=logs / "b.log")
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


def test_start_up_maintenance_on_both_at_once_fails_on_neither(replicas: tuple[Server, Server]) -> None:
    """Both replicas ran their start-up maintenance at once on a fresh database (a failure there is
    logged and the server serves on, so a ready server proves nothing): neither logged a failure,
    and the partitions from yesterday to the days ahead exist."""
    for srv in replicas:
        assert srv.log_path is not None
        log = srv.log_path.read_text()
        assert "maintenance at start failed" not in log and "Traceback" not in log, log[-2000:]
    today = datetime.now(UTC).date()
    engine = make_engine(replicas[0].database_url)
    try:
        with engine.connect() as c:
            days = set(partition_days(c))
    finally:
        engine.dispose()
    assert {today + timedelta(days=d) for d in range(-1, 8)} <= days, sorted(days)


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


def test_failed_credentials_split_over_both_replicas_are_throttled_at_the_fleet_limit(
        replicas: tuple[Server, Server]) -> None:
    """Wrong admin tokens and wrong logins from one source, alternating between the replicas:
    the fleet's burst of failures, then 429 on both (per-process buckets allowed twice as many),
    for the right token too; another source is not held back."""
    me = {"X-Forwarded-For": "198.51.100.20"}

    def attempt(k: int) -> int:
        url = replicas[k % 2].url
        if k % 3 == 2:  # the login form shares the source's allowance
            return HTTP.post(f"{url}/dashboard/login", data={"token": f"guess-{k}"}, headers=me).status_code
        wrong = {**me, "Authorization": f"Bearer guess-{k}"}
        return HTTP.get(f"{url}/v1/admin/gpus", headers=wrong).status_code

    codes = [attempt(k) for k in range(FAIL_BURST + 4)]
    assert all(c in (401, 403) for c in codes[:FAIL_BURST]), codes
    assert codes[FAIL_BURST:] == [429] * 4, codes
    for srv in replicas:
        r = HTTP.get(f"{srv.url}/v1/admin/gpus", headers={**me, "Authorization": f"Bearer {ADMIN_TOKEN}"})
        assert r.status_code == 429 and int(r.headers["retry-after"]) > 60, r.headers
    other = {"X-Forwarded-For": "198.51.100.21", "Authorization": f"Bearer {ADMIN_TOKEN}"}
    assert all(HTTP.get(f"{s.url}/v1/admin/gpus", headers=other).status_code == 200 for s in replicas)


def test_an_installs_reports_split_over_both_replicas_are_limited_once(
        replicas: tuple[Server, Server]) -> None:
    """One report per request from one install, alternating between the replicas: its burst is
    stored, then 429 on both, and the refused reports are not stored (per-process buckets took
    twice the burst); another install is not held back."""
    sv = served(replicas[0].url, gpu="Adreno (TM) 540")

    def post(k: int, install: str) -> int:
        r = HTTP.post(f"{replicas[k % 2].url}/v1/analytics/sessions", headers=KEY, timeout=30,
                      json=session_report(f"fleet-{install}-{k}", sv, install_id=install))
        assert r.status_code in (200, 429), r.text
        if r.status_code == 429:
            assert int(r.headers["retry-after"]) > 60 and "rate limit" in r.json()["detail"]
        return r.status_code

    codes = [post(k, "fleet-greedy") for k in range(INSTALL_BURST + 4)]
    assert codes == [200] * INSTALL_BURST + [429] * 4, codes
    assert post(0, "fleet-other") == 200 and post(1, "fleet-other") == 200
    engine = make_engine(replicas[0].database_url)
    try:
        with engine.connect() as c:
            stored = c.execute(text("SELECT count(*) FROM session_reports WHERE install_id = 'fleet-greedy'"))
            assert stored.scalar() == INSTALL_BURST
    finally:
        engine.dispose()


def test_settings_requests_split_over_both_replicas_get_the_fleet_burst(
        replicas: tuple[Server, Server]) -> None:
    """FIDELITY_REPLICAS=2: each replica allows half the fleet's burst, so one source's requests
    spread over both (as the proxy spreads them) get the configured burst in all, then 429 on
    both; another source is not held back."""
    me = {"X-Forwarded-For": "198.51.100.30"}

    def ask(k: int, headers: dict[str, str]) -> int:
        return HTTP.get(f"{replicas[k % 2].url}/v1/settings", params={"gpu": "adreno-530"},
                        headers=headers).status_code

    codes = [ask(k, me) for k in range(SOURCE_BURST + 4)]
    assert codes == [200] * SOURCE_BURST + [429] * 4, codes
    assert ask(0, {"X-Forwarded-For": "198.51.100.31"}) == 200
    assert ask(1, {"X-Forwarded-For": "198.51.100.31"}) == 200
