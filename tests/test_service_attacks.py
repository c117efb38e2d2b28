"""The attacks of issue 14 against a real server, each shown to change nothing (and, beside each,
the honest traffic that does move the same GPU, so that "nothing changed" could have failed).
The ingest key ships with the game: the attacker has it. Policy: 4 distinct installs (base_env)."""

from __future__ import annotations

import time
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
    served,
    session_report,
    set_settings,
)

INGEST = "/v1/analytics/sessions"
A640 = "Adreno (TM) 640"


def _post(url: str, reports: list[dict]) -> httpx.Response:
    return HTTP.post(f"{url}{INGEST}", headers=KEY, json={"sessions": reports}, timeout=60)


def _recompute(url: str) -> list[dict]:
    r = HTTP.post(f"{url}/v1/admin/recompute", headers=ADMIN, timeout=60)
    assert r.status_code == 200, r.text
    return list(r.json()["changed"])


def _changed(url: str, profile: str) -> list[dict]:
    return [c for c in _recompute(url) if c["profile"] == profile]


def test_one_install_cannot_step_a_gpu_down(server: Server) -> None:
    set_settings(server.database_url, "adreno-640", "ultra", 30)
    sv = served(server.url, A640)
    bad = [session_report(f"atk-{i}", sv, install_id="attacker", avg_fps=20.0) for i in range(80)]
    assert _post(server.url, bad[:20]).json()["accepted"] == 20
    assert _changed(server.url, "adreno-640") == []
    assert _post(server.url, bad[20:]).json()["accepted"] == 60
    assert _changed(server.url, "adreno-640") == []
    assert served(server.url, A640)["tier"] == "ultra"
    # four players who really miss do step it down
    honest = [session_report(f"h-{i}", sv, install_id=f"player-{i}", avg_fps=20.0) for i in range(4)]
    assert _post(server.url, honest).json()["accepted"] == 4
    [c] = _changed(server.url, "adreno-640")
    assert (c["from_tier"], c["to_tier"]) == ("ultra", "high") and "of 5 installs" in c["reason"]


# the largest uncapped probe ingest accepts on a 60 Hz display (service.ingest: 3 x the refresh rate)
PROBE_MAX = 180.0

def test_probes_of_1000_fps_cannot_lift_the_fallback_of_unknown_gpus(server: Server) -> None:
    sv = served(server.url, "llvmpipe (LLVM 15.0.6, 256 bits)")
    assert (sv["profile"], sv["tier"]) == ("generic-gles3-low", "very-low")
    # a probe of 1000 FPS is past what any phone display shows: refused, with its reason
    r = _post(server.url, [session_report("p-absurd", sv, install_id="attacker", probe_fps=1000.0)])
    assert r.status_code == 422 and "probe_fps" in r.text, r.text
    # the largest probe ingest takes (3 x a 60 Hz display) from one install and from 40 sock puppets
    one = [session_report(f"p-{i}", sv, install_id="attacker", probe_fps=PROBE_MAX) for i in range(160)]
    assert _post(server.url, one).json()["accepted"] == 160
    many = [session_report(f"q-{i}", sv, install_id=f"sock-{i}", probe_fps=PROBE_MAX) for i in range(40)]
    assert _post(server.url, many).json()["accepted"] == 40
    assert _changed(server.url, "generic-gles3-low") == []
    assert served(server.url, "llvmpipe (LLVM 15.0.6, 256 bits)")["tier"] == "very-low"
    # on a known GPU, long sessions with room from enough distinct installs do step it up
    set_settings(server.database_url, "adreno-640", "high", 30)
    sv = served(server.url, A640)
    room = [session_report(f"r-{i}", sv, install_id=f"player-{i}", probe_fps=PROBE_MAX) for i in range(8)]
    assert _post(server.url, room).json()["accepted"] == 8
    [c] = _changed(server.url, "adreno-640")
    assert (c["from_tier"], c["to_tier"]) == ("high", "ultra")


@pytest.mark.both_backends
def test_a_denormal_session_is_refused_and_the_statistics_stay_finite(server: Server) -> None:
    set_settings(server.database_url, "apple-a12", "ultra", 60)
    sv = served(server.url, "Apple A12 GPU")
    r = _post(server.url, [session_report("tiny", sv, install_id="attacker", duration_s=5e-324,
                                          battery_start_pct=100.0, battery_end_pct=99.0)])
    assert r.status_code == 422 and "duration_s" in r.text
    honest = [session_report(f"h-{i}", sv, install_id=f"player-{i}") for i in range(10)]
    assert _post(server.url, honest).json()["accepted"] == 10
    assert _changed(server.url, "apple-a12") == []
    d = HTTP.get(f"{server.url}/v1/dashboard", params={"profile": "apple-a12"},
                  headers={"Authorization": f"Bearer {DASHBOARD_TOKEN}"}).json()
    [g] = d["gpus"]
    assert g["battery_drain_pct_per_h"]["mean"] == pytest.approx(24.0)  # 6 % in 15 min
    assert g["battery_drain_pct_per_h"]["p90"] is not None and g["fps"]["mean"] is not None


def test_reports_for_versions_never_served_are_refused_and_old_versions_decide_nothing(server: Server) -> None:
    old = set_settings(server.database_url, "adreno-630", "ultra", 30)
    sv_old = served(server.url, "Adreno (TM) 630")
    assert sv_old["settings_version"] == old
    never = [session_report(f"n-{i}", sv_old, install_id=f"sock-{i}", settings_version=old + 50 + i,
                            avg_fps=20.0) for i in range(80)]
    r = _post(server.url, never)
    assert r.status_code == 422 and len(r.json()["refusals"]) == 80
    assert "never served" in r.json()["refusals"][0]["reason"]
    set_settings(server.database_url, "adreno-630", "ultra", 30, reason="test: a newer version")
    # reports on the version served before still count as what they are, evidence of that version
    stale = [session_report(f"s-{i}", sv_old, install_id=f"player-{i}", avg_fps=20.0) for i in range(20)]
    assert _post(server.url, stale).json()["accepted"] == 20
    assert _changed(server.url, "adreno-630") == []
    assert served(server.url, "Adreno (TM) 630")["tier"] == "ultra"


def test_honest_data_undoes_a_wrong_step_down(server: Server) -> None:
    """A GPU wrongly walked down four tiers climbs back under perfect reports: the tiers it was
    stepped down from need stronger evidence (hysteresis: 2 x the installs, 95 % of them), not a ban."""
    tiers = ["ultra", "high", "medium", "low", "very-low"]
    set_settings(server.database_url, "adreno-640", "ultra", 30)
    for t in tiers[1:]:
        set_settings(server.database_url, "adreno-640", t, 30, reason="step down: wrong (test)")
    climbed = []
    for rnd in range(4):
        sv = served(server.url, A640)
        few = [session_report(f"f{rnd}-{i}", sv, install_id=f"player-{i}", probe_fps=PROBE_MAX)
               for i in range(4)]
        assert _post(server.url, few).json()["accepted"] == 4
        assert _changed(server.url, "adreno-640") == []  # 4 installs: enough, but not within hysteresis
        more = [session_report(f"m{rnd}-{i}", sv, install_id=f"player-{i}", probe_fps=PROBE_MAX)
                for i in range(4, 8)]
        assert _post(server.url, more).json()["accepted"] == 4
        [c] = _changed(server.url, "adreno-640")
        assert "stronger evidence" in c["reason"]
        climbed.append(c["to_tier"])
    assert climbed == ["low", "medium", "high", "ultra"]


@pytest.fixture(scope="module")
def production_limits(database_url: str) -> Iterator[Server]:
    """A server with the default rate limits (120 reports at once per install, 60 an hour)."""
    from .servers import seed_database

    seed_database(database_url)
    env = base_env()
    for k in ("FIDELITY_RATE_INSTALL_PER_H", "FIDELITY_RATE_INSTALL_BURST"):
        env.pop(k)
    srv = Server(database_url, env)
    srv.start()
    try:
        yield srv
    finally:
        srv.stop()


def test_a_flood_from_one_install_is_rate_limited(production_limits: Server) -> None:
    """100,000 reports from one install were all accepted in under 20 s: now the first 120 are,
    and everything after is a 429 with Retry-After, answered without touching the database."""
    url = production_limits.url
    sv = served(url)
    r = _post(url, [session_report(f"x-{i}", sv, install_id="flood") for i in range(1000)])
    assert r.status_code == 413 and "smaller batches" in r.json()["detail"]  # waiting never helps
    t0 = time.monotonic()
    accepted, refused = 0, 0
    for b in range(20):
        r = _post(url, [session_report(f"f-{b}-{i}", sv, install_id="flood") for i in range(50)])
        if r.status_code == 200:
            accepted += r.json()["accepted"]
        else:
            assert r.status_code == 429 and int(r.headers["retry-after"]) > 0
            refused += 1
    assert accepted <= 120 and refused >= 17, (accepted, refused)
    assert time.monotonic() - t0 < 30
