"""The client library against a real `fidelity serve` (SQLite and PostgreSQL): the settings client
(ETag/304, on-disk cache, minimum interval, offline fallback, back-off timing on an injected
clock), the analytics queue (a real process killed between write and upload, and between upload
and delete; a dead network; a report the service refuses), and reports with an unknown battery."""

from __future__ import annotations

import json
import os
import random
import signal
import socket
import subprocess
import sys
import time
import uuid
from collections.abc import Iterator
from pathlib import Path

import httpx
import pytest
from sqlalchemy import create_engine, select

from client.analytics_queue import AnalyticsQueue
from client.battery import read_battery
from client.session_recorder import SessionRecorder
from client.session_report import HIST_EDGES_MS, build_report, histogram
from client.settings_client import Settings, SettingsClient, backoff_s, bundled_defaults
from contracts.thermal import max_thermal_samples
from service.tables import SessionReport

from .fake_clock import FakeClock
from .servers import (
    ADMIN,
    ADMIN_TOKEN,
    API_KEY,
    HTTP,
    Server,
    base_env,
    free_port,
    seed_database,
    served,
    session_report,
    set_settings,
    warm,
)

REPO = Path(__file__).resolve().parents[1]
GPU = "Adreno (TM) 530"
MODEL = "Samsung Galaxy S7 (Snapdragon 820)"


def _client(url: str | None, state: Path, clock: FakeClock, **kw: object) -> SettingsClient:
    return SettingsClient(url, state, GPU, MODEL, clock=clock, sleep=clock.sleep,
                          rng=random.Random(0), **kw)  # type: ignore[arg-type]


def _dead_url() -> str:
    return f"http://127.0.0.1:{free_port()}"  # nothing listens there: connection refused


def _stored(server: Server, session_id: str) -> list[SessionReport]:
    engine = create_engine(server.database_url)
    try:
        with engine.connect() as c:
            return list(c.execute(select(SessionReport).where(SessionReport.session_id == session_id)))
    finally:
        engine.dispose()


# -- settings ------------------------------------------------------------------------------
def test_settings_etag_304_cache_interval_and_change(server: Server, tmp_path: Path) -> None:
    clock = FakeClock()
    sc = _client(server.url, tmp_path, clock, min_interval_s=300.0)
    first = sc.fetch()
    assert first.source == "server" and sc.requests == 1
    assert first.profile == "adreno-530" and first.knobs  # a known tier comes with its knobs
    cached = json.loads((tmp_path / "settings.json").read_text())
    assert cached["etag"] and cached["body"]["tier"] == first.tier

    again = sc.fetch()  # within the minimum interval: no request at all
    assert again.source == "cache" and sc.requests == 1 and again.tier == first.tier

    clock.t += 301.0  # past it: a conditional request, answered 304 by the real server
    nm = sc.fetch()
    assert nm.source == "not-modified" and sc.requests == 2 and nm.tier == first.tier

    # the service changes this GPU's settings: the old ETag no longer matches, a 200 brings them
    new_tier = "very-low" if first.tier != "very-low" else "low"
    r = HTTP.put(f"{server.url}/v1/admin/gpus/adreno-530/settings",
                  json={"tier": new_tier, "target_fps": 30, "reason": "test"},
                  headers={"Authorization": f"Bearer {ADMIN_TOKEN}"})
    assert r.status_code == 200, r.text
    clock.t += 301.0
    changed = sc.fetch()
    assert changed.source == "server" and changed.tier == new_tier
    assert changed.settings_version > first.settings_version


def test_settings_offline_fallback_last_known_then_bundled(server: Server, tmp_path: Path) -> None:
    clock = FakeClock()
    known = _client(server.url, tmp_path / "a", clock).fetch()
    assert known.source == "server"
    down = _client(_dead_url(), tmp_path / "a", clock, min_interval_s=0.0).fetch()
    assert down.source == "last-known" and down.tier == known.tier and down.offline
    assert "ConnectError" in (down.error or "")

    fresh = _client(_dead_url(), tmp_path / "b", clock).fetch()  # never reached the service
    assert fresh.source == "bundled" and fresh.tier == bundled_defaults().tier == "very-low"
    assert _client(None, tmp_path / "c", clock).fetch().source == "bundled"

    # a cache of another GPU is not this one's
    other = SettingsClient(_dead_url(), tmp_path / "a", "Mali-G71", "x", clock=clock, sleep=clock.sleep)
    assert other.fetch().source == "bundled"


@pytest.mark.parametrize("gpu", ["Mali-400 MP", "PowerVR SGX 543MP3"])
def test_settings_unsupported_gpu_is_an_answer_not_a_failure(server: Server, tmp_path: Path, gpu: str) -> None:
    """An OpenGL ES 2.0-only GPU: the real service answers 200, "supported": false, no tier. That is
    cached like any answer (no failure, no back-off, no retry) and read back the same from the
    cache and from a 304; before, int(None) made it "malformed", three tries, the bundled tier."""
    clock = FakeClock()
    sc = SettingsClient(server.url, tmp_path, gpu, MODEL, clock=clock, sleep=clock.sleep, rng=random.Random(0))
    s = sc.fetch()
    assert s.source == "server" and s.error is None and sc.requests == 1 and clock.sleeps == []
    assert not s.supported and s.tier is None and s.target_fps is None
    assert "OpenGL ES 2.0 only" in (s.reason or "") and s.profile in ("mali-utgard", "powervr-sgx")
    cached = json.loads((tmp_path / "settings.json").read_text())
    assert cached["failures"] == 0 and cached["retry_at"] == 0.0 and cached["body"]["supported"] is False
    again = sc.fetch()  # within the minimum interval
    assert again.source == "cache" and not again.supported and again.reason == s.reason and sc.requests == 1
    clock.t += 301.0
    nm = sc.fetch()
    assert nm.source == "not-modified" and not nm.supported and nm.reason == s.reason and sc.requests == 2


def test_settings_malformed_200_is_not_retried(tmp_path: Path) -> None:
    """A 200 whose body lacks the tier's target: asking again gets the same body, so one request,
    then the fallback (the bundled tier), no sleep."""
    calls = []

    def handler(request: httpx.Request) -> httpx.Response:
        calls.append(request)
        return httpx.Response(200, json={"tier": "ultra", "settings_version": 3})

    clock = FakeClock()
    s = _client("http://stub", tmp_path, clock, max_attempts=3, transport=httpx.MockTransport(handler)).fetch()
    assert s.source == "bundled" and s.tier == bundled_defaults().tier and "malformed" in (s.error or "")
    assert len(calls) == 1 and clock.sleeps == []


def test_settings_backoff_timing_on_an_injected_clock(tmp_path: Path) -> None:
    clock = FakeClock()
    sc = _client(_dead_url(), tmp_path, clock, max_attempts=4, backoff_base_s=0.5, backoff_cap_s=3.0)
    s = sc.fetch()
    assert s.source == "bundled" and sc.requests == 4
    # between attempts: 0.5, 1, 2 s steps (capped at 3), each half fixed and half jittered
    assert len(clock.sleeps) == 3
    for k, d in enumerate(clock.sleeps):
        step = min(3.0, 0.5 * 2**k)
        assert step / 2 <= d <= step, (k, d)
    assert len(set(clock.sleeps)) == 3  # jittered, not a fixed schedule shared by every install
    # the failure carries over: a start within the persisted back-off makes no request
    retry_at = json.loads((tmp_path / "settings.json").read_text())["retry_at"]
    assert clock.t < retry_at <= clock.t + 3.0
    sc2 = _client(_dead_url(), tmp_path, clock, max_attempts=4, backoff_base_s=0.5, backoff_cap_s=3.0)
    assert sc2.fetch().source == "bundled" and sc2.requests == 0
    clock.t = retry_at + 0.01
    sc2.fetch()
    assert sc2.requests == 4


def test_backoff_is_exponential_capped_and_jittered() -> None:
    rng = random.Random(1)
    for attempt in range(12):
        step = min(60.0, 0.5 * 2**attempt)
        ds = [backoff_s(attempt, 0.5, 60.0, rng) for _ in range(50)]
        assert all(step / 2 <= d <= step for d in ds)
        assert max(ds) - min(ds) > step / 10  # actually spread


def test_settings_retry_after_is_honoured(tmp_path: Path) -> None:
    """A 503 with Retry-After (a stub transport: the real server does not send one) waits that long
    when it fits the fetch's deadline, and later starts wait for it too."""
    calls = []

    def handler(request: httpx.Request) -> httpx.Response:
        calls.append(request)
        return httpx.Response(503, headers={"Retry-After": "7"})

    clock = FakeClock()
    sc = _client("http://stub", tmp_path, clock, max_attempts=2, deadline_s=30.0,
                 transport=httpx.MockTransport(handler))
    assert sc.fetch().source == "bundled"
    assert len(calls) == 2 and clock.sleeps == [7.0]
    retry_at = json.loads((tmp_path / "settings.json").read_text())["retry_at"]
    assert retry_at - clock.t >= 7.0  # the server's wish outlasts our own back-off (<= 3 s here)


def test_settings_retry_after_past_the_deadline_falls_back_at_once(tmp_path: Path) -> None:
    """A 429 with Retry-After: 3600 must not hold the game start for an hour: the fetch falls back
    at once (no sleep), and the next start within the hour makes no request (the back-off on disk
    is the server's hour, not our own seconds)."""
    calls = []

    def handler(request: httpx.Request) -> httpx.Response:
        calls.append(request)
        return httpx.Response(429, headers={"Retry-After": "3600"})

    clock = FakeClock()
    stub = httpx.MockTransport(handler)
    s = _client("http://stub", tmp_path, clock, deadline_s=5.0, transport=stub).fetch()
    assert s.source == "bundled" and "429" in (s.error or "") and "deadline" in (s.error or "")
    assert len(calls) == 1 and clock.sleeps == []
    retry_at = json.loads((tmp_path / "settings.json").read_text())["retry_at"]
    assert retry_at == pytest.approx(clock.t + 3600.0)
    clock.t += 3500.0
    again = _client("http://stub", tmp_path, clock, deadline_s=5.0, transport=stub)
    assert again.fetch().source == "bundled" and again.requests == 0 and len(calls) == 1
    clock.t += 101.0
    assert again.fetch().source == "bundled" and again.requests == 1


def test_settings_deadline_bounds_a_server_that_never_answers(tmp_path: Path) -> None:
    """A server that accepts the connection and never replies (a hung process, a black-holing
    proxy): the real clock, real sockets; the fetch falls back within its deadline, not after
    3 attempts x 3 s of timeout plus the back-off (the slack is generous: a loaded CI machine)."""
    srv = socket.socket()
    srv.bind(("127.0.0.1", 0))
    srv.listen(16)  # the kernel completes the handshakes; nobody reads or answers
    try:
        url = f"http://127.0.0.1:{srv.getsockname()[1]}"
        sc = SettingsClient(url, tmp_path, GPU, MODEL, timeout_s=3.0, max_attempts=3, deadline_s=1.5)
        t0 = time.monotonic()
        s = sc.fetch()
        elapsed = time.monotonic() - t0
    finally:
        srv.close()
    assert s.source == "bundled" and "Timeout" in (s.error or ""), s.error
    assert sc.requests >= 1
    assert elapsed < 1.5 + 1.5, elapsed  # without the deadline: over 9 s


# -- settings of a staged rollout: the install's arm -----------------------------------------------
@pytest.fixture(scope="module")
def rollout_server(tmp_path_factory: pytest.TempPathFactory) -> Iterator[Server]:
    """A real server with staged rollouts on (the shared fixtures turn them off), SQLite."""
    url = f"sqlite:///{tmp_path_factory.mktemp('rollout-db') / 'service.sqlite3'}"
    seed_database(url)
    srv = Server(url, base_env(FIDELITY_ROLLOUTS="true"))
    srv.start()
    try:
        yield srv
    finally:
        srv.stop()


def test_settings_client_sends_its_install_id_and_gets_its_arm(rollout_server: Server, tmp_path: Path) -> None:
    """A rollout of ultra over high to half of adreno-530's installs: each install's client gets
    its own arm (the one the service answers for that install id) with that arm's tier and version,
    so some installs play the canary; a later start revalidates the arm's own ETag (304)."""
    srv = rollout_server
    set_settings(srv.database_url, "adreno-530", "high", 30)
    clock = FakeClock()
    # a rollout's canary goes to installs the service knew when it started: these have played
    clients = [_client(srv.url, tmp_path / f"i{i}", clock) for i in range(24)]
    warm(srv.url, GPU, [sc.install_id for sc in clients])
    r = HTTP.post(f"{srv.url}/v1/admin/gpus/adreno-530/rollouts", headers=ADMIN, timeout=30,
                   json={"tier": "ultra", "reason": "test: client arms",
                         "plan": {"ramp": [0.5, 1.0], "control_evidence_share": 0.5}})
    assert r.status_code == 201, r.text
    ro = r.json()
    got: dict[str, Settings] = {}
    for sc in clients:
        s = sc.fetch()
        assert s.source == "server" and s.rollout is not None and s.rollout.id == ro["id"]
        direct = HTTP.get(f"{srv.url}/v1/settings", params={"gpu": GPU, "install_id": sc.install_id}).json()
        assert s.rollout.arm == direct["rollout"]["arm"]
        assert (s.tier, s.settings_version) == (direct["tier"], direct["settings_version"])
        assert s.tier == ("ultra" if s.rollout.arm == "canary" else "high")
        got[sc.install_id] = s
    arms = {s.rollout.arm for s in got.values() if s.rollout}
    assert arms == {"canary", "control"}  # P(24 installs in one arm of a 50 % split) = 1.2e-7
    assert len({s.settings_version for s in got.values()}) == 2  # each arm its own version

    clock.t += 301.0
    for i in range(4):
        sc = _client(srv.url, tmp_path / f"i{i}", clock)
        again = sc.fetch()
        assert again.source == "not-modified" and again.rollout == got[sc.install_id].rollout
        assert again.tier == got[sc.install_id].tier

    # aborted (or reverted): its canary installs are back on control at their next game start,
    # even one within min_interval_s of the last fetch (a canary answer is asked about every start);
    # a control install keeps its cached answer for the interval, as before
    for i in range(4, 24):  # every install fetched at this time: all within the interval below
        _client(srv.url, tmp_path / f"i{i}", clock).fetch()
    r = HTTP.post(f"{srv.url}/v1/admin/rollouts/{ro['id']}/abort", headers=ADMIN, timeout=30,
                   json={"reason": "test: back to control"})
    assert r.status_code == 200, r.text
    clock.t += 10.0
    for i in range(24):
        sc = _client(srv.url, tmp_path / f"i{i}", clock)
        was = got[sc.install_id]
        now = sc.fetch()
        assert now.tier == "high", (was.rollout, now)
        if was.rollout and was.rollout.arm == "canary":
            assert now.source == "server" and now.rollout is None, now
        else:  # the cached control answer (the same settings) until the interval is over
            assert now.source == "cache" and now.settings_version == was.settings_version, now


def test_install_id_is_made_once_and_kept(tmp_path: Path) -> None:
    a = _client(None, tmp_path, FakeClock()).install_id
    b = _client(None, tmp_path, FakeClock()).install_id
    assert a == b and a.startswith("inst-") and len(a) == 29
    assert _client(None, tmp_path / "other", FakeClock()).install_id != a


# -- the queue -----------------------------------------------------------------------------
def _report(url: str, sid: str, **over: object) -> dict:
    """A report on what the server serves the GPU now (the service checks that it is)."""
    return session_report(sid, served(url, GPU), install_id="inst-queue", **over)


def _driver(*args: str) -> subprocess.Popen[str]:
    return subprocess.Popen([sys.executable, "-m", "tests.queue_driver", *args], cwd=REPO,
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                            env={**os.environ, "PYTHONPATH": str(REPO)})


def _kill_when(proc: subprocess.Popen[str], line: str) -> None:
    assert proc.stdout is not None
    got = proc.stdout.readline().strip()
    assert got == line, (got, proc.stderr.read() if proc.poll() is not None and proc.stderr else "")
    proc.send_signal(signal.SIGKILL)
    proc.wait(10)
    assert proc.returncode == -signal.SIGKILL


def _flush_in_new_process(qdir: Path, url: str) -> dict:
    out = subprocess.run([sys.executable, "-m", "tests.queue_driver", "flush", str(qdir), url, API_KEY],
                         cwd=REPO, capture_output=True, text=True, timeout=60, check=True,
                         env={**os.environ, "PYTHONPATH": str(REPO)})
    return json.loads(out.stdout)


def test_queue_killed_between_write_and_upload_uploads_once(server: Server, tmp_path: Path) -> None:
    sid = f"crash-{uuid.uuid4().hex[:12]}"
    proc = _driver("write-then-hang", str(tmp_path), server.url, API_KEY, json.dumps(_report(server.url, sid)))
    _kill_when(proc, "written")
    assert (tmp_path / "pending" / f"{sid}.json").is_file()  # survived the kill
    assert _stored(server, sid) == []  # never uploaded

    first = _flush_in_new_process(tmp_path, server.url)  # the next start
    assert first == {"uploaded": [sid], "duplicates": [], "pending": 0, "error": None}
    again = _flush_in_new_process(tmp_path, server.url)
    assert again["uploaded"] == [] and again["pending"] == 0
    assert len(_stored(server, sid)) == 1


def test_queue_killed_between_upload_and_delete_stores_once(server: Server, tmp_path: Path) -> None:
    sid = f"crash-{uuid.uuid4().hex[:12]}"
    proc = _driver("upload-then-hang", str(tmp_path), server.url, API_KEY, json.dumps(_report(server.url, sid)))
    _kill_when(proc, "posted")
    assert (tmp_path / "pending" / f"{sid}.json").is_file()  # the service has it; the file too
    assert len(_stored(server, sid)) == 1

    res = _flush_in_new_process(tmp_path, server.url)  # re-sent with the same session id
    assert res == {"uploaded": [], "duplicates": [sid], "pending": 0, "error": None}
    assert len(_stored(server, sid)) == 1


def test_queue_dead_network_loses_nothing_then_delivers_in_batches(server: Server, tmp_path: Path) -> None:
    sids = [f"net-{uuid.uuid4().hex[:12]}" for _ in range(5)]
    offline = AnalyticsQueue(tmp_path, _dead_url(), API_KEY, timeout_s=2.0, batch=2)
    for sid in sids:
        offline.enqueue(_report(server.url, sid))
    offline.enqueue(_report(server.url, sids[0], avg_fps=1.0))  # the same session again is the same report
    r = offline.flush()
    assert r.delivered == [] and r.pending == 5 and "ConnectError" in (r.error or "")

    online = AnalyticsQueue(tmp_path, server.url, API_KEY, batch=2)
    r = online.flush()
    assert sorted(r.uploaded) == sorted(sids) and r.pending == 0 and r.error is None
    assert all(len(_stored(server, sid)) == 1 for sid in sids)
    first_fps = _report(server.url, sids[0])["avg_fps"]
    assert first_fps != 1.0 and _stored(server, sids[0])[0].avg_fps == first_fps  # the first write kept


def test_queue_wrong_key_keeps_reports(server: Server, tmp_path: Path) -> None:
    q = AnalyticsQueue(tmp_path, server.url, "not-a-key")
    q.enqueue(_report(server.url, f"key-{uuid.uuid4().hex[:12]}"))
    r = q.flush()
    assert r.pending == 1 and r.error and r.error.startswith("HTTP 403")


def test_queue_sets_a_refused_report_aside_and_sends_the_rest(server: Server, tmp_path: Path) -> None:
    good, bad = f"ok-{uuid.uuid4().hex[:12]}", f"bad-{uuid.uuid4().hex[:12]}"
    q = AnalyticsQueue(tmp_path, server.url, API_KEY)
    q.enqueue(_report(server.url, good))
    q.enqueue(_report(server.url, bad, tier="no-such-tier"))
    r = q.flush()
    assert r.uploaded == [good] and r.rejected == [bad] and r.pending == 0
    assert (tmp_path / "rejected" / f"{bad}.json").is_file()
    assert "422" in (tmp_path / "rejected" / f"{bad}.error.txt").read_text()
    assert len(_stored(server, good)) == 1 and _stored(server, bad) == []


def test_queue_sets_aside_a_report_too_large_alone_and_sends_the_rest(server: Server, tmp_path: Path) -> None:
    """A report over the service's body limit (413 even alone; files go in name order, so it is
    first) moves to rejected/ and the queue goes on: it no longer blocks every later report."""
    big, good = f"a-big-{uuid.uuid4().hex[:12]}", f"b-ok-{uuid.uuid4().hex[:12]}"
    q = AnalyticsQueue(tmp_path, server.url, API_KEY)
    # ~3 MB of thermal samples: over FIDELITY_MAX_BODY_BYTES (2 MB by default)
    q.enqueue(_report(server.url, big, thermal=[{"t_s": float(t), "headroom": 0.5, "status": 0}
                                                for t in range(60_000)]))
    q.enqueue(_report(server.url, good))
    r = q.flush()
    assert r.rejected == [big] and r.uploaded == [good] and r.pending == 0 and r.error is None
    assert (tmp_path / "rejected" / f"{big}.json").is_file()  # kept, not lost
    assert "413" in (tmp_path / "rejected" / f"{big}.error.txt").read_text()
    assert len(_stored(server, good)) == 1 and _stored(server, big) == []


def test_queue_pending_is_capped_dropping_the_oldest(tmp_path: Path, caplog: pytest.LogCaptureFixture) -> None:
    """An install that never reaches the service keeps at most `max_pending` reports: the newest
    (file time, not name order: the names are random ids), the drop logged."""
    q = AnalyticsQueue(tmp_path, None, API_KEY, max_pending=3)
    sids = [f"{c}-{uuid.uuid4().hex[:12]}" for c in "zyxwv"]  # names sort opposite to the order written
    with caplog.at_level("WARNING", logger="client.analytics_queue"):
        for sid in sids:
            q.enqueue(session_report(sid))
            time.sleep(0.02)  # distinct file times (the kernel's are coarse)
    assert sorted(p.stem for p in q.pending()) == sorted(sids[2:])
    assert "dropped" in caplog.text and sids[0] in caplog.text and sids[1] in caplog.text
    assert q.flush().pending == 3


def test_queue_keeps_only_the_last_rejected(server: Server, tmp_path: Path) -> None:
    """Reports the real service refuses (422) are kept to look at, the last `max_rejected` of them."""
    q = AnalyticsQueue(tmp_path, server.url, API_KEY, max_rejected=2)
    bad = [f"{c}-bad-{uuid.uuid4().hex[:12]}" for c in "zyxw"]
    for sid in bad:
        q.enqueue(_report(server.url, sid, tier="no-such-tier"))
        time.sleep(0.02)
    r = q.flush()
    assert sorted(r.rejected) == sorted(bad) and r.pending == 0
    kept = sorted(p.name for p in (tmp_path / "rejected").iterdir())
    assert kept == sorted([f"{s}.json" for s in bad[2:]] + [f"{s}.error.txt" for s in bad[2:]])


def test_queue_keeps_reports_on_answers_that_are_not_about_them(tmp_path: Path) -> None:
    """A 404 (a wrong URL, a proxy) says nothing about the report: it stays pending."""
    stub = httpx.Client(transport=httpx.MockTransport(lambda req: httpx.Response(404, text="no route")))
    q = AnalyticsQueue(tmp_path, "http://stub", API_KEY, http=stub)
    q.enqueue(session_report(f"s-{uuid.uuid4().hex[:12]}"))
    r = q.flush()
    assert r.rejected == [] and r.pending == 1 and (r.error or "").startswith("HTTP 404")


# -- reports: histogram and unknown battery -------------------------------------------------------
def test_histogram_buckets_and_sum() -> None:
    iv = [5.0, 8.33, 16.0, 16.67, 33.0, 34.0, 250.0, 1e6]
    h = histogram(iv)
    assert h["edges_ms"] == list(HIST_EDGES_MS) and sum(h["counts"]) == len(iv)
    c = dict(zip(h["edges_ms"], h["counts"], strict=True))
    # the service's fixed layout (contracts.frame_histogram): 5 -> [4, 6), 8.33 -> [8, 8.5),
    # 16 -> [16, 16.5), 16.67 -> [16.5, 17), 33 -> [33, 34), 34 -> [34, 36), 250 and 1e6 -> [250, 500)
    # and [500, inf): the last bucket is open
    assert c[4.0] == 1 and c[8.0] == 1 and c[16.0] == 1 and c[16.5] == 1 and c[33.0] == 1
    assert c[34.0] == 1 and c[250.0] == 1 and c[500.0] == 1


def test_battery_reader(tmp_path: Path) -> None:
    assert read_battery(tmp_path / "missing") is None
    (tmp_path / "AC").mkdir()
    (tmp_path / "AC" / "type").write_text("Mains\n")
    assert read_battery(tmp_path) is None  # mains only: no battery
    bat = tmp_path / "BAT0"
    bat.mkdir()
    (bat / "type").write_text("Battery\n")
    (bat / "capacity").write_text("87\n")
    (bat / "status").write_text("Discharging\n")
    b = read_battery(tmp_path)
    assert b is not None and b.percent == 87.0 and not b.charging


def _unknown_battery_report(url: str, sid: str, gpu: str) -> dict:
    sv = served(url, gpu)  # the service checks that a report is on what it was served
    return build_report(session_id=sid, install_id=f"inst-{sid[-6:]}", gpu=gpu, served_tier=sv["tier"],
                        settings_version=sv["settings_version"], served_target_fps=sv["target_fps"],
                        intervals_ms=[33.4] * 27000, duration_s=900.0, final_tier=sv["tier"], probe_fps=None,
                        battery_start=None, battery_end=None, app_version="test")


def test_unknown_battery_is_accepted_and_never_counts_as_drain(server: Server) -> None:
    sid = f"nobat-{uuid.uuid4().hex[:12]}"
    rep = _unknown_battery_report(server.url, sid, GPU)
    assert rep["battery_start_pct"] is None and rep["charging"] is False
    r = HTTP.post(f"{server.url}/v1/analytics/sessions", json=rep, headers={"X-Api-Key": API_KEY})
    assert r.status_code == 200 and r.json()["accepted"] == 1, r.text
    row = _stored(server, sid)[0]
    assert row.battery_start_pct is None and row.drain_pct_per_h is None
    # one level known and the other not is not a report
    half = {**rep, "session_id": f"half-{uuid.uuid4().hex[:12]}", "battery_end_pct": 50.0}
    r = HTTP.post(f"{server.url}/v1/analytics/sessions", json=half, headers={"X-Api-Key": API_KEY})
    assert r.status_code == 422 and "both" in r.text


@pytest.mark.parametrize("known", [True, False])
def test_policy_ignores_unknown_drain(server: Server, known: bool) -> None:
    """Sessions on target draining 80 %/h step a GPU down; the same sessions with the battery
    unknown leave it alone (the control shows the test can fail)."""
    gpu = "Adreno (TM) 540"
    before = HTTP.get(f"{server.url}/v1/settings", params={"gpu": gpu}).json()
    reports = []
    for i in range(8):
        rep = _unknown_battery_report(server.url, f"drain-{known}-{i}-{uuid.uuid4().hex[:8]}", gpu)
        rep.update(tier=before["tier"], settings_version=before["settings_version"],
                   final_tier=before["tier"])
        if known:
            rep.update(battery_start_pct=90.0, battery_end_pct=70.0)  # 80 %/h over 15 min
        reports.append(rep)
    r = HTTP.post(f"{server.url}/v1/analytics/sessions", json={"sessions": reports},
                   headers={"X-Api-Key": API_KEY})
    assert r.status_code == 200 and r.json()["accepted"] == 8, r.text
    r = HTTP.post(f"{server.url}/v1/admin/recompute", headers={"Authorization": f"Bearer {ADMIN_TOKEN}"})
    changed = [c for c in r.json()["changed"] if c["profile"] == "adreno-540"]
    if known:
        assert changed and "drain" in changed[0]["reason"]
    else:
        assert changed == []


def test_a_recorder_read_every_second_reports_what_the_service_takes(server: Server, tmp_path: Path) -> None:
    """A game that reads the thermal headroom once a second for 15 minutes: the report keeps at
    most what the service takes (it refused all 900 readings before), a spike between two kept
    readings is not lost, and the service stores the report."""
    client = _client(server.url, tmp_path, FakeClock())
    settings = client.fetch()
    assert settings.target_fps, settings
    rec = SessionRecorder.start(client, settings, battery=lambda: None)
    fps = settings.target_fps
    for i in range(fps * 900):
        rec.frame(1000.0 / fps)
        if i % fps == 0:
            hot = i == fps * 601  # a second after a kept reading
            rec.thermal(headroom=0.95 if hot else 0.4, status=3 if hot else 0)
    report = rec.finish()
    thermal = report["thermal"]
    assert isinstance(thermal, list) and 170 <= len(thermal) <= max_thermal_samples(900.0)
    assert [(round(t["t_s"]), t["headroom"]) for t in thermal if t["status"] == 3] == [(601, 0.95)]
    r = HTTP.post(f"{server.url}/v1/analytics/sessions", headers={"X-Api-Key": API_KEY}, json=report)
    assert r.status_code == 200, r.text
    assert len(_stored(server, str(report["session_id"]))) == 1
