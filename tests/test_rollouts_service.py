"""Staged rollouts in the real service (`fidelity serve` on loopback, SQLite and PostgreSQL): arms
in the settings answer, evidence from ingest, decisions at the policy run, the admin endpoints."""

from __future__ import annotations

import json
from collections.abc import Iterator

import httpx
import pytest

from .servers import (
    ADMIN,
    DASHBOARD_TOKEN,
    HTTP,
    KEY,
    Server,
    base_env,
    seed_database,
    session_report,
    set_settings,
    warm,
)

# the backend matters to every test here (conftest.py: both_backends)
pytestmark = pytest.mark.both_backends

# small enough for a test to reach a decision with a few hundred installs
PLAN = {"horizon_installs": 20, "min_installs_per_arm": 5, "looks": [1.0]}
INSTALLS = [f"inst-{i:04d}" for i in range(160)]
_HTTP = httpx.Client(timeout=30)  # keep-alive: hundreds of game starts per test


@pytest.fixture(scope="module")
def srv(database_url: str) -> Iterator[Server]:
    seed_database(database_url)
    s = Server(database_url, base_env(FIDELITY_ROLLOUTS="true", FIDELITY_ROLLOUT_PLAN=json.dumps(PLAN)))
    s.start()
    try:
        yield s
    finally:
        s.stop()


def _settings(srv: Server, gpu: str, install: str | None = None, **headers: str) -> httpx.Response:
    params = {"gpu": gpu, **({"install_id": install} if install else {})}
    return _HTTP.get(f"{srv.url}/v1/settings", params=params, headers=headers)


def _start(srv: Server, gpu: str, tier: str, known: list[str] | None = None, **extra: object) -> dict:
    """A rollout of `tier` on `gpu`, the test's installs (`known`, default INSTALLS) known to the
    service before it starts (only those are served the canary and counted)."""
    warm(srv.url, gpu, INSTALLS if known is None else known)
    r = HTTP.post(f"{srv.url}/v1/admin/gpus/{gpu}/rollouts", headers=ADMIN, timeout=30,
                   json={"tier": tier, "reason": "test", **extra})
    assert r.status_code == 201, r.text
    return dict(r.json())


def _arms(srv: Server, gpu: str) -> dict[str, dict]:
    return {i: _settings(srv, gpu, i).json() for i in INSTALLS}


def _post(srv: Server, reports: list[dict]) -> None:
    for i in range(0, len(reports), 200):
        r = HTTP.post(f"{srv.url}/v1/analytics/sessions", json={"sessions": reports[i:i + 200]},
                       headers=KEY, timeout=60)
        assert r.status_code == 200, r.text


def test_an_install_keeps_its_arm_and_each_arm_has_its_own_version_and_etag(srv: Server) -> None:
    set_settings(srv.database_url, "adreno-530", "high", 30)
    before = _settings(srv, "adreno-530", "inst-0000").json()
    assert before["rollout"] is None and before["tier"] == "high"
    ro = _start(srv, "adreno-530", "ultra")
    assert ro["status"] == "running" and ro["direction"] == "up" and ro["share"] == pytest.approx(0.1)
    assert ro["control"]["settings_version"] == before["settings_version"]
    first = {i: _settings(srv, "adreno-530", i) for i in INSTALLS}
    again = {i: _settings(srv, "adreno-530", i) for i in INSTALLS}  # the next game start
    for i in INSTALLS:
        assert first[i].json() == again[i].json() and first[i].headers["etag"] == again[i].headers["etag"]
    canary = [i for i in INSTALLS if first[i].json()["rollout"]["arm"] == "canary"]
    control = [i for i in INSTALLS if first[i].json()["rollout"]["arm"] == "control"]
    assert 5 <= len(canary) <= 30 and len(canary) + len(control) == len(INSTALLS)
    c, k = first[control[0]], first[canary[0]]
    assert c.json()["tier"] == "high" and k.json()["tier"] == "ultra"
    assert k.json()["settings_version"] == ro["canary"]["settings_version"] != c.json()["settings_version"]
    assert k.json()["rollout"] == {"id": ro["id"], "arm": "canary"} and k.json()["source"] == "rollout"
    assert c.headers["etag"] != k.headers["etag"]
    assert {first[i].headers["etag"] for i in canary} == {k.headers["etag"]}  # one body per arm
    # revalidation is per arm
    assert _settings(srv, "adreno-530", canary[0], **{"If-None-Match": k.headers["etag"]}).status_code == 304
    assert _settings(srv, "adreno-530", canary[0], **{"If-None-Match": c.headers["etag"]}).status_code == 200
    # without an install id: control
    anon = _settings(srv, "adreno-530").json()
    assert anon["tier"] == "high" and anon["rollout"] == {"id": ro["id"], "arm": "control"}
    # one rollout per GPU at a time; bad tiers and unknown GPUs are refused with a reason
    r = HTTP.post(f"{srv.url}/v1/admin/gpus/adreno-530/rollouts", headers=ADMIN,
                   json={"tier": "medium", "reason": "second"})
    assert r.status_code == 409 and "already running" in r.json()["detail"]
    r = HTTP.post(f"{srv.url}/v1/admin/gpus/adreno-540/rollouts", headers=ADMIN,
                   json={"tier": "epic", "reason": "x"})
    assert r.status_code == 422 and "unknown tier" in r.json()["detail"]
    r = HTTP.post(f"{srv.url}/v1/admin/gpus/Mali/rollouts", headers=ADMIN,
                   json={"tier": "high", "reason": "x"})
    assert r.status_code == 404
    assert HTTP.post(f"{srv.url}/v1/admin/gpus/adreno-540/rollouts",
                      json={"tier": "high", "reason": "x"}).status_code == 401
    assert HTTP.get(f"{srv.url}/v1/admin/rollouts/999999", headers=ADMIN).status_code == 404


def test_a_harmful_canary_is_reverted_and_its_installs_are_back_on_control(srv: Server) -> None:
    """Canary sessions miss the target and leave the tier (what a tier too high does): the policy
    run reverts the rollout with its statistics; at their next game start the canary installs get
    the settings in force again."""
    set_settings(srv.database_url, "adreno-540", "medium", 30)
    ro = _start(srv, "adreno-540", "ultra")
    arms = _arms(srv, "adreno-540")
    reports = []
    for i, sv in arms.items():
        if sv["rollout"]["arm"] == "canary":
            reports.append(session_report(f"{i}-s1", sv, install_id=i, avg_fps=21.0, final_tier="high"))
        else:
            reports.append(session_report(f"{i}-s1", sv, install_id=i, final_tier="medium"))
    canary = [i for i, sv in arms.items() if sv["rollout"]["arm"] == "canary"]
    # control installs that claim to have played the canary's version are no evidence for it
    forged = {**arms[canary[0]], "gpu": "Adreno (TM) 540"}
    ctrl = [i for i, sv in arms.items() if sv["rollout"]["arm"] == "control"][:10]
    reports += [session_report(f"{i}-forged", forged, install_id=i, avg_fps=21.0) for i in ctrl]
    _post(srv, reports)
    r = HTTP.post(f"{srv.url}/v1/admin/recompute", headers=ADMIN, timeout=60).json()
    mine = next(x for x in r["rollouts"] if x["rollout"] == ro["id"])
    assert mine["action"] == "revert" and mine["status"] == "reverted"
    primary = next(m for m in mine["metrics"] if m["name"] == "on_target_share")
    assert primary["control"] == 1.0 and primary["canary"] == 0.0 and primary["effect"] == -1.0
    assert primary["z_harm"] >= primary["boundary_harm"] and primary["p_harm"] < 1e-3
    assert primary["ci_high"] is not None and primary["ci_high"] < 0
    assert mine["look"]["installs_canary"] == len(canary)
    got = HTTP.get(f"{srv.url}/v1/admin/rollouts/{ro['id']}", headers=ADMIN).json()
    assert got["status"] == "reverted" and [d["action"] for d in got["decisions"]] == ["start", "revert"]
    # the share is the canary's now (nobody); the one it had is in the decisions
    assert got["share"] == 0.0 and got["decisions"][-1]["share_from"] == pytest.approx(0.1)
    listed = HTTP.get(f"{srv.url}/v1/admin/rollouts", params={"gpu": "adreno-540"}, headers=ADMIN).json()
    assert [x["share"] for x in listed if x["id"] == ro["id"]] == [0.0]
    # the primary is held the tier served (the canary held it, at 21 FPS): on target is the
    # guardrail that reverted it, by the dashboard's name
    assert got["decisions"][-1]["statistics"]["metrics"][0]["name"] == "held_tier_share"
    for i in canary:
        back = _settings(srv, "adreno-540", i).json()
        assert back["tier"] == "medium" and back["settings_version"] == ro["control"]["settings_version"]
        assert back["rollout"] is None
    dash = HTTP.get(f"{srv.url}/v1/dashboard", params={"profile": "adreno-540"},
                     headers={"Authorization": f"Bearer {DASHBOARD_TOKEN}"}).json()
    g = dash["gpus"][0]
    assert [x["id"] for x in g["rollouts"]] == [ro["id"]] and g["rollouts"][0]["latest"]["action"] == "revert"
    reasons = [c["reason"] for c in g["changes"]]
    assert any(x.startswith(f"rollout {ro['id']}: canary") for x in reasons)
    assert any(x.startswith(f"rollout {ro['id']} reverted") for x in reasons)
    assert HTTP.post(f"{srv.url}/v1/admin/rollouts/{ro['id']}/promote", headers=ADMIN,
                      json={"reason": "too late"}).status_code == 409


def test_an_arm_keeps_the_evidence_of_at_most_its_cap_of_installs(srv: Server) -> None:
    """A popular GPU fills an arm far past the horizon between two policy runs, and each run reads
    every install of the rollout: past the plan's cap, installs new to the arm are not recorded
    (160 installs report here: about 80 in the control's evidence and 48 canary, 10 kept each; a
    30 % canary, as each rollout draws its arms with a key of its own: at 10 %, 10 or fewer of 160
    would be canary in 6 % of runs)."""
    set_settings(srv.database_url, "adreno-650", "high", 30)
    ro = _start(srv, "adreno-650", "ultra", plan={"horizon_installs": 10, "min_installs_per_arm": 5,
                                                  "looks": [1.0], "max_installs_per_arm": 10,
                                                  "ramp": [0.3, 0.5, 1.0]})
    arms = _arms(srv, "adreno-650")
    assert sum(sv["rollout"]["arm"] == "canary" for sv in arms.values()) > 10
    _post(srv, [session_report(f"{i}-cap", sv, install_id=i) for i, sv in arms.items()])
    r = HTTP.post(f"{srv.url}/v1/admin/recompute", headers=ADMIN, timeout=60).json()
    mine = next(x for x in r["rollouts"] if x["rollout"] == ro["id"])
    assert mine["look"]["installs_control"] == 10 and mine["look"]["installs_canary"] == 10, mine["look"]
    too_small = HTTP.post(f"{srv.url}/v1/admin/gpus/adreno-660/rollouts", headers=ADMIN, timeout=30,
                           json={"tier": "ultra", "reason": "x",
                                 "plan": {"horizon_installs": 50, "max_installs_per_arm": 20}})
    assert too_small.status_code == 422 and "max_installs_per_arm" in too_small.text


def test_one_batch_feeds_the_rollouts_of_several_gpus_each_within_its_own_cap(srv: Server) -> None:
    """A batch holds many GPUs, hence many rollouts: ingest counts and caps the arms of all of
    them at once (one statement per step), so each rollout must still get its own installs, each
    arm capped on its own (here 6 per arm for one rollout, 10 for the other), and a retry of the
    batch adds nothing."""
    plans = {"adreno-618": 6, "adreno-620": 10}
    ros, arms = {}, {}
    for gpu, cap in plans.items():
        set_settings(srv.database_url, gpu, "high", 30)
        ros[gpu] = _start(srv, gpu, "ultra", plan={"horizon_installs": cap, "min_installs_per_arm": 5,
                                                   "looks": [1.0], "max_installs_per_arm": cap,
                                                   "ramp": [0.3, 0.5, 1.0]})  # a canary well past the cap
        arms[gpu] = _arms(srv, gpu)
        assert sum(sv["rollout"]["arm"] == "canary" for sv in arms[gpu].values()) > cap
    batch = [session_report(f"{gpu}-{i}-multi", sv, install_id=i)
             for i in INSTALLS for gpu, sv in ((g, arms[g][i]) for g in plans)]  # the GPUs interleaved
    _post(srv, batch)
    _post(srv, batch)  # duplicates: nothing more
    r = HTTP.post(f"{srv.url}/v1/admin/recompute", headers=ADMIN, timeout=60).json()
    for gpu, cap in plans.items():
        look = next(x for x in r["rollouts"] if x["rollout"] == ros[gpu]["id"])["look"]
        assert look["installs_control"] == cap and look["installs_canary"] == cap, (gpu, look)


def test_invented_installs_buy_no_place_in_an_arms_evidence(srv: Server, database_url: str) -> None:
    """The attack on a rollout with the public ingest key: invent installs and spray reports of
    both arms' versions (each counts only for the arm its install is really in), the canary's on
    target and the control's missing, to push a tier two steps too high to everyone. Before keyed
    points and lowest-point samples, 200 invented installs posted at the rollout's start filled
    both arms' samples first and promoted it; ids ground offline for low points would own a
    lowest-point sample outright; later, keyed points gave them about their share of the sample
    (a quarter). Now installs first seen during the rollout play control and count for nothing:
    the 600 honest installs, known before it started and whose canary misses, decide alone."""
    from sqlalchemy import create_engine, text

    from service.rollouts import assign

    gpu, cap = "adreno-612", 20
    set_settings(srv.database_url, gpu, "medium", 30)
    players = [f"player-{k:04d}" for k in range(600)]
    ro = _start(srv, gpu, "ultra", known=players, plan={"horizon_installs": cap, "min_installs_per_arm": 5,
                                                        "looks": [1.0], "max_installs_per_arm": cap})
    honest = {i: _settings(srv, gpu, i).json() for i in players}
    served = {sv["rollout"]["arm"]: sv for sv in honest.values()}
    evil = sorted((f"evil-{k}" for k in range(20_000)), key=lambda i: assign.position(i, gpu, ro["id"]))[:200]
    attack = [r for i in evil for r in (
        session_report(f"{i}-c", served["canary"], install_id=i, final_tier="ultra"),
        session_report(f"{i}-k", served["control"], install_id=i, avg_fps=18.0, final_tier="low"))]
    _post(srv, attack)  # first, as at a rollout's start
    _post(srv, [session_report(f"{i}-h", sv, install_id=i, avg_fps=21.0, final_tier="high")
                if sv["rollout"]["arm"] == "canary" else session_report(f"{i}-h", sv, install_id=i)
                for i, sv in honest.items()])
    engine = create_engine(database_url)
    with engine.connect() as c:
        for arm in ("canary", "control"):
            sample = c.execute(text(
                "SELECT install_id FROM rollout_installs WHERE rollout_id = :r AND arm = :a "
                "ORDER BY position LIMIT :n"), {"r": ro["id"], "a": arm, "n": cap}).scalars().all()
            assert len(sample) == cap
            # installs first seen during the rollout are not counted at all (they play control)
            assert not any(i.startswith("evil-") for i in sample), (arm, sample)
    engine.dispose()
    r = HTTP.post(f"{srv.url}/v1/admin/recompute", headers=ADMIN, timeout=60).json()
    mine = next(x for x in r["rollouts"] if x["rollout"] == ro["id"])
    assert mine["action"] != "promote" and mine["status"] != "promoted", mine
    assert _settings(srv, gpu).json()["tier"] == "medium"


def test_the_policy_stages_its_step_and_an_admin_promotes_it(srv: Server) -> None:
    """Control installs of adreno-630 miss: the policy's step down becomes a rollout (the settings
    in force stay); an admin promotes it by hand, to 50 % and then to everyone."""
    v0 = set_settings(srv.database_url, "adreno-630", "ultra", 60)
    cur = _settings(srv, "adreno-630").json()
    warm(srv.url, "adreno-630", INSTALLS)  # known before the policy's rollout starts
    misses = [session_report(f"m{i}", cur, install_id=f"pol-{i}", avg_fps=40.0) for i in range(6)]
    _post(srv, misses)
    r = HTTP.post(f"{srv.url}/v1/admin/recompute", headers=ADMIN, timeout=60).json()
    started = next(c for c in r["changed"] if c["profile"] == "adreno-630")
    assert started["reason"].startswith("rollout ") and "step down" in started["reason"]
    assert started["to_tier"] == "high"
    assert _settings(srv, "adreno-630").json()["settings_version"] == v0  # nothing applied yet
    ro = next(x for x in HTTP.get(f"{srv.url}/v1/admin/rollouts", params={"gpu": "adreno-630"},
                                   headers=ADMIN).json())
    assert ro["source"] == "policy" and ro["direction"] == "down" and ro["status"] == "running"
    # the recompute answer says which change started which rollout (its canary's version)
    assert started["rollout"] == ro["id"] and started["version"] == ro["canary"]["settings_version"]
    r = HTTP.post(f"{srv.url}/v1/admin/rollouts/{ro['id']}/promote", headers=ADMIN, json={"reason": "ok"})
    assert r.status_code == 200 and r.json()["share"] == pytest.approx(0.5)
    arms = [_settings(srv, "adreno-630", i).json()["rollout"]["arm"] for i in INSTALLS]
    assert 0.35 < arms.count("canary") / len(arms) < 0.65
    r = HTTP.post(f"{srv.url}/v1/admin/rollouts/{ro['id']}/promote", headers=ADMIN, json={"reason": "all"})
    assert r.json()["status"] == "promoted" and r.json()["share"] == 1.0
    after = _settings(srv, "adreno-630", "pol-0").json()
    assert after["tier"] == "high" and after["rollout"] is None and after["settings_version"] > v0
    hist = HTTP.get(f"{srv.url}/v1/dashboard", params={"profile": "adreno-630"},
                     headers={"Authorization": f"Bearer {DASHBOARD_TOKEN}"}).json()["gpus"][0]["changes"]
    assert hist[-1]["reason"].startswith("step down") and f"rollout {ro['id']} promoted" in hist[-1]["reason"]


def test_a_pin_is_forced_past_the_rollout(srv: Server) -> None:
    set_settings(srv.database_url, "adreno-640", "high", 60)
    ro = _start(srv, "adreno-640", "ultra")
    r = HTTP.put(f"{srv.url}/v1/admin/gpus/adreno-640/settings", headers=ADMIN,
                  json={"tier": "low", "target_fps": 30, "reason": "hotfix"})
    assert r.status_code == 200
    got = HTTP.get(f"{srv.url}/v1/admin/rollouts/{ro['id']}", headers=ADMIN).json()
    assert got["status"] == "aborted" and "pinned" in got["decisions"][-1]["reason"]
    assert got["share"] == 0.0 and got["decisions"][-1]["share_from"] == pytest.approx(0.1)
    for i in INSTALLS[:30]:
        sv = _settings(srv, "adreno-640", i).json()
        assert sv["tier"] == "low" and sv["rollout"] is None
    hist = HTTP.get(f"{srv.url}/v1/dashboard", params={"profile": "adreno-640"},
                     headers={"Authorization": f"Bearer {DASHBOARD_TOKEN}"}).json()["gpus"][0]["changes"]
    assert any("forced: no rollout" in c["reason"] for c in hist)
