"""One writer at a time, on both backends, in the real service: concurrent admin starts leave one
running rollout per GPU and no 5xx; a promote racing an abort ends in one consistent state; a pin
racing a policy run neither deadlocks nor answers 500; a rebuild under ingest succeeds, and ingest
that cannot get its locks in time answers 503 with Retry-After; N makers of the day's partitions on
a fresh database all succeed; a policy run that loses one GPU to an admin's start keeps the others."""

from __future__ import annotations

import json
import threading
import time
from collections.abc import Iterator
from concurrent.futures import ThreadPoolExecutor

import httpx
import pytest

from service.config import ServiceSettings
from service.db import make_engine, session_factory

from .servers import ADMIN, HTTP, KEY, Server, base_env, seed_database, session_report, set_settings

# the backend matters to every test here (conftest.py: both_backends)
pytestmark = pytest.mark.both_backends

LOCK_TIMEOUT_S = 2.0
# a step up that shows no harm is promoted to everyone at its one look (no minimum days)
PLAN = {"horizon_installs": 20, "min_installs_per_arm": 5, "looks": [1.0], "ramp": [0.1, 1.0],
        "min_days": 0.0}


@pytest.fixture(scope="module")
def srv(database_url: str) -> Iterator[Server]:
    seed_database(database_url)
    s = Server(database_url, base_env(FIDELITY_ROLLOUTS="true", FIDELITY_ROLLOUT_PLAN=json.dumps(PLAN),
                                      FIDELITY_DB_LOCK_TIMEOUT_S=str(LOCK_TIMEOUT_S)))
    s.start()
    try:
        yield s
    finally:
        s.stop()


def _cfg(url: str) -> ServiceSettings:
    return ServiceSettings(database_url=url, rollouts=True, rollout_plan=json.dumps(PLAN),
                           policy_min_installs=4, policy_cooldown_s=0, arm_secret="test-arm-secret")


def _running(srv: Server, gpu: str) -> list[dict]:
    return [r for r in HTTP.get(f"{srv.url}/v1/admin/rollouts", params={"gpu": gpu, "status": "running"},
                                 headers=ADMIN, timeout=30).json()]


def _post(srv: Server, reports: list[dict], timeout: float = 60) -> httpx.Response:
    return HTTP.post(f"{srv.url}/v1/analytics/sessions", json={"sessions": reports}, headers=KEY,
                      timeout=timeout)


def test_concurrent_admin_starts_leave_one_running_rollout_per_gpu_and_no_5xx(srv: Server) -> None:
    gpus = ["adreno-505", "adreno-506", "adreno-508"]
    for g in gpus:
        set_settings(srv.database_url, g, "medium", 30)

    def start(g: str) -> int:
        return HTTP.post(f"{srv.url}/v1/admin/gpus/{g}/rollouts", headers=ADMIN, timeout=60,
                          json={"tier": "high", "reason": "race"}).status_code

    with ThreadPoolExecutor(30) as ex:
        codes = list(ex.map(start, [g for g in gpus for _ in range(10)]))
    assert sorted(set(codes)) == [201, 409], codes
    for i, g in enumerate(gpus):
        assert codes[i * 10:(i + 1) * 10].count(201) == 1, (g, codes)
        assert len(_running(srv, g)) == 1, g


def test_a_promote_racing_an_abort_ends_in_one_consistent_state(srv: Server) -> None:
    """Ten races: exactly one of the two wins, and what everyone is served matches the status
    (promoted: the canary's tier; aborted: the control's)."""
    outcomes = []
    for k in range(10):
        set_settings(srv.database_url, "adreno-512", "medium", 30, reason=f"race {k}")
        ro = HTTP.post(f"{srv.url}/v1/admin/gpus/adreno-512/rollouts", headers=ADMIN, timeout=30,
                        json={"tier": "high", "reason": "race"}).json()
        go = threading.Barrier(2)

        def act(action: str, body: dict, rid: int = ro["id"], go: threading.Barrier = go) -> int:
            go.wait()
            return HTTP.post(f"{srv.url}/v1/admin/rollouts/{rid}/{action}", headers=ADMIN, json=body,
                              timeout=60).status_code

        with ThreadPoolExecutor(2) as ex:
            p = ex.submit(act, "promote", {"reason": "race", "share": 1.0})
            a = ex.submit(act, "abort", {"reason": "race"})
            codes = sorted([p.result(), a.result()])
        assert codes == [200, 409], codes
        got = HTTP.get(f"{srv.url}/v1/admin/rollouts/{ro['id']}", headers=ADMIN, timeout=30).json()
        served = HTTP.get(f"{srv.url}/v1/settings", params={"gpu": "adreno-512", "install_id": "x"},
                           timeout=30).json()
        assert got["status"] in ("promoted", "aborted")
        assert served["tier"] == ("high" if got["status"] == "promoted" else "medium"), (got["status"], served)
        outcomes.append(got["status"])
    assert len(outcomes) == 10


def _on_target_everywhere(srv: Server, gpu: str, installs: int = 120) -> list[dict]:
    reports = []
    for i in range(installs):
        sv = HTTP.get(f"{srv.url}/v1/settings", params={"gpu": gpu, "install_id": f"{gpu}-{i}"},
                       timeout=30).json()
        reports.append(session_report(f"{gpu}-{i}-s", sv, install_id=f"{gpu}-{i}"))
    return reports


def test_a_pin_racing_a_policy_run_neither_deadlocks_nor_answers_500(srv: Server) -> None:
    """The policy run locks the running rollouts, then promotes each (a settings change); pins of
    the same GPUs at the same moment lock the rollout and then the settings too (the other way
    round, one of the two was killed as a deadlock on PostgreSQL). Whatever the order, the pin is
    what everyone gets afterwards."""
    gpus = ["adreno-610", "adreno-612", "adreno-616", "adreno-618"]
    for g in gpus:
        set_settings(srv.database_url, g, "medium", 30)
        assert HTTP.post(f"{srv.url}/v1/admin/gpus/{g}/rollouts", headers=ADMIN, timeout=30,
                          json={"tier": "high", "reason": "race"}).status_code == 201
    reports = [r for g in gpus for r in _on_target_everywhere(srv, g)]
    assert _post(srv, reports).status_code == 200
    go = threading.Barrier(1 + len(gpus) + 1)

    def recompute() -> int:
        go.wait()
        return HTTP.post(f"{srv.url}/v1/admin/recompute", headers=ADMIN, timeout=120).status_code

    def pin(g: str) -> int:
        go.wait()
        return HTTP.put(f"{srv.url}/v1/admin/gpus/{g}/settings", headers=ADMIN, timeout=120,
                         json={"tier": "low", "target_fps": 30, "reason": "race"}).status_code

    with ThreadPoolExecutor(len(gpus) + 2) as ex:
        futs = [ex.submit(recompute), ex.submit(recompute)] + [ex.submit(pin, g) for g in gpus]
        codes = [f.result() for f in futs]
    assert codes == [200] * len(codes), codes
    for g in gpus:
        assert HTTP.get(f"{srv.url}/v1/settings", params={"gpu": g}, timeout=30).json()["tier"] == "low"
        assert _running(srv, g) == []


def test_rebuild_under_ingest_succeeds_and_ingest_past_the_lock_timeout_is_503(srv: Server) -> None:
    from service.ladder import TierLadder
    from service.rollups import rebuild
    from simulator.workload import game_workload

    set_settings(srv.database_url, "adreno-620", "medium", 30)
    cfg = _cfg(srv.database_url)
    ladder = TierLadder.from_workload(game_workload(cfg.workload))
    engine = make_engine(srv.database_url)
    factory = session_factory(engine)
    base = _on_target_everywhere(srv, "adreno-620", 200)
    try:
        assert _post(srv, base[:100]).status_code == 200
        # a rebuild while ingest goes on: both succeed (PostgreSQL: the same lock order)
        done: list[object] = []

        def rebuilds() -> None:
            for _ in range(3):
                with factory() as s, s.begin():
                    done.append(rebuild(s, ladder, cfg))

        t = threading.Thread(target=rebuilds)
        t.start()
        batches = [base[100 + 10 * k:110 + 10 * k] for k in range(10)]
        with ThreadPoolExecutor(4) as ex:
            codes = list(ex.map(lambda b: _post(srv, b).status_code, batches))
        t.join(120)
        assert len(done) == 3, done
        # PostgreSQL: ingest and the rebuild take their locks in one order, so both go through.
        # SQLite has one writer: a batch that waited past the lock timeout behind a rebuild (a
        # loaded machine makes one slow) is a 503, never a 500, and its retry is stored
        if "postgresql" in srv.database_url:
            assert codes == [200] * 10, codes
        assert set(codes) <= {200, 503}, codes
        for b, c in zip(batches, codes, strict=True):
            if c == 503:
                r = _post(srv, b)
                assert r.status_code == 200 and r.json()["accepted"] == len(b), r.text
        # a rebuild that holds its locks past ingest's lock timeout: 503 with Retry-After, stored nothing
        held = threading.Event()

        def slow_rebuild() -> None:
            with factory() as s, s.begin():
                rebuild(s, ladder, cfg)
                held.set()
                time.sleep(LOCK_TIMEOUT_S + 1.5)

        t = threading.Thread(target=slow_rebuild)
        t.start()
        held.wait(60)
        late = [session_report("late-s", base[0], install_id="late-install")]
        r = _post(srv, late)
        t.join(60)
        assert r.status_code == 503, r.text
        assert int(r.headers["retry-after"]) >= 1 and "try again" in r.json()["detail"]
        r = _post(srv, late)  # the retry, once the lock is free: stored
        assert r.status_code == 200 and r.json()["accepted"] == 1, r.text
    finally:
        engine.dispose()


def test_a_policy_run_that_loses_one_gpu_to_an_admin_start_keeps_the_others(srv: Server) -> None:
    """Both GPUs' installs miss: the policy wants a step down for each. An admin starts a rollout
    of one of them in a transaction still open when the run gets there: the run waits for it,
    loses that GPU (the database's one running rollout per GPU) and still starts the other's."""
    from service import store
    from service.ladder import TierLadder
    from service.policy import recompute
    from service.rollouts import lifecycle
    from simulator.workload import game_workload

    mine, other = "adreno-650", "adreno-660"
    for g in (mine, other):
        set_settings(srv.database_url, g, "ultra", 60)
        sv = HTTP.get(f"{srv.url}/v1/settings", params={"gpu": g}, timeout=30).json()
        assert _post(srv, [session_report(f"{g}-m{i}", sv, install_id=f"{g}-pol-{i}", avg_fps=40.0)
                           for i in range(6)]).status_code == 200
    cfg = _cfg(srv.database_url)
    ladder = TierLadder.from_workload(game_workload(cfg.workload))
    engine = make_engine(srv.database_url)
    factory = session_factory(engine)
    begun = threading.Event()

    def admin_start() -> None:
        with factory() as s, s.begin():
            store.write_lock(s)
            cur = store.current(s, mine)
            assert cur is not None
            lifecycle.start(s, cur, "*", "low", cur.target_fps, ladder, source="admin", reason="admin: race",
                            plan=lifecycle.default_plan(cfg))
            begun.set()
            time.sleep(1.0)

    try:
        t = threading.Thread(target=admin_start)
        t.start()
        begun.wait(30)
        with factory() as s, s.begin():
            done = recompute(s, cfg, ladder)
        t.join(30)
        assert done is not None
        _, changes = done
        assert {c.profile_id for c in changes} >= {other} and mine not in {c.profile_id for c in changes}
        ran = {r["source"] for r in _running(srv, mine)}
        assert ran == {"admin"}, ran
        assert [r["source"] for r in _running(srv, other)] == ["policy"]
    finally:
        engine.dispose()


def test_makers_of_the_days_partitions_on_a_fresh_database_all_succeed() -> None:
    """N workers (here: threads, each with its own engine) run their start-up maintenance at once
    on a fresh PostgreSQL database: every one returns, the partitions exist once."""
    from service.db import upgrade
    from service.retention import maintain
    from service.store.partitions import partition_days

    from .servers import create_pg_database, drop_pg_database

    name, url = create_pg_database("fidelity_parts")
    try:
        upgrade(url)
        cfg = ServiceSettings(database_url=url)
        engines = [make_engine(url) for _ in range(6)]
        go = threading.Barrier(len(engines))

        def one(e):  # type: ignore[no-untyped-def]
            go.wait()
            return maintain(e, session_factory(e), cfg)

        with ThreadPoolExecutor(len(engines)) as ex:
            results = list(ex.map(one, engines))
        made = sorted(d for r in results for d in r.created)
        with engines[0].connect() as c:
            days = partition_days(c)
        assert len(made) == len(set(made)) and set(made) <= set(days)
        assert len(days) >= cfg.partitions_ahead_days + 1
        for e in engines:
            e.dispose()
    finally:
        drop_pg_database(name)
