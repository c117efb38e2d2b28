"""Rollouts an attacker cannot aim, in the real service (SQLite and PostgreSQL): the settings answer
is no arm oracle (an install first seen during a rollout plays control and is not counted), it is
rate limited per source address (behind a trusted proxy, by its header), and each stage's look
samples the installs of that stage's share, not only the first stage's."""

from __future__ import annotations

import json
from collections.abc import Iterator
from itertools import count

import httpx
import pytest
from sqlalchemy import create_engine, text

from service.ratelimit import networks, source_address

from .servers import ADMIN, KEY, Server, base_env, seed_database, session_report, set_settings, warm

BURST = 40
_addr = count(1)
_HTTP = httpx.Client(timeout=30)


def _src() -> dict[str, str]:
    """A fresh client address, as the trusted proxy in front (loopback here) forwards it."""
    n = next(_addr)
    return {"X-Forwarded-For": f"198.51.{n // 250}.{n % 250 + 1}"}


@pytest.fixture(scope="module")
def srv(database_url: str) -> Iterator[Server]:
    seed_database(database_url)
    s = Server(database_url, base_env(
        FIDELITY_ROLLOUTS="true", FIDELITY_ROLLOUT_PLAN=json.dumps({"horizon_installs": 20}),
        FIDELITY_RATE_SOURCE_PER_S="0.05", FIDELITY_RATE_SOURCE_BURST=str(BURST),
        FIDELITY_TRUSTED_PROXIES="127.0.0.1/32"))
    s.start()
    try:
        yield s
    finally:
        s.stop()


def _settings(srv: Server, gpu: str, install: str) -> dict:
    r = _HTTP.get(f"{srv.url}/v1/settings", params={"gpu": gpu, "install_id": install}, headers=_src())
    assert r.status_code == 200, r.text
    return dict(r.json())


def _post(srv: Server, reports: list[dict]) -> None:
    for k in range(0, len(reports), 500):
        r = _HTTP.post(f"{srv.url}/v1/analytics/sessions", json={"sessions": reports[k:k + 500]},
                       headers=KEY, timeout=60)
        assert r.status_code == 200, r.text


def _start(srv: Server, gpu: str, plan: dict) -> dict:
    r = _HTTP.post(f"{srv.url}/v1/admin/gpus/{gpu}/rollouts", headers=ADMIN,
                   json={"tier": "ultra", "reason": "test", "plan": plan})
    assert r.status_code == 201, r.text
    return dict(r.json())


def _sample(url: str, rollout: int, arm: str, cap: int) -> list[str]:
    engine = create_engine(url)
    with engine.connect() as c:
        got = c.execute(text("SELECT install_id FROM rollout_installs WHERE rollout_id = :r AND arm = :a "
                             "ORDER BY position LIMIT :n"), {"r": rollout, "a": arm, "n": cap}).scalars().all()
    engine.dispose()
    return list(got)


def test_an_install_first_seen_during_a_rollout_plays_control_and_counts_for_nothing(srv: Server) -> None:
    """About 10,000 queries used to pick 1,000 canary ids out of invented ones; now every invented
    id is control whatever it is, and the reports it then posts (on the canary's version too, as
    one known canary install can tell) are stored but are no evidence."""
    gpu = "adreno-540"
    set_settings(srv.database_url, gpu, "high", 30)
    known = [f"known-{k:03d}" for k in range(200)]
    warm(srv.url, gpu, known)
    ro = _start(srv, gpu, {"horizon_installs": 20, "ramp": [0.3, 0.5, 1.0], "looks": [1.0]})
    answers = {i: _settings(srv, gpu, i) for i in known}
    canary = [i for i, a in answers.items() if a["rollout"]["arm"] == "canary"]
    assert 35 <= len(canary) <= 85 and all(answers[i]["tier"] == "ultra" for i in canary)
    invented = [f"invented-{k:04d}" for k in range(1000)]
    got = {i: _settings(srv, gpu, i) for i in invented}
    assert {(a["rollout"]["arm"], a["tier"]) for a in got.values()} == {("control", "high")}
    forged = answers[canary[0]]
    _post(srv, [session_report(f"{i}-f", forged, install_id=i) for i in invented[:300]]
          + [session_report(f"{i}-s", answers[i], install_id=i) for i in known])
    for arm in ("canary", "control"):
        sample = _sample(srv.database_url, ro["id"], arm, 10_000)
        assert sample and all(i.startswith("known-") for i in sample), arm


def test_the_settings_answer_is_rate_limited_per_source_address(srv: Server) -> None:
    one = {"X-Forwarded-For": "203.0.113.7"}
    codes = [_HTTP.get(f"{srv.url}/v1/settings", params={"gpu": "adreno-530"}, headers=one).status_code
             for _ in range(BURST + 5)]
    assert codes[:BURST] == [200] * BURST and codes[BURST:] == [429] * 5, codes
    r = _HTTP.get(f"{srv.url}/v1/settings", params={"gpu": "adreno-530"}, headers=one)
    assert r.status_code == 429 and int(r.headers["retry-after"]) >= 1 and "rate limit" in r.json()["detail"]
    # another player behind the same proxy is served
    other = {"X-Forwarded-For": "203.0.113.8"}
    assert _HTTP.get(f"{srv.url}/v1/settings", params={"gpu": "adreno-530"}, headers=other).status_code == 200
    # the header's left part is the client's to write: only the hop the trusted proxy added counts
    spoof = {"X-Forwarded-For": "10.9.9.9, 203.0.113.7"}
    assert _HTTP.get(f"{srv.url}/v1/settings", params={"gpu": "adreno-530"}, headers=spoof).status_code == 429


def test_the_source_address_is_the_peer_unless_the_peer_is_a_trusted_proxy() -> None:
    proxies = networks(["10.0.0.0/8", "::1"])
    # an untrusted peer: its header is ignored
    assert source_address("192.0.2.1", "203.0.113.7", proxies) == "192.0.2.1"
    assert source_address("10.1.2.3", "203.0.113.7", proxies) == "203.0.113.7"
    assert source_address("10.1.2.3", "1.1.1.1, 203.0.113.7, 10.0.0.5", proxies) == "203.0.113.7"
    assert source_address("::1", None, proxies) == "::1"
    assert source_address("10.1.2.3", "10.0.0.9", proxies) == "10.1.2.3"  # proxies all the way: the peer
    with pytest.raises(ValueError):
        networks(["not-an-address"])


@pytest.mark.both_backends
def test_each_stage_samples_the_installs_that_joined_at_it(srv: Server) -> None:
    """The canary arm's sample is full (10) at stage 1; at 50 %, installs that join the canary
    then are sampled as those of stage 1 were: they are about four fifths of the canary's installs,
    and take about that share of the sample (all of stage 1's points were below 0.1, so by the arm's
    own point nobody joining at 50 % was ever counted)."""
    gpu = "adreno-630"
    set_settings(srv.database_url, gpu, "high", 30)
    known = [f"stage-{k:03d}" for k in range(500)]
    warm(srv.url, gpu, known)
    cap = 10
    ro = _start(srv, gpu, {"horizon_installs": cap, "max_installs_per_arm": cap, "looks": [1.0],
                           "min_installs_per_arm": 5,
                           "ramp": [0.1, 0.5, 1.0]})
    first = {i: _settings(srv, gpu, i) for i in known}
    stage1 = {i for i, a in first.items() if a["rollout"]["arm"] == "canary"}
    assert len(stage1) > cap
    _post(srv, [session_report(f"{i}-1", first[i], install_id=i) for i in sorted(stage1)])
    assert set(_sample(srv.database_url, ro["id"], "canary", cap)) <= stage1
    r = _HTTP.post(f"{srv.url}/v1/admin/rollouts/{ro['id']}/promote", headers=ADMIN, json={"reason": "next"})
    assert r.status_code == 200 and r.json()["share"] == pytest.approx(0.5)
    later = {i: a for i, a in ((i, _settings(srv, gpu, i)) for i in known if i not in stage1)
             if a["rollout"]["arm"] == "canary"}
    assert len(later) > 3 * len(stage1)
    _post(srv, [session_report(f"{i}-2", a, install_id=i) for i, a in sorted(later.items())])
    sample = _sample(srv.database_url, ro["id"], "canary", cap)
    joined = sum(i in later for i in sample)
    # expected 10 x 4/5 = 8; 3 or fewer has odds under 1e-3 (hypergeometric)
    assert joined >= 4, (joined, sample)
