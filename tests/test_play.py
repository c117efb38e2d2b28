"""`fidelity play` for real: the arena rendered on this machine's GL (llvmpipe here) as a short
game session against a real `fidelity serve`, the governor live on the real frame times.

Runs are kept to a few seconds at a small size (CI has 2 cores), so the stability test is put on a
short clock (--stable-window 3 --stable-max 4: the governor leaves `stabilize` at the first tick
after 4 s, by its timeout: that rule's minimum wait is 4.5 s; the stability test itself, on
jittery and on load-stepped frames, is checked on a fake clock below) and one tier is forced slow
(--slow TIER:100: every frame there takes at least 100 ms of work, 10 FPS, far under 1.3 x 30), so
the switch away from it does not depend on how fast this machine happens to be."""

from __future__ import annotations

import json
import os
import random
import signal
import socket
import subprocess
import sys
import threading
import time
from collections.abc import Callable
from datetime import UTC, datetime, timedelta
from pathlib import Path

import numpy as np
import pytest
from sqlalchemy import create_engine, select

from client.analytics_queue import AnalyticsQueue, FlushResult
from client.frame_clock import FrameClock, PresentedFrame
from client.live_governor import LiveGovernor, make_governor
from client.play import PlayConfig, PlayResult, Switch, play
from client.play_plot import plot_play, y_top
from client.settings_client import bundled_defaults
from client.tier_costs import TABLE_FILE, load_tier_costs
from client.tier_costs_refresh import compute_tier_costs
from fidelity.cli import main
from governors import Prior, stability
from governors.stability import StabilityRule
from service.tables import SessionReport

from .servers import ADMIN_TOKEN, API_KEY, FIDELITY, HTTP, Server, session_report

PLAY_ARGS = ("--json", "--size", "160x90", "--stable-window", "3", "--stable-max", "4")


def _play(tmp_path: Path, *args: str, timeout: float = 120) -> tuple[dict, Path]:
    """`fidelity play` as a user runs it: its own process."""
    out = tmp_path / "out"
    cmd = [FIDELITY, "play", *PLAY_ARGS, "--state-dir", str(tmp_path / "state"), "--out", str(out), *args]
    p = subprocess.run(cmd, capture_output=True, text=True, timeout=timeout)
    assert p.returncode == 0, p.stderr[-3000:]
    return json.loads(p.stdout), out


def _play_here(tmp_path: Path, capsys: pytest.CaptureFixture[str], *args: str) -> dict:
    """The same command in this process (its GL context and renderer caches are warm: CI has 2 cores)."""
    capsys.readouterr()
    rc = main(["play", *PLAY_ARGS, "--state-dir", str(tmp_path / "state"), "--out", str(tmp_path / "out"),
               *args])
    assert rc == 0
    return json.loads(capsys.readouterr().out)


def _stored(server: Server, sid: str) -> list[SessionReport]:
    engine = create_engine(server.database_url)
    try:
        with engine.connect() as c:
            return list(c.execute(select(SessionReport).where(SessionReport.session_id == sid)))
    finally:
        engine.dispose()


def test_play_talk_against_a_real_server(server: Server, tmp_path: Path) -> None:
    s, out = _play(tmp_path, "--server", server.url, "--api-key", API_KEY, "--governor", "talk",
                   "--seconds", "7", "--slow", "ultra:100")
    assert s["settings"]["source"] == "server" and s["settings"]["profile"] == "generic-gles3-low"
    assert s["report"]["gpu"] == s["gl"]["renderer"]  # GL_RENDERER as the driver reports it
    # the talk's algorithm: stabilise at the top tier, then lower quality (uncapped) from there
    phases = [p["name"] for p in s["phases"]]
    assert phases[0] == "stabilize" and len(phases) >= 2 and phases[1] in ("search", "capped")
    # declared stable at the first tick at or after --stable-max that gives the governor's window
    # its next one-second sample: that tick or the one after (a tick closes at a presentation, so
    # a late tick is followed by a short one, under the second and not sampled)
    longest_s = s["max_frame_ms"] / 1000.0
    assert 4.0 <= s["phases"][0]["end_s"] <= 5.0 + longest_s + 0.01
    assert s["start_tier"] == "ultra"
    assert s["switches"] and s["switches"][0]["from_tier"] == "ultra" and s["switches"][0]["to_tier"] == "high"
    assert s["target_fps"] == 30  # stable at <= 10 FPS: the talk's rule picks 30

    rep = s["report"]
    assert s["upload"]["delivered"] == [rep["session_id"]] and s["upload"]["pending"] == 0
    row = _stored(server, rep["session_id"])
    assert len(row) == 1
    stored = row[0]
    assert sum(stored.frame_counts) == s["frames"] == sum(rep["frame_time_histogram"]["counts"])
    assert stored.final_tier == rep["final_tier"] != "ultra"
    assert stored.battery_start_pct is None and stored.drain_pct_per_h is None  # no battery here
    assert abs(rep["avg_fps"] - s["frames"] / rep["duration_s"]) < 0.01
    assert 7.0 <= rep["duration_s"] <= 7.0 + longest_s + 0.01
    # when it started, so that the service can refuse a replay of it after the raw retention
    started = datetime.fromisoformat(rep["started_at"])
    assert started.tzinfo is not None and timedelta(0) < datetime.now(UTC) - started < timedelta(minutes=5)
    # the stalled tier's frames are all in the >= 100 ms buckets
    h = dict(zip(rep["frame_time_histogram"]["edges_ms"], rep["frame_time_histogram"]["counts"], strict=True))
    assert h[100.0] + h[150.0] + h[250.0] + h[500.0] >= 3  # the service's fixed layout
    assert (out / "play.png").stat().st_size > 10_000
    assert json.loads((out / "play.json").read_text())["report"]["session_id"] == rep["session_id"]


@pytest.mark.parametrize("database_url", ["sqlite"], indirect=True)
def test_play_fidelity_starts_from_the_served_tier_and_steps_down(server: Server, tmp_path: Path,
                                                                  capsys: pytest.CaptureFixture[str]) -> None:
    """The server pins llvmpipe's profile to medium; medium is made slow; the fidelity governor
    starts there capped (the prior) and its fast step-down leaves it within a few seconds."""
    r = HTTP.put(f"{server.url}/v1/admin/gpus/generic-gles3-low/settings",
                  json={"tier": "medium", "target_fps": 30, "reason": "test"},
                  headers={"Authorization": f"Bearer {ADMIN_TOKEN}"})
    assert r.status_code == 200, r.text
    s = _play_here(tmp_path, capsys, "--server", server.url, "--api-key", API_KEY, "--governor", "fidelity",
                   "--seconds", "5", "--slow", "medium:100")
    assert s["settings"]["tier"] == "medium" and s["start_tier"] == "medium"
    assert s["phases"][0]["name"] == "verify"
    assert s["switches"][0]["from_tier"] == "medium" and s["switches"][0]["to_tier"] == "low"
    # three ticks over budget, then down (a tick closes at the first presentation after its end)
    assert s["switches"][0]["t_s"] <= 3.0 + s["max_frame_ms"] / 1000.0 + 0.01
    first = s["timeline"][0]
    assert first["tier"] == "medium" and first["cap_fps"] == 30 and first["work_ms"] >= 99.0
    rep = s["report"]
    assert rep["tier"] == "medium" and rep["final_tier"] == "low"
    assert len(_stored(server, rep["session_id"])) == 1


@pytest.mark.parametrize("database_url", ["sqlite"], indirect=True)
def test_play_offline_queues_the_report_and_the_next_start_delivers_it(
        server: Server, tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    s = _play_here(tmp_path, capsys, "--seconds", "2", "--governor", "fidelity")
    assert s["settings"]["source"] == "bundled" and s["start_tier"] == "very-low"
    sid = s["report"]["session_id"]
    assert s["upload"]["pending"] == 1 and (tmp_path / "state" / "queue" / "pending" / f"{sid}.json").is_file()
    s2 = _play_here(tmp_path, capsys, "--server", server.url, "--api-key", API_KEY, "--seconds", "1")
    assert s2["upload"]["earlier_delivered"] == 1 and s2["upload"]["pending"] == 0
    assert len(_stored(server, sid)) == 1 and len(_stored(server, s2["report"]["session_id"])) == 1


class _Silent:
    """A server that accepts connections, reads each request's first line and never answers."""

    def __init__(self) -> None:
        self.sock = socket.socket()
        self.sock.bind(("127.0.0.1", 0))
        self.sock.listen(16)
        self.url = f"http://127.0.0.1:{self.sock.getsockname()[1]}"
        self.requests: list[str] = []  # first lines, in arrival order
        self._conns: list[socket.socket] = []
        threading.Thread(target=self._serve, daemon=True).start()

    def _serve(self) -> None:
        while True:
            try:
                c, _ = self.sock.accept()
            except OSError:
                return  # closed
            self._conns.append(c)
            self.requests.append(c.recv(4096).split(b"\r\n", 1)[0].decode(errors="replace"))

    def close(self) -> None:
        self.sock.close()
        for c in self._conns:
            c.close()


def test_play_on_a_server_that_never_answers_starts_within_the_settings_deadline(
        tmp_path: Path, gl: object) -> None:
    """The server accepts connections and never replies, and an earlier session's report waits in
    the queue: settings are asked for first and the game's first frame comes after the settings
    deadline (then the bundled settings), not after the queue's upload timeout as well; the queue
    is tried after the game and both reports stay queued. The time bound's slack is generous (a
    loaded 2-core CI machine builds the renderer too): before, the queue's 10 s upload and 3 x 3 s
    of settings attempts came first (about 20 s)."""
    srv = _Silent()
    try:
        state = tmp_path / "state"
        earlier = "earlier-" + "0" * 12
        AnalyticsQueue(state / "queue", srv.url, API_KEY).enqueue(session_report(earlier))
        deadline = 2.0
        res = play(PlayConfig(server=srv.url, seconds=1.0, size=(160, 90), governor="fidelity",
                              state_dir=state, api_key=API_KEY, settings_deadline_s=deadline))
    finally:
        srv.close()
    assert res.settings.source == "bundled" and "Timeout" in (res.settings.error or "")
    gets = [i for i, r in enumerate(srv.requests) if r.startswith("GET /v1/settings?")]
    posts = [i for i, r in enumerate(srv.requests) if r.startswith("POST /v1/analytics/sessions ")]
    assert gets and posts and max(gets) < min(posts), srv.requests  # settings first, the queue after
    assert res.settings_s < deadline + 1.5, res.settings_s
    assert res.first_frame_s < deadline + 8.0, res.first_frame_s
    assert res.earlier_pending == 1 and res.flush.pending == 2 and res.flush.delivered == []
    assert (state / "queue" / "pending" / f"{earlier}.json").is_file()


def _play_then_sigint(tmp_path: Path, *args: str, second_when: Callable[[], bool] | None = None
                      ) -> tuple[int, str, str]:
    """`fidelity play` as its own process, Ctrl-C (SIGINT) once it has rendered for 2 s; with
    `second_when`, a second Ctrl-C once that holds. Returns exit status, stdout, stderr."""
    out_path, err_path = tmp_path / "stdout.txt", tmp_path / "stderr.txt"
    cmd = [FIDELITY, "play", "--size", "160x90", "--seconds", "120", "--state-dir", str(tmp_path / "state"),
           "--out", str(tmp_path / "out"), *args]
    with out_path.open("w") as out, err_path.open("w") as err:
        proc = subprocess.Popen(cmd, stdout=out, stderr=err, env={**os.environ, "PYTHONUNBUFFERED": "1"})
        try:
            deadline = time.monotonic() + 90
            while "\nstart: " not in "\n" + out_path.read_text():  # logged right before the first frame
                assert proc.poll() is None and time.monotonic() < deadline, err_path.read_text()[-3000:]
                time.sleep(0.2)
            time.sleep(2.0)
            proc.send_signal(signal.SIGINT)
            if second_when is not None:
                while not second_when():
                    assert proc.poll() is None and time.monotonic() < deadline, out_path.read_text()
                    time.sleep(0.05)
                proc.send_signal(signal.SIGINT)
            rc = proc.wait(60)
        finally:
            if proc.poll() is None:
                proc.kill()
                proc.wait()
    return rc, out_path.read_text(), err_path.read_text()


@pytest.mark.parametrize("database_url", ["sqlite"], indirect=True)
def test_play_quit_with_ctrl_c_reports_the_session(server: Server, tmp_path: Path) -> None:
    """The player quitting is the normal end of a session: Ctrl-C after a few seconds of a 120 s
    session ends it with the shell's 130, no traceback, the timeline marked interrupted, and the
    session's one report stored (before: a traceback and no report anywhere)."""
    rc, out, err = _play_then_sigint(tmp_path, "--server", server.url, "--api-key", API_KEY)
    assert rc == 130, err[-3000:]
    assert "Traceback" not in out + err, err[-3000:]
    assert "session (interrupted):" in out
    s = json.loads((tmp_path / "out" / "play.json").read_text())
    assert s["interrupted"] is True and 2.0 <= s["duration_s"] < 120.0 and s["frames"] > 0
    sid = s["report"]["session_id"]
    assert f"report {sid}: delivered" in out
    assert len(_stored(server, sid)) == 1
    assert list((tmp_path / "state" / "queue" / "pending").glob("*.json")) == []


def test_play_second_ctrl_c_during_the_upload_keeps_the_report_queued(tmp_path: Path) -> None:
    """Ctrl-C, then Ctrl-C again while the report's upload hangs (a server that never answers):
    exit 130, no traceback, and the report is in the queue for the next start."""
    srv = _Silent()
    try:
        rc, out, err = _play_then_sigint(
            tmp_path, "--server", srv.url, "--api-key", API_KEY,
            second_when=lambda: any(r.startswith("POST /v1/analytics/sessions ") for r in srv.requests))
    finally:
        srv.close()
    assert rc == 130 and "Traceback" not in out + err, err[-3000:]
    s = json.loads((tmp_path / "out" / "play.json").read_text())
    sid = s["report"]["session_id"]
    assert s["interrupted"] is True and s["upload"]["error"] == "upload interrupted"
    pending = list((tmp_path / "state" / "queue" / "pending").glob("*.json"))
    assert [p.name for p in pending] == [f"{sid}.json"]
    assert json.loads(pending[0].read_text())["session_id"] == sid


@pytest.mark.parametrize("database_url", ["sqlite"], indirect=True)
def test_play_refuses_an_unsupported_gpu(server: Server, tmp_path: Path, monkeypatch: pytest.MonkeyPatch,
                                         capsys: pytest.CaptureFixture[str]) -> None:
    """GL_RENDERER says Mali-400 (a fake beside the real context: llvmpipe is supported; the
    settings come from the real server): one line, exit 2, nothing played or queued."""
    import renderer.context

    real = renderer.context.describe
    monkeypatch.setattr(renderer.context, "describe", lambda ctx: {**real(ctx), "renderer": "Mali-400 MP"})
    capsys.readouterr()
    rc = main(["play", "--size", "160x90", "--seconds", "2", "--state-dir", str(tmp_path / "state"),
               "--out", str(tmp_path / "out"), "--server", server.url, "--api-key", API_KEY])
    err = capsys.readouterr().err
    assert rc == 2, err
    assert err.startswith("fidelity play: error: this GPU cannot run the game: Mali-400 MP:"), err
    assert "OpenGL ES 2.0 only" in err and len(err.strip().splitlines()) == 1
    assert not (tmp_path / "state" / "queue" / "pending").exists()
    assert not (tmp_path / "out" / "play.json").exists()


@pytest.mark.parametrize("database_url", ["sqlite"], indirect=True)
def test_play_asked_as_another_gpu_prints_the_settings_once_and_the_probe_apart(
        server: Server, tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    """`--gpu`: the service is asked as an Adreno 640 and the report is that GPU's (the service
    stores it against what it served that GPU) while the frames are llvmpipe's; the settings line
    is printed once; the fidelity governor's 2 s uncapped probe (at 5 s) is kept out of the
    session's average and reported apart. The Adreno 640 is pinned to the lowest tier, which
    llvmpipe holds at 30 FPS here, so the governor keeps it and probes at 5 s."""
    r = HTTP.put(f"{server.url}/v1/admin/gpus/adreno-640/settings",
                  json={"tier": "very-low", "target_fps": 30, "reason": "test"},
                  headers={"Authorization": f"Bearer {ADMIN_TOKEN}"})
    assert r.status_code == 200, r.text
    capsys.readouterr()
    rc = main(["play", "--size", "160x90", "--stable-window", "3", "--stable-max", "4", "--seconds", "8",
               "--governor", "fidelity", "--gpu", "Adreno (TM) 640", "--server", server.url,
               "--api-key", API_KEY, "--state-dir", str(tmp_path / "state"), "--out", str(tmp_path / "out")])
    out = capsys.readouterr().out
    assert rc == 0
    assert sum(line.startswith("settings:") for line in out.splitlines()) == 1, out
    assert "asked the service as 'Adreno (TM) 640' (the frames are this machine's)" in out
    s = json.loads((tmp_path / "out" / "play.json").read_text())
    assert s["asked_as"] == "Adreno (TM) 640" and s["settings"]["profile"] == "adreno-640"
    assert s["gl"]["renderer"] != "Adreno (TM) 640"  # the frames: this machine's
    rep = s["report"]
    assert rep["gpu"] == "Adreno (TM) 640" and len(_stored(server, rep["session_id"])) == 1
    assert rep["probe_fps"] is None  # this machine's probe is no evidence of the Adreno 640's room
    un = s["uncapped"]
    assert un["frames"] > 0 and 1.5 <= un["seconds"] <= 3.5  # the probe, apart
    assert s["avg_fps"] <= s["target_fps"] * 1.05  # the session at its cap
    # the probe ran without one (how much faster than the cap depends on this machine's load: 31.5
    # FPS against 30 with the suite's other workers rendering beside it)
    assert any(sp["cap_fps"] is None and sp["frames"] > 0 for sp in s["timeline"]), s["timeline"]
    assert f"frames uncapped while the governor measured, {un['seconds']:.1f} s" in out
    # asked as a phone, the report holds the frames played under the cap: the probe's ran at this
    # machine's uncapped rate (hundreds of FPS), past any phone display, and the service refuses that
    assert sum(rep["frame_time_histogram"]["counts"]) == s["frames"] - un["frames"]
    assert rep["avg_fps"] == pytest.approx(s["avg_fps"], rel=0.01) and rep["avg_fps"] <= 60


def test_play_help_reads_as_written(capsys: pytest.CaptureFixture[str]) -> None:
    with pytest.raises(SystemExit):
        main(["play", "--help"])
    out = capsys.readouterr().out
    assert "30 % headroom" in " ".join(out.split()) and "%%" not in out
    assert "--gpu STRING" in out


def test_play_plot_marks_the_frames_above_its_axis(tmp_path: Path) -> None:
    """A 900 ms tier-switch hitch among 30 FPS frames: the axis stops near the 99.5th percentile
    (about 50 ms here), and the hitch is drawn on its top edge with its value, not cut off; a 45 ms
    frame under the axis is drawn as a line like the rest. Synthetic frames: the plot is a function
    of the session's data, and no renderer makes a hitch of a chosen size on demand."""
    frames, t = [], 0.0
    for i in range(600):
        iv = 900.0 if i == 300 else 45.0 if i == 200 else 1000 / 30
        t += iv / 1000
        frames.append(PresentedFrame(t, iv, min(iv, 10.0) if i != 300 else 880.0, 5.0, 0.0))
    res = PlayResult(gl={"renderer": "test"}, anisotropy=1.0, settings=bundled_defaults(), governor="fidelity",
                     tier_names=["very-low", "low"], frames=frames, ticks=[],
                     switches=[Switch(round(frames[300].t_s, 3), "very-low", "low", 880.0)],
                     phases=[{"name": "verify", "start_s": 0.0, "end_s": t}], target_fps=30,
                     report={"final_tier": "low"}, earlier_pending=0, flush=FlushResult(),
                     start_tier="very-low", settings_s=0.0, first_frame_s=0.0)
    png = tmp_path / "play.png"
    marked = plot_play(res, png)
    top = y_top(np.array([f.interval_ms for f in frames]), 1000 / 30)
    assert 45.0 < top < 900.0
    assert marked == [(frames[300].t_s, 900.0)]
    assert png.stat().st_size > 10_000


def test_tier_cost_table_is_fresh() -> None:
    """The cost ladder the client ships (client/data/tier_costs.json) is what the simulator computes
    now; refresh it with `python -m client.tier_costs_refresh` when this fails."""
    from renderer.tiers import tier_names

    shipped, now = load_tier_costs(TABLE_FILE), compute_tier_costs()
    assert shipped.tiers == now.tiers == tuple(tier_names())  # the renderer's tiers, in order
    assert shipped.quality == now.quality and shipped.workload == now.workload
    assert shipped.nominal_cost == pytest.approx(now.nominal_cost, abs=2e-6)
    g = make_governor("talk", None)
    assert g.ctx.nominal_cost == shipped.nominal_cost and g.ctx.tier_names == shipped.tiers


def test_the_governor_adapter_does_not_load_the_simulator() -> None:
    """A game links the adapter and the governors, nothing of the simulator (nor scipy, the profiles)."""
    code = ("import sys, client.live_governor, client.play; "
            "print(sorted(m for m in sys.modules "
            "if m.split('.')[0] in ('scipy', 'device_profiles', 'simulator')))")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True, timeout=60,
                         cwd=Path(__file__).resolve().parents[1])
    assert json.loads(out.stdout.replace("'", '"')) == []


def _stabilize_end(work_ms: Callable[[float, random.Random], float], seconds: float) -> float | None:
    """`talk` (the default 60 s stability rule) on frames whose work is `work_ms(t, rng)`, through
    the live adapter on a fake clock; when it left `stabilize`, or None."""
    now = [0.0]
    clock = FrameClock(clock=lambda: now[0], sleep=lambda s: now.__setitem__(0, now[0] + s),
                       cpu_clock=lambda: now[0])
    live = LiveGovernor(make_governor("talk", None))
    rng = random.Random(7)
    while now[0] < seconds:
        clock.begin()
        now[0] += work_ms(now[0], rng) / 1e3
        live.frame(clock.present(live.decision.cap_fps))
        if live.governor.phase != "stabilize":
            return live.ticks[-1].obs.t_s
    return None


def test_stabilize_passes_on_frame_jitter_and_waits_out_load_steps() -> None:
    """What ended `stabilize` on llvmpipe (README "fidelity play"): per-frame jitter of +-25 % (what
    the real frames show in a steady stretch: per-second FPS within about 4 %) passes the stability
    test within seconds of its first chance (90 s); CPU load that steps the frame time 40 <-> 160 ms
    every 20 s (a shared machine's neighbours, as measured) is rightly not stable, and only the
    600 s wait ends it."""
    end = _stabilize_end(lambda t, rng: 57.0 * rng.uniform(0.75, 1.25), 120.0)
    assert end is not None and 90.0 <= end <= 100.0, end  # the slope's noise may cost a few ticks
    steps = _stabilize_end(lambda t, rng: (40.0 if int(t // 20) % 2 else 160.0) * rng.uniform(0.9, 1.1), 200.0)
    assert steps is None


def test_live_governor_sees_work_not_the_capped_interval() -> None:
    """A fake clock beside the real runs: 10 ms frames capped at 30 FPS are 33.3 ms apart; the
    governor's Observation says 10 ms of work per frame and 30 FPS delivered, capped."""
    now = [0.0]
    clock = FrameClock(clock=lambda: now[0], sleep=lambda s: now.__setitem__(0, now[0] + s),
                       cpu_clock=lambda: now[0])
    live = LiveGovernor(make_governor("fidelity", Prior(2, 30)))  # verify, capped, until its 5 s probe
    assert live.decision.cap_fps == 30
    frames = []
    while now[0] < 4.0:
        clock.begin()
        now[0] += 0.010
        frames.append(clock.present(live.decision.cap_fps))
        live.frame(frames[-1])
    assert len(live.ticks) == 4
    for k in live.ticks:
        assert k.obs.cap_fps == 30 and abs(k.obs.gpu_ms - 10.0) < 1e-6 and abs(k.obs.fps - 30.0) < 0.5
        assert k.phase == "verify" and abs(k.obs.elapsed_ms - 1000.0) < 34.0
    f = frames[-1]
    assert abs(f.interval_ms - 1000 / 30) < 1e-6 and abs(f.slept_ms - (1000 / 30 - 10.0)) < 1e-6
    assert abs(f.work_ms - 10.0) < 1e-6


def test_play_usage_errors(tmp_path: Path, monkeypatch: pytest.MonkeyPatch,
                           capsys: pytest.CaptureFixture[str]) -> None:
    monkeypatch.chdir(tmp_path)
    monkeypatch.setenv("HOME", str(tmp_path))
    monkeypatch.delenv("FIDELITY_API_KEY", raising=False)
    monkeypatch.delenv("FIDELITY_CLIENT_DIR", raising=False)
    for args, msg in [
        (["--size", "big"], "expected WIDTHxHEIGHT"),
        (["--seconds", "0"], "--seconds"),
        (["--slow", "mega:10"], "unknown tier"),
        (["--slow", "ultra"], "TIER:MS"),
        (["--stable-window", "2"], "--stable-window"),
        (["--stable-max", "-1"], "--stable-max"),
        (["--server", "http://127.0.0.1:9"], "ingest key"),
        (["--server", "ftp://x", "--api-key", "k"], "http://"),
        (["--model", "nope"], "--model"),
        (["--gpu", " "], "--gpu"),
    ]:
        assert main(["play", *args]) == 2, args
        err = capsys.readouterr().err
        assert err.startswith("fidelity play: error:") and msg in err, (args, err)
    assert list(tmp_path.iterdir()) == []  # refused before anything was created


def _fake_clock(overshoot_s: float = 0.0) -> tuple[list[float], FrameClock]:
    now = [0.0]

    def sleep(s: float) -> None:
        now[0] += s + overshoot_s

    return now, FrameClock(clock=lambda: now[0], sleep=sleep, cpu_clock=lambda: now[0])


def test_frame_cap_schedule_does_not_drift_and_late_frames_restart_it() -> None:
    now, clock = _fake_clock(overshoot_s=0.001)  # every sleep wakes 1 ms late
    frames = []
    for _ in range(300):
        clock.begin()
        now[0] += 0.010
        frames.append(clock.present(30))
    mean = sum(f.interval_ms for f in frames) / len(frames)
    assert abs(mean - 1000 / 30) < 0.01  # a naive "sleep for the rest" would average 34.3 ms
    clock.begin()
    now[0] += 0.050  # one frame over budget: presented at once, no burst of short frames after it
    late = clock.present(30)
    assert abs(late.work_ms - 50.0) < 1e-6 and late.slept_ms == 0.0
    clock.begin()
    now[0] += 0.010
    nxt = clock.present(30)
    assert abs(nxt.interval_ms - (1000 / 30 + 1.0)) < 1e-6  # a full budget after the late one


def test_short_stability_rule_keeps_the_test_shape() -> None:
    rule = StabilityRule.with_window(3)
    assert (rule.window_s, rule.min_wait_s, rule.max_wait_s) == (3, 4.5, 30.0)
    assert rule.max_slope_pct_per_min == 30.0 and rule.time_scale == 0.05
    assert StabilityRule.with_window(60) == stability.DEFAULT
    flat, drift = [10.0] * 3, [10.0, 10.1, 10.2]  # 2 % over the window: what 60 s would call drift
    assert stability.is_stable(flat, 4.5, rule) and not stability.is_stable(flat, 4.0, rule)
    assert not stability.is_stable(drift, 5.0, rule) and stability.is_stable(drift, 30.0, rule)
    with pytest.raises(ValueError):
        StabilityRule.with_window(2)
