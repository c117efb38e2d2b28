"""`GET /v1/dashboard` on a real server: `profile=` names one GPU exactly (a profile id or a
GL_RENDERER string that resolves exactly, as on the admin paths), else 404; `since=` and `days=`
together are the later of the two starts."""

from __future__ import annotations

from datetime import UTC, datetime, timedelta

import pytest

from .servers import DASH, HTTP, KEY, Server, served, session_report, set_settings
from .test_service_rollups import ingest_at


@pytest.mark.parametrize("profile", ["adreno-640", "ADRENO-640", "Adreno (TM) 640"])
def test_profile_is_resolved_to_the_gpu_that_has_the_data(server: Server, profile: str) -> None:
    set_settings(server.database_url, "adreno-640", "high", 30)
    sv = served(server.url, "Adreno (TM) 640")
    reports = [session_report(f"p-{i}", sv, install_id=f"p-{i}") for i in range(3)]
    r = HTTP.post(f"{server.url}/v1/analytics/sessions", headers=KEY, json={"sessions": reports})
    assert r.status_code == 200, r.text
    d = HTTP.get(f"{server.url}/v1/dashboard", params={"profile": profile}, headers=DASH).json()
    [g] = d["gpus"]
    assert g["profile"] == "adreno-640" and g["sessions"] == 3 and g["tier"] == "high"
    assert d["totals"]["sessions"] == 3


@pytest.mark.parametrize("profile", ["nope", "Mali", "Adreno (TM) 950"])
def test_a_profile_that_names_no_gpu_exactly_is_404(server: Server, profile: str) -> None:
    r = HTTP.get(f"{server.url}/v1/dashboard", params={"profile": profile}, headers=DASH)
    assert r.status_code == 404, r.text
    assert "names no GPU profile exactly" in r.json()["detail"] and profile in r.json()["detail"]


@pytest.mark.both_backends
def test_since_and_days_together_are_the_later_start(server: Server) -> None:
    sv = served(server.url)
    today = datetime.now(UTC)
    for ago in (1, 5):
        assert ingest_at(server.database_url, [session_report(f"w-{ago}-{i}", sv, install_id=f"w-{ago}-{i}")
                                               for i in range(ago)], today - timedelta(days=ago)) == ago
    since = (today - timedelta(days=2)).isoformat()  # inside the 7 days: since decides
    d = HTTP.get(f"{server.url}/v1/dashboard", params={"since": since, "days": 7}, headers=DASH).json()
    assert d["since"] == (today - timedelta(days=2)).date().isoformat() and d["totals"]["sessions"] == 1
    since = (today - timedelta(days=30)).isoformat()  # before the 3 days: days decides
    d = HTTP.get(f"{server.url}/v1/dashboard", params={"since": since, "days": 3}, headers=DASH).json()
    assert d["since"] == (today - timedelta(days=2)).date().isoformat() and d["totals"]["sessions"] == 1
    d = HTTP.get(f"{server.url}/v1/dashboard", params={"since": since, "days": 7}, headers=DASH).json()
    assert d["totals"]["sessions"] == 6
