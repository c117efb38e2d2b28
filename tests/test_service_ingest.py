"""Untrusted-client ingest on a real server: plausibility (422 with the reason, nothing stored),
per-install session ids (duplicate vs conflict 409), re-binning, and the rate limits (429)."""

from __future__ import annotations

import subprocess
import sys
import time
from collections.abc import Iterator
from datetime import UTC, datetime, timedelta
from pathlib import Path

import pytest
from sqlalchemy import create_engine, func, select

from contracts.frame_histogram import FRAME_TIME_EDGES_MS
from service.tables import SessionReport

from .servers import (
    ADMIN_TOKEN,
    HTTP,
    KEY,
    Server,
    base_env,
    histogram_for,
    served,
    session_report,
    set_settings,
    vitals_fields,
)

# the backend matters to every test here (conftest.py: both_backends)
pytestmark = pytest.mark.both_backends

INGEST = "/v1/analytics/sessions"


def _rows(url: str) -> list[tuple]:
    engine = create_engine(url)
    with engine.connect() as c:
        rows = [tuple(r) for r in c.execute(select(SessionReport.install_id, SessionReport.session_id,
                                                   SessionReport.frames, SessionReport.frame_counts))]
    engine.dispose()
    return rows


@pytest.fixture
def sv(server: Server) -> dict:
    """adreno-530 at high / 30 FPS, whatever the simulator seeded (a version of its own)."""
    set_settings(server.database_url, "adreno-530", "high", 30)
    return served(server.url)


IMPLAUSIBLE = [
    ("a session of 5e-324 s", {"duration_s": 5e-324}, "duration_s"),
    ("battery rising while not charging", {"battery_start_pct": 50.0, "battery_end_pct": 60.0},
     "battery rose"),
    ("drain of 360 %/h", {"duration_s": 600.0, "battery_start_pct": 100.0, "battery_end_pct": 40.0},
     "battery fell"),
    ("histogram of a 60 FPS session", {"frame_time_histogram": histogram_for(60.0, 900.0)},
     "frames in the histogram"),
    ("mean frame time outside the histogram", {"frame_time_histogram": {
        "edges_ms": list(FRAME_TIME_EDGES_MS),
        "counts": [0] * 4 + [26919] + [0] * (len(FRAME_TIME_EDGES_MS) - 5)}}, "outside what the histogram"),
    ("over the display", {"avg_fps": 200.0}, "over the display"),
    ("a tier the version did not serve", {"tier": "low"}, "is not what settings_version"),
    ("a version never served", {"settings_version": 999}, "never served"),
    ("another target", {"target_fps": 60}, "target_fps 60"),
    ("version 0 is the fallback tier", {"settings_version": 0}, "is not what settings_version 0"),
    ("APT's default layout", {"frame_time_histogram": {
        "edges_ms": [6.54 + i * (60 - 6.54) / 29 for i in range(30)], "counts": [900] * 30}},
     "spans the service's edge"),
    ("thermal after the end", {"thermal": [{"t_s": 5000.0, "headroom": 0.5, "status": 0}]},
     "after the end"),
    ("no frames", {"frame_time_histogram": {"edges_ms": [0.0], "counts": [0]}}, "must be positive"),
    ("a first minute of more frames than the session", {"first_minute_histogram": {
        "edges_ms": list(FRAME_TIME_EDGES_MS), "counts": [0] * 23 + [30000] + [0] * 12}},
     "first_minute_histogram holds more frames"),
    ("a 24-hour session", {"duration_s": 86400.0}, "longest plausible session"),
    ("10,000 thermal samples", {"thermal": [{"t_s": k * 0.09, "headroom": 0.5, "status": 0}
                                            for k in range(10000)]}, "10000 thermal samples in 900 s"),
    ("a probe of 1,000 FPS", {"probe_fps": 1000.0}, "probe_fps 1000 over 3 x the display"),
    # under 3 x the 60 Hz display, past 4 x what the cost model runs adreno-530 at high (40 FPS)
    ("a probe past what the GPU runs", {"probe_fps": 170.0}, "probe_fps 170 over what this GPU can run"),
    ("an end a day ahead", {"started_at": (datetime.now(UTC) + timedelta(hours=23)).isoformat()},
     "after the server received it"),
]


@pytest.mark.parametrize(("name", "over", "reason"), IMPLAUSIBLE, ids=[c[0] for c in IMPLAUSIBLE])
def test_implausible_reports_are_422_with_the_reason(server: Server, sv: dict, name: str, over: dict,
                                                     reason: str) -> None:
    r = HTTP.post(f"{server.url}{INGEST}", headers=KEY, json=session_report("bad-1", sv, **over))
    assert r.status_code == 422, (name, r.text)
    body = r.json()
    assert body["refusals"][0]["session_id"] == "bad-1" and reason in body["refusals"][0]["reason"], body
    assert _rows(server.database_url) == []


def test_version_0_is_refused_for_a_gpu_served_other_settings_for_weeks(server: Server, sv: dict) -> None:
    """Version 0 is the game's offline default (the lowest tiers): a report of it is plausible while
    the GPU's settings are new, not from a GPU every game start has been served something else for
    weeks (an attacker's way to report a low tier without having been served it)."""
    from sqlalchemy import text

    low = {"tier": "very-low", "settings_version": 0, "target_fps": 30}
    assert HTTP.post(f"{server.url}{INGEST}", headers=KEY,
                      json=session_report("v0-new", sv, **low)).status_code == 200
    engine = create_engine(server.database_url)
    with engine.begin() as c:
        c.execute(text("UPDATE gpu_settings SET changed_at = :t WHERE profile_id = 'adreno-530'"),
                  {"t": datetime.now(UTC) - timedelta(days=30)})
    engine.dispose()
    time.sleep(0.1)  # FIDELITY_SETTINGS_CACHE_S=0: the next request reloads
    r = HTTP.post(f"{server.url}{INGEST}", headers=KEY, json=session_report("v0-old", sv, **low))
    assert r.status_code == 422 and "settings_version 0" in r.json()["refusals"][0]["reason"], r.text
    assert "more than 7 days" in r.json()["refusals"][0]["reason"]


def test_a_scaled_gpu_is_bounded_by_itself_and_is_its_own_evidence(server: Server) -> None:
    """A Mali string of a core count no profile has is served the settings of the profile it was
    scaled from, but its sessions are its own GPU's evidence (stored under the derived id), never
    the profiled one's; a core count no Mali-G76 ships with is refused; and the scaled GPU's frame
    rate is bounded by what its own cost model runs, not only by any phone's display."""
    set_settings(server.database_url, "mali-g76mp12", "ultra", 30)
    mc16 = served(server.url, "Mali-G76 MC16")
    # the answer names the derived GPU; its tier is the one stored for mali-g76mp12
    assert (mc16["profile"], mc16["match"], mc16["tier"]) == ("mali-g76-mc16-scaled", "scaled", "ultra"), mc16
    ok = session_report("mc16-ok", mc16, install_id="g76-a")
    r = HTTP.post(f"{server.url}{INGEST}", headers=KEY, json=ok)
    assert r.status_code == 200 and r.json()["accepted"] == 1, r.text
    engine = create_engine(server.database_url)
    with engine.connect() as c:
        stored = c.execute(select(SessionReport.profile_id)
                           .where(SessionReport.session_id == "mc16-ok")).scalar()
    engine.dispose()
    assert stored == "mali-g76-mc16-scaled"
    # 150 FPS on ultra: under any phone's display (165 Hz), past 4 x the scaled GPU's model (about 30)
    fast = session_report("mc16-fast", mc16, install_id="g76-b", avg_fps=150.0)
    r = HTTP.post(f"{server.url}{INGEST}", headers=KEY, json=fast)
    assert r.status_code == 422, r.text
    why = r.json()["refusals"][0]["reason"]
    assert "avg_fps 150 over what this scaled GPU can run" in why and "mali-g76-mc16-scaled" in why, why
    mc99 = served(server.url, "Mali-G76 MC99")
    r = HTTP.post(f"{server.url}{INGEST}", headers=KEY, json=session_report("mc99", mc99, install_id="g76-c"))
    assert r.status_code == 422, r.text
    why = r.json()["refusals"][0]["reason"]
    assert "no Mali-G76 ships with 99 cores" in why and "MC16" in why, why


def test_a_probe_under_the_capped_average_is_honest(server: Server, sv: dict) -> None:
    """The probe is the last uncapped measure on the served tier, the average the whole session's:
    a device that heats up probes slower than it averaged. The simulated fleet does (PowerVR
    GE8320 served low at 60: avg 48.53 FPS, probe 43.77, ending on low), so no lower bound holds;
    one after a move even less. Above, the schema's 1000 FPS (the client's clamp) is the bound."""
    hot = session_report("hot-1", sv, install_id="a", probe_fps=round(sv["target_fps"] * 0.997 * 0.9, 2),
                         final_tier=sv["tier"])
    moved = session_report("moved-1", sv, install_id="b", probe_fps=20.0, final_tier="medium")
    r = HTTP.post(f"{server.url}{INGEST}", headers=KEY, json={"sessions": [hot, moved]})
    assert r.status_code == 200 and r.json()["accepted"] == 2, r.text
    too_fast = session_report("fast-1", sv, install_id="c", probe_fps=1000.5)  # the client's clamp
    r = HTTP.post(f"{server.url}{INGEST}", headers=KEY, json=too_fast)
    assert r.status_code == 422 and "probe_fps" in r.text, r.text


def test_a_batch_is_stored_whole_or_not_at_all(server: Server, sv: dict) -> None:
    batch = [session_report("ok-1", sv, install_id="a"), session_report("ok-2", sv, install_id="b"),
             session_report("bad", sv, install_id="c", settings_version=999)]
    r = HTTP.post(f"{server.url}{INGEST}", headers=KEY, json={"sessions": batch})
    assert r.status_code == 422 and [x["session_id"] for x in r.json()["refusals"]] == ["bad"]
    assert _rows(server.database_url) == []
    r = HTTP.post(f"{server.url}{INGEST}", headers=KEY, json={"sessions": batch[:2]})
    assert r.json() == {"accepted": 2, "duplicates": []}


def test_a_malformed_report_names_only_its_own_shape(server: Server, sv: dict) -> None:
    """A `sessions` key makes the body a batch: its errors are the batch's, not those of a single
    report missing every field."""
    batch = [session_report("ok-1", sv, install_id="a"),
             session_report("bad", sv, install_id="b", avg_fps="fast")]
    r = HTTP.post(f"{server.url}{INGEST}", headers=KEY, json={"sessions": batch})
    assert r.status_code == 422, r.text
    [err] = r.json()["detail"]
    assert err["loc"][:4] == ["body", "batch", "sessions", 1] and err["loc"][-1] == "avg_fps", err
    r = HTTP.post(f"{server.url}{INGEST}", headers=KEY, json={**batch[0], "duration_s": "long"})
    assert r.status_code == 422, r.text
    [err] = r.json()["detail"]
    assert err["loc"] == ["body", "report", "duration_s"], err
    assert _rows(server.database_url) == []


def test_a_refined_layout_is_rebinned_exactly(server: Server, sv: dict) -> None:
    """The fixed layout with [33, 34) ms split in two refines it: the counts add up bucket by bucket."""
    edges = sorted([*FRAME_TIME_EDGES_MS, 33.5])
    counts = [0] * len(edges)
    counts[edges.index(33.0)], counts[edges.index(33.5)], counts[edges.index(34.0)] = 20000, 6810, 100
    rep = session_report("fine-1", sv, avg_fps=29.9, frame_time_histogram={"edges_ms": edges, "counts": counts})
    r = HTTP.post(f"{server.url}{INGEST}", headers=KEY, json=rep)
    assert r.status_code == 200, r.text
    [(_, _, frames, stored)] = _rows(server.database_url)
    assert frames == 26910 and len(stored) == len(FRAME_TIME_EDGES_MS)
    assert stored[FRAME_TIME_EDGES_MS.index(33.0)] == 26810 and stored[FRAME_TIME_EDGES_MS.index(34.0)] == 100


def test_session_ids_are_the_installs_own(server: Server, sv: dict) -> None:
    mine = session_report("s-1", sv, install_id="install-a")
    assert HTTP.post(f"{server.url}{INGEST}", headers=KEY, json=mine).json()["accepted"] == 1
    # a retry is a duplicate; the same id with other content is a conflict and stores nothing
    assert HTTP.post(f"{server.url}{INGEST}", headers=KEY, json=mine).json() == {
        "accepted": 0, "duplicates": ["s-1"]}
    forged = session_report("s-1", sv, install_id="install-a", avg_fps=20.0)
    r = HTTP.post(f"{server.url}{INGEST}", headers=KEY,
                   json={"sessions": [session_report("s-2", sv, install_id="install-a"), forged]})
    assert r.status_code == 409 and r.json()["conflicts"] == ["s-1"]
    # another install cannot pre-empt (or be refused for) install-a's ids: ids are per install
    theirs = session_report("s-1", sv, install_id="install-b", avg_fps=29.0)
    assert HTTP.post(f"{server.url}{INGEST}", headers=KEY, json=theirs).json()["accepted"] == 1
    # two different reports under one id in one batch: a conflict too
    twice = [session_report("s-9", sv, install_id="install-c"),
             session_report("s-9", sv, install_id="install-c", avg_fps=29.5)]
    assert HTTP.post(f"{server.url}{INGEST}", headers=KEY, json={"sessions": twice}).status_code == 409
    assert sorted((i, s) for i, s, _, _ in _rows(server.database_url)) == [
        ("install-a", "s-1"), ("install-b", "s-1")]


@pytest.fixture(scope="module")
def limited_server(database_url: str) -> Iterator[Server]:
    """A server with small rate limits: 5 reports at once per install (1 a minute after),
    12 at once under a key (one every 10 s after: slow enough that a loaded machine does not
    refill the bucket while the test empties it)."""
    from .servers import seed_database

    seed_database(database_url)
    srv = Server(database_url, base_env(FIDELITY_RATE_INSTALL_BURST="5", FIDELITY_RATE_INSTALL_PER_H="60",
                                        FIDELITY_RATE_KEY_BURST="12", FIDELITY_RATE_KEY_PER_S="0.1"))
    srv.start()
    try:
        yield srv
    finally:
        srv.stop()


def test_rate_limits_per_install_and_per_key(limited_server: Server) -> None:
    from .servers import reset_database

    reset_database(limited_server.database_url)
    url = limited_server.url
    sv = served(url)
    one = [session_report(f"r-{i}", sv, install_id="greedy") for i in range(6)]
    assert HTTP.post(f"{url}{INGEST}", headers=KEY, json={"sessions": one[:5]}).json()["accepted"] == 5
    r = HTTP.post(f"{url}{INGEST}", headers=KEY, json=one[5])
    assert r.status_code == 429 and int(r.headers["retry-after"]) >= 1 and "rate limit" in r.json()["detail"]
    # a request for more than an install may ever post at once says so: a 413, as waiting never
    # helps (it was a 429 with Retry-After: 7200)
    many = [session_report(f"m-{i}", sv, install_id="bulk") for i in range(6)]
    r = HTTP.post(f"{url}{INGEST}", headers=KEY, json={"sessions": many})
    assert r.status_code == 413 and "smaller batches" in r.json()["detail"] and "retry-after" not in r.headers
    # other installs go on until the key's bucket (12 at once) is empty: the greedy install's 5
    # were taken from it, so 7 more pass, and the 8th is refused
    others = [session_report(f"o-{i}", sv, install_id=f"other-{i}") for i in range(8)]
    codes = [HTTP.post(f"{url}{INGEST}", headers=KEY, json=o).status_code for o in others]
    assert codes == [200] * 7 + [429], codes
    time.sleep(10.1)  # the key refills at one report every 10 s
    r = HTTP.post(f"{url}{INGEST}", headers=KEY, json=session_report("late", sv, install_id="late"))
    assert r.status_code == 200, r.text
    engine = create_engine(limited_server.database_url)
    with engine.connect() as c:
        assert c.execute(select(func.count()).select_from(SessionReport)).scalar_one() == 13
    engine.dispose()


def test_cycling_install_ids_cannot_flush_a_limited_install() -> None:
    """The buckets are an LRU of `max_installs`: posting under made-up ids pushed a limited install
    out, and it came back with a full bucket. Only full buckets are forgotten now."""
    from service.ratelimit import RateLimiter

    now = [0.0]
    lim = RateLimiter(install_per_h=36.0, install_burst=2, key_per_s=1e6, key_burst=1e6, max_installs=3,
                      clock=lambda: now[0])  # an install refills a report every 100 s
    assert lim.take("k", {"victim": 2}) is None
    assert lim.take("k", {"victim": 1}) is not None  # limited
    for i in range(50):  # each made-up id takes a report, 1 s apart
        now[0] += 1.0
        assert lim.take("k", {f"fake-{i}": 1}) is None
    assert lim.take("k", {"victim": 1}) is not None  # still limited: 50 s refilled half a report
    now[0] += 1000.0  # everyone full again: the next new ids push full buckets out, memory comes back
    for i in range(4):
        assert lim.take("k", {f"late-{i}": 1}) is None
    assert len(lim._installs) == 51 + 4 - 4 * 8  # 8 looked at, and forgotten, per new id


def test_a_report_says_when_it_started(server: Server, sv: dict) -> None:
    from datetime import UTC, datetime, timedelta

    now = datetime.now(UTC)
    old = session_report("old-1", sv, started_at=(now - timedelta(days=40)).isoformat())
    r = HTTP.post(f"{server.url}{INGEST}", headers=KEY, json=old)
    assert r.status_code == 422 and "before the raw retention" in r.json()["refusals"][0]["reason"]
    fresh = session_report("new-1", sv, started_at=(now - timedelta(minutes=16)).isoformat())
    assert HTTP.post(f"{server.url}{INGEST}", headers=KEY, json=fresh).json()["accepted"] == 1
    assert HTTP.post(f"{server.url}{INGEST}", headers=KEY, json=fresh).json()["duplicates"] == ["new-1"]
    # started_at is part of what a retry must repeat
    moved = {**fresh, "started_at": (now - timedelta(minutes=17)).isoformat()}
    assert HTTP.post(f"{server.url}{INGEST}", headers=KEY, json=moved).status_code == 409


def test_a_report_without_started_at_hashes_as_before_the_field() -> None:
    """Keys stored before `started_at` existed keep matching their retries (no 409 after the upgrade)."""
    import hashlib

    from service.ingest import content_hash
    from service.schemas import SessionReportIn

    r = SessionReportIn.model_validate(session_report("h-1"))
    old_dump = r.model_dump_json(exclude={"started_at", "first_minute_histogram"})  # (neither existed)
    assert '"started_at"' not in old_dump and content_hash(r) == hashlib.sha256(old_dump.encode()).hexdigest()


def test_slow_sessions_are_counted_at_ingest_and_shown_per_gpu(server: Server, sv: dict) -> None:
    """Android vitals' slow sessions: judged on the frames after the first minute, which the report
    carries apart; a report without it is not judged (nor counted in the rate's denominator)."""
    reports = [session_report(f"v-{i}", sv, install_id=f"v-{i}", **vitals_fields(30, 600.0, share))
               for i, share in enumerate((0.4, 0.4, 0.1, 0.2))]
    reports.append(session_report("v-old", sv, install_id="v-old"))  # an older client's report
    assert HTTP.post(f"{server.url}{INGEST}", headers=KEY, json={"sessions": reports}).status_code == 200
    engine = create_engine(server.database_url)
    with engine.connect() as c:
        stored = dict(c.execute(select(SessionReport.session_id, SessionReport.first_minute_counts)).all())
    engine.dispose()
    assert stored["v-old"] is None and sum(stored["v-0"]) == 1800
    g = HTTP.get(f"{server.url}/v1/dashboard", params={"profile": "adreno-530"},
                  headers={"Authorization": f"Bearer {ADMIN_TOKEN}"}).json()["gpus"][0]
    assert g["vitals_sessions"] == 4 and g["sessions"] >= 5  # (other tests' reports are not judged)
    assert g["slow_session_pct"] == 50.0  # 2 of the 4 judged
    assert g["held_tier_pct"] is not None and g["trend"][-1]["slow_session_pct"] == 50.0


def test_a_report_without_a_first_minute_hashes_as_before_the_field() -> None:
    import hashlib

    from service.ingest import content_hash
    from service.schemas import SessionReportIn

    r = SessionReportIn.model_validate({**session_report("h-2"), "started_at": "2026-01-01T00:00:00Z"})
    old_dump = r.model_dump_json(exclude={"first_minute_histogram"})
    assert content_hash(r) == hashlib.sha256(old_dump.encode()).hexdigest()


def test_content_hash_is_the_hash_of_model_dump_json_whichever_fields_are_there() -> None:
    """The hash is written from the serializer's bytes directly: the same as the text dump's in
    each of the four shapes a report may have, non-ASCII text and awkward numbers included."""
    import hashlib

    from service.ingest import content_hash
    from service.schemas import SessionReportIn

    fm = {"first_minute_histogram": session_report("x")["frame_time_histogram"]}
    odd = {"device_model": "Galaxy \u00e9\u4e2d \\\"x\"", "os": "Android 14 \u2028",
           "avg_fps": 29.999999999999996, "duration_s": 1e-300}
    at = "2026-01-01T00:00:00"
    for extra in ({}, {"started_at": at + "+02:00"}, fm, {**fm, "started_at": at}):
        r = SessionReportIn.model_validate({**session_report("h-3"), **odd, **extra})
        absent = {f for f in ("started_at", "first_minute_histogram") if getattr(r, f) is None}
        want = hashlib.sha256(r.model_dump_json(exclude=absent or None).encode()).hexdigest()
        assert content_hash(r) == want


def test_a_report_hashes_as_it_did_when_thermal_samples_were_models() -> None:
    """Thermal samples became typed dicts (cheaper to parse and store); a report's bytes in the
    content hash did not change, so a retry across the upgrade is still a duplicate, not a 409.
    The hashes were computed by the model-based schema (commit d95081e), keys out of order and
    integers where floats are meant included."""
    import json

    from service.ingest import content_hash
    from service.schemas import REPORT_EXAMPLE, SessionReportIn

    r = {**REPORT_EXAMPLE, "thermal": [{"status": 2, "headroom": 1, "t_s": 3},
                                       {"t_s": 4.5, "headroom": 0.25, "status": 0}]}
    bare = {k: v for k, v in r.items() if k not in ("started_at", "first_minute_histogram")} | {"thermal": []}
    hashes = [content_hash(SessionReportIn.model_validate_json(json.dumps(x))) for x in (r, bare)]
    assert hashes == ["bc626d6ba7a5af58c6237236beccf306b3d2e44f7cabbab06441ea29c8897093",
                      "1883be32fc2cb3ab4da01934369bb1602f0a392bdbb2677cb3d6a226e4d11dd7"]


def test_versions_never_served_cost_a_lookup_each_and_no_reload(database_url: str) -> None:
    """The cache read every settings version ever served, every `settings_cache_s` and on any miss
    (once a second): junk versions forced reloads of a history anyone can make grow. Now a version
    is found by primary key, found or not kept (an LRU), and only a reload period ends that."""
    from service import store
    from service.db import make_engine, session_factory

    from .servers import seed_database

    seed_database(database_url)
    version = set_settings(database_url, "adreno-530", "high", 30)
    engine = make_engine(database_url)
    try:
        cache = store.SettingsCache(session_factory(engine), ttl_s=3600.0, miss_reload_s=3600.0)
        cache.refresh()
        assert cache.reloads == 1 and cache.lookups == 0
        assert cache.served("adreno-530", version) == store.Served("high", 30, "*")  # in force: loaded
        assert cache.lookups == 0
        for v in range(10**8, 10**8 + 50):  # junk: one lookup each, then known to be junk
            assert cache.served("adreno-530", v) is None
            assert cache.served("adreno-530", v) is None
        assert cache.lookups == 50 and cache.reloads == 1
        # a version made after the load (by another worker) is found by its first lookup
        newer = set_settings(database_url, "adreno-530", "medium", 30)
        assert cache.served("adreno-530", newer) == store.Served("medium", 30, "*")
        assert cache.lookups == 51 and cache.reloads == 1
        cache.prefetch([("adreno-530", 10**9), ("adreno-530", newer), ("adreno-640", 10**9)])
        assert cache.lookups == 53  # one query for the two not known
        small = store.SettingsCache(session_factory(engine), ttl_s=3600.0, max_versions=8)
        small.refresh()
        for v in range(100):
            small.served("adreno-530", 10**8 + v)
        assert len(small._versions) <= 8  # bounded, whatever is asked
    finally:
        engine.dispose()


def test_rebuild_help_says_that_ingest_waits_and_for_how_long() -> None:
    """`analytics rebuild` locks the tables ingest writes for the whole run: its help says so."""
    fidelity = str(Path(sys.executable).with_name("fidelity"))
    r = subprocess.run([fidelity, "analytics", "rebuild", "--help"], capture_output=True, text=True, timeout=60)
    assert r.returncode == 0, r.stderr
    text = " ".join(r.stdout.split())
    assert "ingest waits until the rebuild ends" in text and "per million raw reports" in text, text
