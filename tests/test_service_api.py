"""The service end to end: a real uvicorn on loopback, real SQLite and PostgreSQL, httpx."""

from __future__ import annotations

import json

import httpx
import pytest
from sqlalchemy import create_engine, func, select, text

from service.tables import SessionReport

from .servers import (
    ADMIN,
    DASH,
    HTTP,
    KEY,
    Server,
    base_env,
    served,
    session_report,
    set_settings,
)


def _count(url: str) -> int:
    engine = create_engine(url)
    with engine.connect() as c:
        n = c.execute(select(func.count()).select_from(SessionReport)).scalar_one()
    engine.dispose()
    return int(n)


def test_health_and_openapi(server: Server) -> None:
    assert HTTP.get(f"{server.url}/healthz").json() == {"status": "ok"}
    assert HTTP.get(f"{server.url}/readyz").status_code == 200
    spec = HTTP.get(f"{server.url}/openapi.json").json()
    paths = set(spec["paths"])
    assert {"/v1/settings", "/v1/analytics/sessions", "/v1/dashboard", "/v1/admin/recompute",
            "/v1/admin/gpus/{gpu}/settings"} <= paths
    assert HTTP.get(f"{server.url}/docs").status_code == 200


@pytest.mark.parametrize(
    ("gpu", "profile", "kind"),
    [
        ("Adreno (TM) 530", "adreno-530", "exact"),
        ("Adreno (TM) 950", "adreno-830", "family"),
        ("Adreno (TM) 618", "adreno-618", "exact"),
        ("Adreno (TM) 725", "adreno-620", "family"),
        ("ANGLE (Qualcomm, Adreno (TM) 640, OpenGL ES 3.2)", "adreno-640", "exact"),
        ("PowerVR Rogue GE8322", "powervr-ge8322", "exact"),
        ("Mali-G78", "mali-g78mp14", "family"),  # no core count: the smallest that ships (MP14)
        ("Mali-G76 MC6", "mali-g76-mc6-scaled", "scaled"),
        ("llvmpipe (LLVM 15.0.6, 256 bits)", "generic-gles3-low", "default"),
        ("'; DROP TABLE session_reports; --", "generic-gles3-low", "default"),
    ],
)
def test_settings_for_known_unknown_and_junk_gpus(server: Server, gpu: str, profile: str,
                                                   kind: str) -> None:
    r = HTTP.get(f"{server.url}/v1/settings", params={"gpu": gpu, "device_model": "x"})
    assert r.status_code == 200
    body = r.json()
    assert (body["profile"], body["match"]) == (profile, kind)
    assert body["tier"] in {"very-low", "low", "medium", "high", "ultra"}
    assert body["target_fps"] in (30, 60) and body["settings_version"] >= 1
    assert "render_scale" in body["knobs"] and "shadow_map" in body["knobs"]


def test_gles2_gpus_are_answered_unsupported_with_a_reason(server: Server) -> None:
    for gpu, profile in (("Mali-400 MP", "mali-utgard"), ("PowerVR SGX 544MP", "powervr-sgx544mp3"),
                         ("NVIDIA Tegra 4", "tegra-4"), ("Adreno (TM) 205", "adreno-2xx")):
        r = HTTP.get(f"{server.url}/v1/settings", params={"gpu": gpu})
        assert r.status_code == 200
        body = r.json()
        assert body["supported"] is False and body["profile"] == profile
        assert "OpenGL ES 2.0" in body["reason"]
        assert body["tier"] is None and body["knobs"] == {} and body["target_fps"] is None
        assert body["source"] == "unsupported"
    ok = HTTP.get(f"{server.url}/v1/settings", params={"gpu": "Adreno (TM) 306"}).json()
    assert ok["supported"] is True and ok["reason"] is None and ok["tier"]
    # the field is part of the documented contract
    spec = HTTP.get(f"{server.url}/openapi.json").json()
    props = spec["components"]["schemas"]["SettingsOut"]["properties"]
    assert "OpenGL ES 2.0" in props["supported"]["description"] and "reason" in props
    # an admin cannot pin settings on a GPU that cannot run the game
    r = HTTP.put(f"{server.url}/v1/admin/gpus/tegra-4/settings", headers=ADMIN,
                  json={"tier": "low", "target_fps": 30})
    assert r.status_code == 422 and "unsupported" in r.json()["detail"]


def test_a_scaled_gpu_gets_settings_of_a_gpu_no_stronger(server: Server) -> None:
    from device_profiles import get_profile, match
    from device_profiles.matching import strength

    for gpu in ("Mali-G76 MC6", "Mali-G615 MC2", "Mali-G52 MP6"):
        body = HTTP.get(f"{server.url}/v1/settings", params={"gpu": gpu}).json()
        m = match(gpu)
        assert (body["profile"], body["match"]) == (m.profile_id, "scaled")
        proxy = HTTP.get(f"{server.url}/v1/settings", params={"gpu": m.settings_profile}).json()
        assert body["tier"] == proxy["tier"] and body["settings_version"] == proxy["settings_version"]
        assert strength(get_profile(m.settings_profile)) <= strength(m.profile)  # type: ignore[arg-type]


def test_settings_endpoint_agrees_with_the_resolver_on_the_corpus(server: Server) -> None:
    """Every string of the corpus through the real server: the answer the CLI and the simulator
    give (tests/test_matching.py checks those against the same in-process resolver)."""
    from device_profiles import match

    from .test_matching import corpus

    strings = corpus()
    assert len(strings) >= 150
    with httpx.Client(base_url=server.url, timeout=30) as client:
        for gpu in strings:
            body = client.get("/v1/settings", params={"gpu": gpu}).json()
            m = match(gpu)
            assert (body["profile"], body["match"], body["via"], body["supported"],
                    body["configuration"]) == \
                (m.profile_id, m.kind, m.via, m.supported, m.configuration), gpu
            if m.supported:
                assert body["tier"] in {"very-low", "low", "medium", "high", "ultra"}, gpu
            else:
                assert body["reason"] == m.reason


def test_device_model_picks_the_configuration(server: Server) -> None:
    s8 = HTTP.get(f"{server.url}/v1/settings", params={
        "gpu": "Mali-G71", "device_model": "Samsung Galaxy S8 (Exynos 8895)"}).json()
    mate9 = HTTP.get(f"{server.url}/v1/settings", params={
        "gpu": "Mali-G71", "device_model": "Huawei Mate 9"}).json()
    unknown = HTTP.get(f"{server.url}/v1/settings", params={"gpu": "Mali-G71"}).json()
    assert (s8["profile"], s8["match"]) == ("mali-g71mp20", "exact")
    assert (mate9["profile"], mate9["match"]) == ("mali-g71mp8", "exact")
    # no core count and no device model: the smallest G71 that ships (the Exynos 7872's MP1)
    assert (unknown["profile"], unknown["match"]) == ("mali-g71-mc1-scaled", "scaled")


def test_etag_and_304(server: Server) -> None:
    r = HTTP.get(f"{server.url}/v1/settings", params={"gpu": "Adreno (TM) 630"})
    etag = r.headers["etag"]
    assert "max-age" in r.headers["cache-control"]
    again = HTTP.get(f"{server.url}/v1/settings", params={"gpu": "Adreno (TM) 630"},
                      headers={"If-None-Match": etag})
    assert again.status_code == 304 and again.content == b""
    other = HTTP.get(f"{server.url}/v1/settings", params={"gpu": "Adreno (TM) 640"},
                      headers={"If-None-Match": etag})
    assert other.status_code == 200
    for gpu in ("Adreno (TM) 640", "llvmpipe"):  # any representation exists: even the fallback
        star = HTTP.get(f"{server.url}/v1/settings", params={"gpu": gpu}, headers={"If-None-Match": "*"})
        assert star.status_code == 304 and star.headers["etag"]


@pytest.mark.both_backends
def test_ingest_is_idempotent_and_durable(server: Server) -> None:
    sv = served(server.url)
    one = HTTP.post(f"{server.url}/v1/analytics/sessions", json=session_report("s-1", sv), headers=KEY)
    assert one.status_code == 200 and one.json() == {"accepted": 1, "duplicates": []}
    batch = {"sessions": [session_report("s-1", sv), session_report("s-2", sv), session_report("s-3", sv)]}
    r = HTTP.post(f"{server.url}/v1/analytics/sessions", json=batch, headers=KEY)
    assert r.json() == {"accepted": 2, "duplicates": ["s-1"]}
    retry = HTTP.post(f"{server.url}/v1/analytics/sessions", json=batch, headers=KEY)
    assert retry.json() == {"accepted": 0, "duplicates": ["s-1", "s-2", "s-3"]}
    assert _count(server.database_url) == 3


@pytest.mark.parametrize(
    ("headers", "status"),
    [({}, 401), ({"X-Api-Key": "wrong"}, 403), ({"X-Api-Key": ""}, 401)],
)
def test_ingest_needs_a_valid_key_and_writes_nothing_without(server: Server, headers: dict,
                                                             status: int) -> None:
    r = HTTP.post(f"{server.url}/v1/analytics/sessions", json=session_report("auth-1"),
                   headers=headers)
    assert r.status_code == status
    assert _count(server.database_url) == 0


def test_second_key_is_accepted(server: Server) -> None:
    r = HTTP.post(f"{server.url}/v1/analytics/sessions", json=session_report("k2", served(server.url)),
                   headers={"X-Api-Key": "second-key"})
    assert r.status_code == 200


BAD = [
    ("malformed json", b'{"session_id": "x", ', 422),
    ("wrong types", json.dumps(session_report("t", avg_fps="fast")).encode(), 422),
    ("negative duration", json.dumps(session_report("t", duration_s=-5)).encode(), 422),
    ("fps of 1e9", json.dumps(session_report("t", avg_fps=1e9)).encode(), 422),
    ("NaN fps", json.dumps(session_report("t", avg_fps=float("nan"))).encode(), 422),
    ("unknown tier", json.dumps(session_report("t", tier="insane")).encode(), 422),
    ("bad histogram", json.dumps(session_report("t", frame_time_histogram={
        "edges_ms": [10, 5], "counts": [1, 2]})).encode(), 422),
    ("sql in id", json.dumps(session_report("x'; DROP TABLE session_reports; --")).encode(), 422),
    ("extra field", json.dumps({**session_report("t"), "admin": True}).encode(), 422),
    ("empty batch", json.dumps({"sessions": []}).encode(), 422),
    ("not an object", b"[1, 2, 3]", 422),
]


@pytest.mark.parametrize(("name", "body", "status"), BAD, ids=[b[0] for b in BAD])
def test_bad_reports_get_4xx_with_a_message(server: Server, name: str, body: bytes,
                                            status: int) -> None:
    r = HTTP.post(f"{server.url}/v1/analytics/sessions", content=body,
                   headers={**KEY, "Content-Type": "application/json"})
    assert r.status_code == status, (name, r.text)
    assert r.json()["detail"]
    assert "Traceback" not in r.text
    assert _count(server.database_url) == 0


def test_ten_megabyte_body_is_413(server: Server) -> None:
    huge = json.dumps(session_report("big", device_model="x" * 10_000_000)).encode()
    r = HTTP.post(f"{server.url}/v1/analytics/sessions", content=huge,
                   headers={**KEY, "Content-Type": "application/json"}, timeout=60)
    assert r.status_code == 413
    assert _count(server.database_url) == 0


@pytest.mark.both_backends
def test_sql_looking_gpu_strings_are_just_strings(server: Server) -> None:
    nasty = "Adreno'); DELETE FROM gpu_settings; --"
    r = HTTP.post(f"{server.url}/v1/analytics/sessions", headers=KEY,
                   json=session_report("sqli-1", served(server.url, nasty),
                                       device_model="Robert'); DROP TABLE x;--"))
    assert r.status_code == 200, r.text
    engine = create_engine(server.database_url)
    with engine.connect() as c:
        assert c.execute(text("SELECT count(*) FROM gpu_settings")).scalar_one() > 40
        stored = c.execute(select(SessionReport.gpu, SessionReport.profile_id)).one()
    engine.dispose()
    # "adreno" without a model: the conservative default (the old resolver guessed the Adreno 302)
    assert stored.gpu == nasty and stored.profile_id == "generic-gles3-low"


def test_overrides_pin_and_unpin(server: Server) -> None:
    url = f"{server.url}/v1/admin/gpus/adreno-530/settings"
    assert HTTP.put(url, json={"tier": "ultra", "target_fps": 60}).status_code == 401
    assert HTTP.put(url, json={"tier": "ultra", "target_fps": 60},
                     headers={"Authorization": "Bearer nope"}).status_code == 403
    before = HTTP.get(f"{server.url}/v1/settings", params={"gpu": "Adreno (TM) 530"}).json()
    r = HTTP.put(url, json={"tier": "ultra", "target_fps": 60, "reason": "launch event"},
                  headers=ADMIN)
    assert r.status_code == 200 and r.json()["override"] is True
    pinned = HTTP.get(f"{server.url}/v1/settings", params={"gpu": "Adreno (TM) 530"}).json()
    assert (pinned["tier"], pinned["target_fps"], pinned["match"]) == ("ultra", 60, "override")
    assert pinned["settings_version"] > before["settings_version"]
    assert HTTP.put(url, json={"tier": "bogus", "target_fps": 60}, headers=ADMIN).status_code == 422
    assert HTTP.delete(url, headers=ADMIN).status_code == 200
    back = HTTP.get(f"{server.url}/v1/settings", params={"gpu": "Adreno (TM) 530"}).json()
    assert (back["tier"], back["match"]) == (before["tier"], "exact")
    assert HTTP.delete(url, headers=ADMIN).status_code == 404
    unknown = f"{server.url}/v1/admin/gpus/llvmpipe/settings"
    assert HTTP.put(unknown, json={"tier": "low", "target_fps": 30}, headers=ADMIN).status_code == 404


def test_dashboard_after_ingest(server: Server) -> None:
    set_settings(server.database_url, "adreno-530", "high", 30)
    sv = served(server.url)
    sessions = [session_report(f"d-{i}", sv, install_id=f"inst-{i % 3}", avg_fps=25.0 + i)
                for i in range(10)]
    r = HTTP.post(f"{server.url}/v1/analytics/sessions", json={"sessions": sessions}, headers=KEY)
    assert r.status_code == 200, r.text
    assert HTTP.get(f"{server.url}/v1/dashboard").status_code == 401
    assert HTTP.get(f"{server.url}/v1/dashboard", headers={"Authorization": "Bearer no"}).status_code == 403
    d = HTTP.get(f"{server.url}/v1/dashboard", headers=DASH).json()
    assert d["totals"]["sessions"] == 10 and d["totals"]["install_days"] == 3
    g = next(x for x in d["gpus"] if x["profile"] == "adreno-530")
    # FPS statistics come from 2-FPS bins (interpolated): the median of 25..34 is 29.5, within a bin
    assert g["sessions"] == 10 and g["fps"]["median"] == pytest.approx(29.5, abs=1.0)
    assert g["fps"]["mean"] == pytest.approx(29.5)  # sums are exact
    assert g["fps"]["p10"] < g["fps"]["median"] < 35
    assert g["on_target_pct"] == pytest.approx(50.0)  # 30..34 of 25..34 are >= 30 / 1.02
    assert g["battery_drain_pct_per_h"]["mean"] == pytest.approx(24.0)
    ft = g["frame_time_ms"]  # every frame in its session's mean bucket: 28.57..40 ms
    assert 28.0 <= ft["p50"] <= ft["p90"] <= ft["p99"] <= 45.0
    assert ft["slow_frame_pct"] == pytest.approx(100.0 * sum(round((25 + i) * 900) for i in range(5))
                                                 / sum(round((25 + i) * 900) for i in range(10)), abs=0.01)
    assert g["tier"] == "high" and g["changes"] and g["changes"][0]["reason"].startswith("seed")
    assert [t["tier"] for t in d["tiers"]] == ["high"] and [t["tier"] for t in g["tiers"]] == ["high"]
    assert len(g["trend"]) == 1 and g["trend"][0]["sessions"] == 10 and g["trend"][0]["installs"] == 3
    future = HTTP.get(f"{server.url}/v1/dashboard", params={"since": "2999-01-01T00:00:00Z"},
                       headers=DASH).json()
    assert future["totals"]["sessions"] == 0
    assert HTTP.get(f"{server.url}/v1/dashboard", params={"since": "yesterday"},
                     headers=DASH).status_code == 422


def test_policy_steps_down_a_gpu_that_misses_and_records_why(server: Server) -> None:
    set_settings(server.database_url, "adreno-530", "high", 30)
    cur = served(server.url)
    misses = [session_report(f"m-{i}", cur, install_id=f"i{i}", avg_fps=24.0) for i in range(5)]
    r = HTTP.post(f"{server.url}/v1/analytics/sessions", json={"sessions": misses}, headers=KEY)
    assert r.status_code == 200, r.text
    assert HTTP.post(f"{server.url}/v1/admin/recompute").status_code == 401
    r = HTTP.post(f"{server.url}/v1/admin/recompute", headers=ADMIN).json()
    change = next(c for c in r["changed"] if c["profile"] == "adreno-530")
    assert change["from_tier"] == cur["tier"] and "missed" in change["reason"]
    after = HTTP.get(f"{server.url}/v1/settings", params={"gpu": "Adreno (TM) 530"}).json()
    assert after["settings_version"] == cur["settings_version"] + 1
    assert after["tier"] != cur["tier"]
    again = HTTP.post(f"{server.url}/v1/admin/recompute", headers=ADMIN).json()
    assert all(c["profile"] != "adreno-530" for c in again["changed"])  # new version: no data yet


def test_no_keys_means_ingest_refused_and_admin_off(database_url: str) -> None:
    from .servers import reset_database

    reset_database(database_url)
    srv = Server(database_url, base_env(FIDELITY_API_KEYS="", FIDELITY_ADMIN_TOKEN=""))
    srv.start()
    try:
        r = HTTP.post(f"{srv.url}/v1/analytics/sessions", json=session_report("n-1", served(srv.url)),
                       headers={"X-Api-Key": "anything"})
        assert r.status_code == 403 and "FIDELITY_API_KEYS" in r.json()["detail"]
        assert HTTP.post(f"{srv.url}/v1/admin/recompute", headers=ADMIN).status_code == 403
        assert _count(database_url) == 0
    finally:
        srv.stop()
