"""`fidelity play`: the arena renderer run as a game, with the talk's algorithm live on real frames.

A session, as a game would run one:
1. fetch this GPU's settings (GL_RENDERER as the driver reports it) within a short deadline
   (`SETTINGS_DEADLINE_S`), or the offline fallback: nothing else stands between the player and
   the first frame (an unresponsive server costs the deadline, not the queue's upload timeout too);
2. build the renderer at the tier the governor starts from and render continuously, the units
   moving with session time; each frame's work is timed and, when capped, the loop sleeps to the
   frame budget (`FrameClock`);
3. once a second the governor (`talk` or `fidelity`, the simulator's own classes) gets the tick's
   Observation and decides tier and cap (`LiveGovernor`); a new tier rebuilds the renderer's
   shader programs there and then, and the player sees that hitch in the frame times;
4. at the end one session report is written to the queue and the queue is flushed: this report
   with those earlier sessions left there (a crash or no network last time), after the game.

The player quitting (Ctrl-C, KeyboardInterrupt) ends the session early, not the report: once a
frame was shown the session is reported as played so far (`PlayResult.interrupted`); the report is
on disk before the upload is tried, so a second Ctrl-C during the upload leaves it queued. A GPU
the service does not support (OpenGL ES 2.0 only) does not start at all (`UnsupportedGPU`).

Asked as another GPU (`PlayConfig.gpu`, `fidelity play --gpu`), the settings and the report are
that GPU's string while the frames stay this machine's: a way to see what the service serves a
phone, and how the governor reacts, not that phone's frame rate.

The session's average is the frames played under a cap; the frames the governor presented
uncapped (its probes and, for `talk`, the wait for stability: measuring, not playing at the target)
are reported apart (`PlayResult.uncapped`). The session report the service gets holds every frame
(its histogram is the whole session's) and the probe's FPS in `probe_fps`. Asked as another GPU,
the report holds the frames played under the cap only and no `probe_fps`: the uncapped frames are
this machine's (hundreds of FPS on a desktop), which no phone display presents; the service would
take them as that GPU's evidence, or refuse the report as past the phone's display.

There is no display: presentation is the end of the frame's work (`ctx.finish()`) and the refresh
the governor assumes is 60 Hz, a phone's. There is no thermal headroom signal here either
(headroom 0, no thermal samples) and, on a machine without a battery, no battery level (null).
"""

from __future__ import annotations

import signal
import threading
import time
import uuid
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from dataclasses import dataclass, field, replace
from datetime import UTC, datetime, timedelta
from pathlib import Path

import numpy as np

from client.analytics_queue import AnalyticsQueue, FlushResult
from client.battery import read_battery
from client.frame_clock import FrameClock, PresentedFrame
from client.live_governor import LiveGovernor, Tick, make_governor
from client.session_report import build_report, device_model, os_version
from client.settings_client import Settings, SettingsClient
from client.tier_costs import load_tier_costs
from governors import Prior
from governors.stability import StabilityRule

APP_VERSION = "fidelity-play-0.1"  # a release id as the service takes it (no spaces)
REFRESH_HZ = 60
SETTINGS_DEADLINE_S = 5.0  # the longest a game start waits for its settings
QUEUE_TIMEOUT_S = 5.0  # per upload at the end of the session
ANISOTROPY = 4.0  # the renderer's default
# Mesa llvmpipe (22.3 here) spends seconds, up to minutes, on some frames with anisotropic filtering
# on: deterministic at given scene times and render sizes, in the units pass (the tiny triangles'
# derivatives), gone with it off (bench/play_ladder.py measures one such frame both ways). A game
# would ship the same driver workaround.
LLVMPIPE_ANISOTROPY = 1.0


class UnsupportedGPU(Exception):
    """The service says this GPU cannot run the game (its `reason`): no session is played."""


def anisotropy_for(gl_renderer: str) -> float:
    return LLVMPIPE_ANISOTROPY if "llvmpipe" in gl_renderer.lower() else ANISOTROPY


@dataclass(frozen=True)
class PlayConfig:
    server: str | None
    seconds: float
    size: tuple[int, int]
    governor: str
    state_dir: Path
    api_key: str = ""
    model: str | None = "unit"
    stable_window_s: int = 60
    stable_max_s: float | None = None  # None: the window's scaled 600 s
    slow_ms: dict[str, float] = field(default_factory=dict)  # tier -> least work per frame (a hook)
    camera: str = "battle"
    settings_deadline_s: float = SETTINGS_DEADLINE_S
    gpu: str | None = None  # ask the service as this GL_RENDERER (default: this machine's)


@dataclass(frozen=True)
class Switch:
    t_s: float
    from_tier: str
    to_tier: str
    build_ms: float  # rebuilding the renderer (shader programs, targets) for the new tier


@dataclass(frozen=True)
class Span:
    """Consecutive control ticks with the same phase, tier and cap."""

    start_s: float
    end_s: float
    phase: str
    tier: str
    cap_fps: int | None
    frames: int
    fps: float
    work_ms: float


@dataclass
class PlayResult:
    gl: dict[str, str]
    anisotropy: float
    settings: Settings
    governor: str
    tier_names: list[str]
    frames: list[PresentedFrame]
    ticks: list[Tick]
    switches: list[Switch]
    phases: list[dict[str, object]]
    target_fps: int
    report: dict[str, object]
    earlier_pending: int  # reports of earlier sessions in the queue at the start
    flush: FlushResult
    start_tier: str
    settings_s: float  # the settings fetch, from the start of `play`
    first_frame_s: float  # the first frame's presentation, from the start of `play`
    interrupted: bool = False  # the player quit (Ctrl-C) before `seconds`
    capped: list[bool] = field(default_factory=list)  # per frame: presented under a cap
    asked_as: str | None = None  # the GPU string the service was asked as, when not this machine's

    def _fps(self, capped: bool) -> dict[str, float | int | None]:
        iv = [f.interval_ms for f, c in zip(self.frames, self.capped, strict=True) if c == capped]
        ms = sum(iv)
        return {"frames": len(iv), "seconds": round(ms / 1e3, 2),
                "fps": round(len(iv) * 1e3 / ms, 2) if ms > 0 else None}

    @property
    def uncapped(self) -> dict[str, float | int | None]:
        """The frames the governor presented without a cap (measuring), apart from the session's."""
        return self._fps(False)

    @property
    def avg_fps(self) -> float | None:
        """The session's average: the frames played under a cap (all of them when none was)."""
        played = self._fps(True)
        return played["fps"] if played["frames"] else self._fps(False)["fps"]  # type: ignore[return-value]

    @property
    def spans(self) -> list[Span]:
        out: list[Span] = []
        start = 0.0
        acc: list[Tick] = []
        for k in self.ticks:
            if acc and (acc[-1].phase, acc[-1].tier_before, acc[-1].obs.cap_fps) != \
                    (k.phase, k.tier_before, k.obs.cap_fps):
                out.append(self._span(start, acc))
                start, acc = acc[-1].obs.t_s, []
            acc.append(k)
        if acc:
            out.append(self._span(start, acc))
        return out

    def _span(self, start: float, ticks: list[Tick]) -> Span:
        frames = sum(k.obs.frames for k in ticks)
        ms = sum(k.obs.elapsed_ms for k in ticks)
        work = sum(k.obs.gpu_ms * k.obs.frames for k in ticks)
        return Span(start, ticks[-1].obs.t_s, ticks[-1].phase, self.tier_names[ticks[0].tier_before],
                    ticks[0].obs.cap_fps, frames, frames * 1000.0 / ms if ms else 0.0,
                    work / frames if frames else 0.0)

    def summary(self) -> dict[str, object]:
        iv = np.array([f.interval_ms for f in self.frames])
        work = np.array([f.work_ms for f in self.frames])
        return {
            "gl": self.gl,
            "asked_as": self.asked_as,
            "anisotropy": self.anisotropy,
            "settings": {"tier": self.settings.tier, "target_fps": self.settings.target_fps,
                         "settings_version": self.settings.settings_version,
                         "profile": self.settings.profile, "source": self.settings.source,
                         "rollout": self.settings.rollout.__dict__ if self.settings.rollout else None,
                         "error": self.settings.error},
            "governor": self.governor,
            "interrupted": self.interrupted,
            "start_tier": self.start_tier,
            "final_tier": self.report["final_tier"],
            "target_fps": self.target_fps,
            "frames": len(self.frames),
            "duration_s": self.report["duration_s"],
            "avg_fps": self.avg_fps,
            "uncapped": self.uncapped,
            "p50_frame_ms": round(float(np.median(iv)), 2) if iv.size else None,
            "p99_frame_ms": round(float(np.percentile(iv, 99)), 2) if iv.size else None,
            "max_frame_ms": round(float(iv.max()), 2) if iv.size else None,
            "p50_work_ms": round(float(np.median(work)), 2) if work.size else None,
            "phases": self.phases,
            "switches": [s.__dict__ for s in self.switches],
            "timeline": [s.__dict__ | {"fps": round(s.fps, 2), "work_ms": round(s.work_ms, 2),
                                       "start_s": round(s.start_s, 2), "end_s": round(s.end_s, 2)}
                         for s in self.spans],
            "report": self.report,
            "startup": {"settings_s": round(self.settings_s, 3), "first_frame_s": round(self.first_frame_s, 3)},
            "upload": {"earlier_pending": self.earlier_pending,
                       "earlier_delivered": len([x for x in self.flush.delivered
                                                 if x != self.report["session_id"]]),
                       "delivered": self.flush.delivered, "duplicates": self.flush.duplicates,
                       "rejected": self.flush.rejected, "pending": self.flush.pending,
                       "error": self.flush.error},
        }


def _probe_fps(result_gov: object, served_idx: int) -> float | None:
    """The last uncapped FPS the governor measured at the served tier (the report's probe_fps)."""
    steps = [s for s in getattr(result_gov, "search", []) if s.tier == served_idx]
    return float(steps[-1].fps) if steps else None


@contextmanager
def _sigint_deferred() -> Iterator[list[int]]:
    """Ctrl-C noted, not raised, within the block (the signals caught): the report is built and
    written whole even when the player presses it again. Only the main thread can set handlers."""
    caught: list[int] = []
    if threading.current_thread() is not threading.main_thread():
        yield caught
        return
    previous = signal.signal(signal.SIGINT, lambda signum, _frame: caught.append(signum))
    try:
        yield caught
    finally:
        signal.signal(signal.SIGINT, previous)


def play(cfg: PlayConfig, progress: Callable[[float, str], None] | None = None,
         log: Callable[[str], None] = lambda _: None) -> PlayResult:
    from renderer.arena_renderer import ArenaRenderer
    from renderer.context import describe, shared_context
    from renderer.tiers import load_tiers

    t_start = time.perf_counter()
    ctx = shared_context()
    gl = describe(ctx)
    tiers = load_tiers().tiers
    names = [t.name for t in tiers]
    table = load_tier_costs()
    if list(table.tiers) != names:  # the governor's tier indices are the renderer's
        raise RuntimeError(f"client/data/tier_costs.json has tiers {list(table.tiers)}, the renderer {names}: "
                           "refresh it (python -m client.tier_costs_refresh)")
    queue = AnalyticsQueue(cfg.state_dir / "queue", cfg.server, cfg.api_key, timeout_s=QUEUE_TIMEOUT_S)
    earlier_pending = len(queue.pending())  # uploaded after the game, with this session's report
    gpu = cfg.gpu or gl["renderer"] or "unknown"
    sc = SettingsClient(cfg.server, cfg.state_dir, gpu, device_model(),
                        os_version=os_version(), app_version=APP_VERSION, deadline_s=cfg.settings_deadline_s)
    settings = sc.fetch()
    settings_s = time.perf_counter() - t_start
    if not settings.supported:
        raise UnsupportedGPU(f"{gpu}: {settings.reason}")
    served = settings.tier or names[0]
    if served not in names:  # a tier this build does not have: the most conservative one it has
        log(f"settings: unknown tier {served!r}, playing {names[0]}")
        served = names[0]
    served_idx = names.index(served)
    rule = StabilityRule.with_window(cfg.stable_window_s)
    if cfg.stable_max_s is not None:
        rule = replace(rule, max_wait_s=cfg.stable_max_s)
    gov = make_governor(cfg.governor, Prior(served_idx, settings.target_fps), REFRESH_HZ, rule, table)
    live = LiveGovernor(gov)
    tier = live.decision.tier
    aniso = anisotropy_for(gl["renderer"])
    renderer = ArenaRenderer(ctx, tiers[tier], cfg.size, unit_model=cfg.model, anisotropy=aniso)
    renderer.render(0.0, cfg.camera, read_back=False)  # the loading screen: first-use compiles
    start_tier = names[tier]
    asked = f" (asked the service as {gpu!r}; the frames are this machine's)" if cfg.gpu else ""
    log(f"start: {names[tier]} ({cfg.governor}), {cfg.size[0]}x{cfg.size[1]}, {gl['renderer']}{asked}, "
        f"anisotropy {aniso:g}")
    battery_start = read_battery()
    clock = FrameClock()
    clock.restart()
    frames: list[PresentedFrame] = []
    capped: list[bool] = []
    switches: list[Switch] = []
    first_frame_s = 0.0
    interrupted = False
    try:
        while True:
            clock.begin()
            t = clock.now_s()
            renderer.render(t, cfg.camera, read_back=False)
            least = cfg.slow_ms.get(names[tier], 0.0)
            if least:
                left_ms = least - clock.work_ms()
                if left_ms > 0:
                    time.sleep(left_ms / 1e3)
            cap = live.decision.cap_fps
            f = clock.present(cap)
            if not frames:
                first_frame_s = time.perf_counter() - t_start
            frames.append(f)
            capped.append(bool(cap))
            d = live.frame(f)
            if progress is not None and d is not None:
                progress(min(f.t_s / cfg.seconds, 1.0), f"{names[tier]} {live.ticks[-1].obs.fps:.1f} FPS")
            if f.t_s >= cfg.seconds:
                break
            if d is not None and d.tier != tier:
                t0 = time.perf_counter()
                renderer.release()
                renderer = ArenaRenderer(ctx, tiers[d.tier], cfg.size, unit_model=cfg.model, anisotropy=aniso)
                build_ms = (time.perf_counter() - t0) * 1e3
                switches.append(Switch(round(f.t_s, 3), names[tier], names[d.tier], round(build_ms, 1)))
                tier = d.tier
    except KeyboardInterrupt:  # the player quit: the normal end of a game session, reported as such
        if not frames:
            raise  # nothing was played: no session to report
        interrupted = True
        log(f"interrupted at {frames[-1].t_s:.1f} s: reporting the session so far")
    finally:
        renderer.release()
    with _sigint_deferred() as again:
        duration = frames[-1].t_s
        live.finish(duration)
        battery_end = read_battery()
        reported = [f.interval_ms for f, c in zip(frames, capped, strict=True) if c or not cfg.gpu]
        if not reported:  # asked as another GPU and nothing played under a cap: every frame
            reported = [f.interval_ms for f in frames]
        report = build_report(
            session_id=uuid.uuid4().hex, install_id=sc.install_id, gpu=gpu,
            served_tier=served, settings_version=settings.settings_version,
            served_target_fps=settings.target_fps, intervals_ms=reported,
            duration_s=duration if len(reported) == len(frames) else sum(reported) / 1e3,
            final_tier=names[tier],
            # asked as another GPU, the probe measured this machine: no evidence of that GPU's room
            probe_fps=None if cfg.gpu else _probe_fps(gov, served_idx),
            battery_start=battery_start, battery_end=battery_end, app_version=APP_VERSION,
            started_at=datetime.now(UTC) - timedelta(seconds=duration))
        queue.enqueue(report)
    try:
        if again:  # quit again while the report was written: no upload, it waits for the next start
            raise KeyboardInterrupt
        flushed = queue.flush()  # this report and any earlier ones: the game has been played by now
    except KeyboardInterrupt:  # files go only once the service has answered for them: the rest stays queued
        interrupted = True
        flushed = FlushResult(pending=len(queue.pending()), error="upload interrupted")
    if earlier_pending:
        log(f"queue: {earlier_pending} report(s) of earlier sessions were pending; {flushed.pending} still are"
            + (f" ({flushed.error})" if flushed.error else ""))
    phases = [{"name": p.name, "start_s": round(p.start_s, 2), "end_s": round(p.end_s or duration, 2)}
              for p in gov.phases]
    return PlayResult(gl=gl, anisotropy=aniso, settings=settings, governor=cfg.governor, tier_names=names,
                      frames=frames, ticks=live.ticks, switches=switches, phases=phases,
                      target_fps=gov.target_fps, report=report, earlier_pending=earlier_pending, flush=flushed,
                      start_tier=start_tier, settings_s=settings_s, first_frame_s=first_frame_s,
                      interrupted=interrupted, capped=capped, asked_as=cfg.gpu)
