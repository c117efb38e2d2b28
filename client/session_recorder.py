"""`SessionRecorder`: what a game measures during one session, turned into the report the service
takes (`client.session_report`). The game passes only what it measured:

- each presented frame's interval (`frame(ms)`), from which the histogram, the frame count, the
  duration and the average FPS follow, so they cannot disagree (the service checks that they do
  not);
- thermal readings when the platform has them (`thermal(headroom, status)`: Android's
  `getThermalHeadroom` and `getCurrentThermalStatus`), stamped with the session time so far;
- the battery, read at the start and at the end through a callable (default `client.battery`,
  Linux's power_supply; a game on a phone passes the OS's reading); unknown gives null levels;
- the tier it ended on and an uncapped probe's FPS, when its governor has them.

What the service must get back exactly as it served it (the tier, the target, the settings
version), and what identifies the install and the device (install id, GL_RENDERER, device model,
release), come from the `Settings` and the `SettingsClient` that fetched them
(`SessionRecorder.start`), never retyped by hand.
"""

from __future__ import annotations

import math
import uuid
from collections.abc import Callable
from datetime import UTC, datetime, timedelta

from client.battery import BatteryReading, read_battery
from client.session_report import build_report
from client.settings_client import Settings, SettingsClient
from contracts.thermal import THERMAL_EVERY_S


class SessionRecorder:
    def __init__(self, settings: Settings, *, install_id: str, gpu: str, device_model: str,
                 app_version: str = "", os_version: str | None = None,
                 battery: Callable[[], BatteryReading | None] = read_battery,
                 now: Callable[[], datetime] = lambda: datetime.now(UTC),
                 session_id: str | None = None) -> None:
        if not settings.supported or settings.tier is None or settings.target_fps is None:
            raise ValueError(f"no session on an unsupported GPU ({settings.reason})")
        self.settings = settings
        self.install_id, self.gpu, self.device_model = install_id, gpu, device_model
        self.app_version, self.os_version = app_version, os_version
        self.session_id = session_id or uuid.uuid4().hex
        self._battery = battery
        self._now = now
        self.intervals_ms: list[float] = []
        self.thermal_samples: list[dict[str, float | int]] = []
        self.elapsed_s = 0.0
        self.started_at = now()
        self.battery_start = battery()

    @classmethod
    def start(cls, client: SettingsClient, settings: Settings, **kw: object) -> SessionRecorder:
        """A session on `settings` as `client` fetched them: its install id, GPU string, device
        model, OS and release are the report's."""
        p = client.params
        return cls(settings, install_id=client.install_id, gpu=p["gpu"], device_model=p["device_model"],
                   app_version=p.get("app_version", ""), os_version=p.get("os"), **kw)  # type: ignore[arg-type]

    def frame(self, interval_ms: float) -> None:
        """One presented frame: the time since the previous presentation, in milliseconds."""
        if not (math.isfinite(interval_ms) and interval_ms >= 0.0):
            raise ValueError(f"a frame interval is a finite, non-negative number of ms, not {interval_ms!r}")
        self.intervals_ms.append(float(interval_ms))
        self.elapsed_s += interval_ms / 1000.0

    def thermal(self, headroom: float, status: int = 0) -> None:
        """A thermal reading now (headroom: 1.0 is throttling; status: the OS's 0-6 scale). The
        report keeps at most one per `THERMAL_EVERY_S` of session time, which is what the service
        takes (`contracts.thermal`; a game reading once a second had every report refused): a
        reading sooner after the last one kept replaces it where it is hotter (status, then
        headroom), so a spike is not lost, and is dropped otherwise."""
        sample: dict[str, float | int] = {"t_s": round(self.elapsed_s, 3), "headroom": float(headroom),
                                          "status": int(status)}
        last = self.thermal_samples[-1] if self.thermal_samples else None
        if last is None or sample["t_s"] - last["t_s"] >= THERMAL_EVERY_S:
            self.thermal_samples.append(sample)
        elif (sample["status"], sample["headroom"]) > (last["status"], last["headroom"]):
            self.thermal_samples[-1] = sample

    def finish(self, *, final_tier: str | None = None, probe_fps: float | None = None) -> dict[str, object]:
        """The session's report (a dict, as the queue stores and the service takes it)."""
        if not self.intervals_ms or self.elapsed_s <= 0.0:
            raise ValueError("no frames were recorded: there is no session to report")
        s = self.settings
        return build_report(
            session_id=self.session_id, install_id=self.install_id, gpu=self.gpu or "unknown",
            served_tier=str(s.tier), settings_version=s.settings_version,
            served_target_fps=int(s.target_fps or 0), intervals_ms=self.intervals_ms,
            duration_s=self.elapsed_s, final_tier=final_tier or str(s.tier), probe_fps=probe_fps,
            battery_start=self.battery_start, battery_end=self._battery(), app_version=self.app_version,
            thermal=self.thermal_samples,
            started_at=min(self.started_at, self._now() - timedelta(seconds=self.elapsed_s)),
            model=self.device_model, os=self.os_version)
