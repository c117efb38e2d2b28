"""The session report a game posts at the end of a session (the service's SessionReportIn, built
here from what the game measured; the HTTP API is the contract, nothing of the service imported).

Battery: `battery_start_pct` and `battery_end_pct` are null when the device has no battery or does
not say (`client.battery`); `charging` is then false. The service counts such a session toward
FPS and never toward battery drain.
"""

from __future__ import annotations

import bisect
import platform
from collections.abc import Iterable, Sequence
from datetime import datetime

from client.battery import BatteryReading
from contracts.frame_histogram import FRAME_TIME_EDGES_MS
from contracts.session_metrics import first_minute_frames

# frame-time bucket lower bounds, ms: the service's one fixed layout (contracts.frame_histogram), so
# a report's histogram adds up with every other session's and is never refused for its layout
HIST_EDGES_MS = FRAME_TIME_EDGES_MS


def bucket(interval_ms: float) -> int:
    """The bucket of a frame interval: the last lower bound at or below it (a frame of exactly an
    edge belongs to the bucket that edge opens; the last bucket is open; below 0 is bucket 0)."""
    return max(bisect.bisect_right(HIST_EDGES_MS, interval_ms) - 1, 0)


def histogram(intervals_ms: Iterable[float]) -> dict[str, list]:
    """Counts of frame intervals per bucket (the last bucket is open)."""
    counts = [0] * len(HIST_EDGES_MS)
    for x in intervals_ms:
        counts[bucket(float(x))] += 1
    return {"edges_ms": list(HIST_EDGES_MS), "counts": counts}


def device_model() -> str:
    """What a desktop can say about itself without identifying it: OS and architecture."""
    return f"{platform.system()} {platform.machine()}"[:128]


def os_version() -> str:
    return f"{platform.system()} {platform.release()}"[:64]


def build_report(
    *, session_id: str, install_id: str, gpu: str, served_tier: str, settings_version: int,
    served_target_fps: int, intervals_ms: Sequence[float], duration_s: float,
    final_tier: str, probe_fps: float | None, battery_start: BatteryReading | None,
    battery_end: BatteryReading | None, app_version: str, thermal: list[dict] | None = None,
    started_at: datetime | None = None, model: str | None = None, os: str | None = None,
) -> dict[str, object]:
    frames = len(intervals_ms)
    known = battery_start is not None and battery_end is not None
    return {
        "session_id": session_id,
        "install_id": install_id,
        "gpu": gpu[:256],
        "device_model": (model or device_model())[:128],
        "tier": served_tier,
        "settings_version": settings_version,
        "duration_s": round(duration_s, 3),
        "avg_fps": round(min(frames / duration_s, 1000.0), 3) if duration_s > 0 else 0.0,
        "target_fps": served_target_fps,
        "frame_time_histogram": histogram(intervals_ms),
        # the frames of the first minute apart (Android vitals' slow sessions judge the rest)
        "first_minute_histogram": histogram(intervals_ms[:first_minute_frames(intervals_ms)]),
        "battery_start_pct": battery_start.percent if known else None,  # type: ignore[union-attr]
        "battery_end_pct": battery_end.percent if known else None,  # type: ignore[union-attr]
        "charging": bool(known and (battery_start.charging or battery_end.charging)),  # type: ignore[union-attr]
        "thermal": thermal or [],
        "final_tier": final_tier,
        "probe_fps": None if probe_fps is None else round(min(probe_fps, 1000.0), 2),
        "os": (os or os_version())[:64],
        **({"app_version": app_version[:64]} if app_version else {}),  # absent: the service's ''
        # when the session started (UTC): the service refuses a report older than its raw retention,
        # so a replay after the retention cannot be stored as new
        **({"started_at": started_at.isoformat()} if started_at is not None else {}),
    }
