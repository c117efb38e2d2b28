"""Access and releases on a real server: the dashboard's read token, admin paths that name a GPU
exactly, settings pinned and learned per release, the header limits, `since` in UTC."""

from __future__ import annotations

import socket
import time
from collections.abc import Iterator
from datetime import UTC, datetime, timedelta, timezone

import pytest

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


def test_the_dashboard_needs_a_read_token(server: Server) -> None:
    url = f"{server.url}/v1/dashboard"
    r = HTTP.get(url)
    assert r.status_code == 401 and r.headers["www-authenticate"] == "Bearer"
    assert HTTP.get(url, headers={"Authorization": "Bearer guess"}).status_code == 403
    assert HTTP.get(url, headers=DASH).status_code == 200
    assert HTTP.get(url, headers=ADMIN).status_code == 200  # the admin token reads it too
    # ... but the read token is no admin token
    assert HTTP.post(f"{server.url}/v1/admin/recompute", headers=DASH).status_code == 403


@pytest.mark.parametrize(("gpu", "status"), [
    ("Mali", 404),  # a family: it used to pin whichever Mali profile the rules picked
    ("Adreno (TM) 950", 404),  # an unknown model of a known family
    ("llvmpipe", 404),  # the fallback
    ("Adreno (TM) 530", 200),  # a GL string that names a profile exactly
    ("mali-g52mp1", 200),  # a profile id
])
def test_admin_paths_match_a_gpu_exactly(server: Server, gpu: str, status: int) -> None:
    r = HTTP.put(f"{server.url}/v1/admin/gpus/{gpu}/settings", headers=ADMIN,
                  json={"tier": "low", "target_fps": 30})
    assert r.status_code == status, r.text
    if status == 404:
        assert "exactly" in r.json()["detail"]


def test_settings_pinned_per_release(server: Server) -> None:
    gpu = "Adreno (TM) 530"
    base = served(server.url, gpu)
    pin = f"{server.url}/v1/admin/gpus/adreno-530/settings"
    r = HTTP.put(pin, params={"app_version": "1.4.2"}, headers=ADMIN,
                  json={"tier": "very-low", "target_fps": 30, "reason": "1.4.2 hitches"})
    assert r.status_code == 200 and r.json()["app_version"] == "1.4.2" and r.json()["override"]
    pinned = served(server.url, gpu, "1.4.2")
    assert (pinned["tier"], pinned["match"], pinned["app_version"]) == ("very-low", "override", "1.4.2")
    other = served(server.url, gpu, "1.4.1")
    assert (other["tier"], other["settings_version"]) == (base["tier"], base["settings_version"])
    assert served(server.url, gpu)["tier"] == base["tier"]
    # a report of 1.4.1 cannot claim the version pinned for 1.4.2
    r = HTTP.post(f"{server.url}/v1/analytics/sessions", headers=KEY,
                   json=session_report("x-1", pinned, app_version="1.4.1"))
    assert r.status_code == 422 and "served to release '1.4.2'" in r.text
    assert HTTP.post(f"{server.url}/v1/analytics/sessions", headers=KEY,
                      json=session_report("x-2", pinned, app_version="1.4.2")).status_code == 200
    listed = HTTP.get(f"{server.url}/v1/admin/gpus", headers=ADMIN).json()
    assert {(g["profile"], g["app_version"]) for g in listed} >= {("adreno-530", "*"), ("adreno-530", "1.4.2")}
    r = HTTP.delete(pin, params={"app_version": "1.4.2"}, headers=ADMIN)
    assert r.status_code == 200 and r.json()["tier"] == base["tier"]
    assert served(server.url, gpu, "1.4.2")["tier"] == base["tier"]
    assert HTTP.delete(pin, params={"app_version": "1.4.2"}, headers=ADMIN).status_code == 404


def test_evidence_of_one_release_never_decides_for_another(server: Server) -> None:
    assert HTTP.put(f"{server.url}/v1/admin/releases/1.0", headers=ADMIN).status_code == 200
    set_settings(server.database_url, "adreno-640", "ultra", 30)
    gpu = "Adreno (TM) 640"
    sv = served(server.url, gpu, "1.0")
    misses = [session_report(f"m-{i}", sv, install_id=f"p-{i}", app_version="1.0", avg_fps=20.0)
              for i in range(6)]
    assert HTTP.post(f"{server.url}/v1/analytics/sessions", headers=KEY,
                      json={"sessions": misses}).json()["accepted"] == 6
    changed = HTTP.post(f"{server.url}/v1/admin/recompute", headers=ADMIN).json()["changed"]
    assert [(c["profile"], c["app_version"], c["to_tier"]) for c in changed] == [("adreno-640", "1.0", "high")]
    assert served(server.url, gpu, "1.0")["tier"] == "high"
    assert served(server.url, gpu, "1.1")["tier"] == "ultra"
    assert served(server.url, gpu)["tier"] == "ultra"
    d = HTTP.get(f"{server.url}/v1/dashboard", params={"app_version": "1.1"}, headers=DASH).json()
    g = next(x for x in d["gpus"] if x["profile"] == "adreno-640")
    assert g["sessions"] == 0 and g["tier"] == "ultra"
    d = HTTP.get(f"{server.url}/v1/dashboard", params={"app_version": "1.0"}, headers=DASH).json()
    g = next(x for x in d["gpus"] if x["profile"] == "adreno-640")
    assert g["sessions"] == 6 and g["tier"] == "high"
    assert {(r["app_version"], r["tier"]) for r in g["releases"]} == {("*", "ultra"), ("1.0", "high")}


def _rows_of(url: str, sql: str) -> list[tuple]:
    from sqlalchemy import create_engine, text

    engine = create_engine(url)
    with engine.connect() as c:
        rows = [tuple(r) for r in c.execute(text(sql))]
    engine.dispose()
    return rows


def test_invented_releases_make_no_settings_versions_and_no_dashboard_rows(server: Server) -> None:
    """The release string is the client's: 20 installs per invented release ("evil-N") made a
    settings version per GPU and release in one policy run. Unregistered, they count toward every
    release's settings ('*') and are nowhere by their own name."""
    set_settings(server.database_url, "adreno-640", "ultra", 30)
    sv = served(server.url, "Adreno (TM) 640", "evil-0")
    assert sv["app_version"] == "*"
    fakes = [session_report(f"e-{r}-{i}", sv, install_id=f"e-{r}-{i}", app_version=f"evil-{r}", avg_fps=20.0)
             for r in range(3) for i in range(4)]  # 4 installs each: the policy's minimum here
    assert HTTP.post(f"{server.url}/v1/analytics/sessions", headers=KEY,
                      json={"sessions": fakes}).json()["accepted"] == 12
    d = HTTP.get(f"{server.url}/v1/dashboard", headers=DASH).json()
    g = next(x for x in d["gpus"] if x["profile"] == "adreno-640")
    assert g["sessions"] == 12 and {e["app_version"] for e in g["evidence"]} == {"*"}
    changed = HTTP.post(f"{server.url}/v1/admin/recompute", headers=ADMIN).json()["changed"]
    assert all(not c["app_version"].startswith("evil") for c in changed), changed
    url = server.database_url
    for table in ("gpu_settings", "settings_changes", "rollup_daily", "version_evidence", "session_reports"):
        assert _rows_of(url, f"SELECT app_version FROM {table} WHERE app_version LIKE 'evil%'") == [], table
    assert "evil" not in HTTP.get(f"{server.url}/v1/dashboard", headers=DASH).text
    # counted toward '*' they are ordinary evidence: 12 installs that missed step '*' down
    mine = [(c["app_version"], c["to_tier"]) for c in changed if c["profile"] == "adreno-640"]
    assert mine == [("*", "high")]


def test_releases_are_registered_by_an_admin(server: Server) -> None:
    rel = f"{server.url}/v1/admin/releases"
    assert HTTP.put(f"{rel}/3.1.0", headers=DASH).status_code == 403
    r = HTTP.put(f"{rel}/3.1.0", headers=ADMIN, json={"note": "store build 7"})
    assert r.status_code == 200 and r.json()["note"] == "store build 7"
    assert HTTP.put(f"{rel}/3.1.0", headers=ADMIN).json()["note"] == "store build 7"  # idempotent
    assert HTTP.put(f"{rel}/bad*name", headers=ADMIN).status_code == 422
    assert "3.1.0" in [x["app_version"] for x in HTTP.get(rel, headers=ADMIN).json()]
    # a registered release has evidence of its own
    sv = served(server.url, "Adreno (TM) 530", "3.1.0")
    assert HTTP.post(f"{server.url}/v1/analytics/sessions", headers=KEY,
                      json=session_report("r-1", sv, app_version="3.1.0")).status_code == 200
    assert _rows_of(server.database_url, "SELECT app_version FROM version_evidence WHERE profile_id = "
                                         "'adreno-530'") == [("3.1.0",)]
    # a pin registers its release; a release with settings of its own cannot be forgotten
    pin = f"{server.url}/v1/admin/gpus/adreno-530/settings"
    assert HTTP.put(pin, params={"app_version": "3.2.0"}, headers=ADMIN,
                     json={"tier": "low", "target_fps": 30}).status_code == 200
    assert "3.2.0" in [x["app_version"] for x in HTTP.get(rel, headers=ADMIN).json()]
    r = HTTP.delete(f"{rel}/3.2.0", headers=ADMIN)
    assert r.status_code == 409 and "unpin" in r.json()["detail"]
    assert HTTP.delete(pin, params={"app_version": "3.2.0"}, headers=ADMIN).status_code == 200
    assert HTTP.delete(f"{rel}/3.2.0", headers=ADMIN).status_code == 200
    assert HTTP.delete(f"{rel}/3.2.0", headers=ADMIN).status_code == 404
    assert HTTP.delete(f"{rel}/3.1.0", headers=ADMIN).status_code == 200
    # forgotten: its reports count toward '*' again
    assert HTTP.post(f"{server.url}/v1/analytics/sessions", headers=KEY,
                      json=session_report("r-2", sv, app_version="3.1.0")).status_code == 200
    assert sorted(_rows_of(server.database_url, "SELECT app_version FROM version_evidence WHERE "
                                                "profile_id = 'adreno-530'")) == [("*",), ("3.1.0",)]


@pytest.mark.both_backends
def test_since_is_taken_in_utc_on_every_backend(server: Server) -> None:
    sv = served(server.url)
    assert HTTP.post(f"{server.url}/v1/analytics/sessions", headers=KEY,
                      json=session_report("u-1", sv)).status_code == 200
    today = datetime.now(UTC).date()
    # 11:00 UTC today is 01:00 tomorrow at +14:00: read without its offset it would say tomorrow
    at = datetime(today.year, today.month, today.day, 11, tzinfo=UTC).astimezone(timezone(timedelta(hours=14)))
    d = HTTP.get(f"{server.url}/v1/dashboard", params={"since": at.isoformat()}, headers=DASH).json()
    assert d["since"] == today.isoformat() and d["totals"]["sessions"] == 1
    tomorrow = (at + timedelta(days=1)).isoformat()
    d = HTTP.get(f"{server.url}/v1/dashboard", params={"since": tomorrow}, headers=DASH).json()
    assert d["totals"]["sessions"] == 0
    d = HTTP.get(f"{server.url}/v1/dashboard", params={"days": 1}, headers=DASH).json()
    assert d["totals"]["sessions"] == 1


@pytest.fixture(scope="module")
def guarded(database_url: str) -> Iterator[Server]:
    srv = Server(database_url, base_env(FIDELITY_HEADER_TIMEOUT_S="1"))
    srv.start()
    try:
        yield srv
    finally:
        srv.stop()


def test_request_headers_over_16_kib_are_431(guarded: Server) -> None:
    ok = HTTP.get(f"{guarded.url}/healthz", headers={"X-Pad": "a" * 12000})
    assert ok.status_code == 200
    r = HTTP.get(f"{guarded.url}/healthz", headers={"X-Pad": "a" * 20000})
    assert r.status_code == 431
    r = HTTP.get(f"{guarded.url}/healthz", params={"q": "b" * 20000})
    assert r.status_code == 431
    assert HTTP.get(f"{guarded.url}/healthz").status_code == 200  # the server is fine


def test_a_slow_header_sender_is_cut_off(guarded: Server) -> None:
    """Slowloris: a byte now and then kept a connection (and its memory) forever."""
    with socket.create_connection(("127.0.0.1", guarded.port), timeout=5) as s:
        s.sendall(b"GET /healthz HTTP/1.1\r\nHost: x\r\n")
        t0 = time.monotonic()
        got = b""
        try:
            for _ in range(5):
                time.sleep(0.3)
                s.sendall(b"X-Slow: 1\r\n")  # still sending, never finishing
        except OSError:
            pass
        while chunk := s.recv(4096):
            got += chunk
        took = time.monotonic() - t0
    assert got.startswith(b"HTTP/1.1 408") and took < 4.0, (got[:80], took)
    with socket.create_connection(("127.0.0.1", guarded.port), timeout=5) as s:  # idle, no byte at all
        t0 = time.monotonic()
        assert s.recv(4096).startswith(b"HTTP/1.1 408") and time.monotonic() - t0 < 4.0
