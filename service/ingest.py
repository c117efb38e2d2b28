"""Untrusted-client ingest: the plausibility checks a report must pass before it is stored, and the
row it is stored as. The ingest key ships inside every copy of the game, so anyone can post; the
schema (`service.schemas`) bounds each field on its own, and these checks relate the fields to
each other and to what the server actually served. Each refusal names the session and the reason
(HTTP 422; a batch is stored whole or not at all)."""

from __future__ import annotations

import hashlib
import operator
from collections.abc import Callable
from dataclasses import dataclass
from datetime import UTC, datetime, timedelta

from contracts.frame_histogram import mean_bounds_ms, rebin
from contracts.on_target import session_on_target
from contracts.thermal import THERMAL_EVERY_S, THERMAL_EXTRA, max_thermal_samples
from service.config import ServiceSettings
from service.gpu_bounds import MODEL_SLACK, ReportGpu
from service.ladder import TierLadder
from service.schemas import SessionReportIn
from service.soc_settings import row_to_serve
from service.store import FALLBACK_TARGET, FALLBACK_TIER, Current, Served
from service.store.partitions import KEYS_EXTRA_DAYS

UNKNOWN_DISPLAY_HZ = 165  # a GPU matched only by family or not at all: the fastest phone displays
FPS_SLACK = 1.05  # frame pacing and timer error over the refresh rate
FRAMES_SLACK = 0.10  # histogram frames vs avg_fps x duration_s
BATTERY_STEP_PCT = 1.0  # battery gauges report whole percent: one step of noise either way
PROBE_HEADROOM = 3.0  # an uncapped probe may run this far past the display's refresh rate, no further
CLOCK_AHEAD_S = 3600.0  # a session may end at most this far past the server's clock (client clocks)
_T_S = operator.itemgetter("t_s")
OFFLINE_DEFAULT_DAYS = 7  # a game offline since before its GPU's settings changed: at most this long


@dataclass(frozen=True)
class Refusal:
    session_id: str
    reason: str


class Implausible(Exception):
    def __init__(self, refusals: list[Refusal]) -> None:
        super().__init__("; ".join(f"{r.session_id}: {r.reason}" for r in refusals[:5]))
        self.refusals = refusals


# a report without started_at hashes as it did before the field existed (a retry across the
# upgrade stays a duplicate, not a conflict), and so does one without first_minute_histogram
_ABSENT: dict[tuple[bool, bool], set[str] | None] = {
    (False, False): None, (True, False): {"started_at"}, (False, True): {"first_minute_histogram"},
    (True, True): {"started_at", "first_minute_histogram"}}


def content_hash(r: SessionReportIn) -> str:
    """SHA-256 of the report's JSON (`model_dump_json`'s bytes, written by its serializer
    directly: the same bytes without the text decoded and encoded again)."""
    absent = _ABSENT[(r.started_at is None, r.first_minute_histogram is None)]
    return hashlib.sha256(r.__pydantic_serializer__.to_json(r, exclude=absent)).hexdigest()


def _started(r: SessionReportIn, received_at: datetime, cfg: ServiceSettings) -> str | None:
    """A report must have started within the raw retention: its idempotency key is kept that long
    (and `KEYS_EXTRA_DAYS` more, the clock ahead allowed here), so an older one would be stored
    again as new, a replay counted twice."""
    if r.started_at is None:
        return "started_at is required (FIDELITY_REQUIRE_STARTED_AT)" if cfg.require_started_at else None
    at = r.started_at if r.started_at.tzinfo else r.started_at.replace(tzinfo=UTC)
    if at > received_at + timedelta(days=KEYS_EXTRA_DAYS):
        return f"started_at {at.isoformat()} is more than {KEYS_EXTRA_DAYS} day ahead of the server's clock"
    end = at + timedelta(seconds=r.duration_s)
    if end > received_at + timedelta(seconds=CLOCK_AHEAD_S):
        return (f"the session ends at {end.isoformat()}, more than {CLOCK_AHEAD_S / 3600:g} h after the "
                "server received it")
    first = received_at.astimezone(UTC).date() - timedelta(days=cfg.raw_retention_days)
    if at.astimezone(UTC).date() < first:
        return (f"started_at {at.isoformat()} is before the raw retention ({cfg.raw_retention_days} days, "
                f"from {first}): too old to store")
    return None


def drain_pct_per_h(r: SessionReportIn, cfg: ServiceSettings) -> float | None:
    """Battery drain of a session long enough for whole-percent gauges to say it (else None)."""
    if r.charging or not r.battery_known or r.duration_s < cfg.drain_min_session_s:
        return None  # unknown battery (no battery, or the OS does not say): no drain to learn from
    return max(r.battery_start_pct - r.battery_end_pct, 0.0) * 3600.0 / r.duration_s  # type: ignore[operator]


def first_minute(r: SessionReportIn, counts: list[int] | str) -> list[int] | str | None:
    """The report's first-minute counts in the fixed layout (None: not carried), or why they cannot
    be: they are a part of the session's frames, so no bucket may hold more than the whole's."""
    h = r.first_minute_histogram
    if h is None or isinstance(counts, str):
        return None
    try:
        fm = rebin(h.edges_ms, h.counts)
    except ValueError as exc:
        return f"first_minute_histogram: {exc}"
    if any(a > b for a, b in zip(fm, counts, strict=True)):
        return "first_minute_histogram holds more frames in a bucket than frame_time_histogram"
    return fm


def _gpu_problems(r: SessionReportIn, g: ReportGpu, ladder: TierLadder) -> str | None:
    """The report's frame rates against what its GPU can do (`service.gpu_bounds`)."""
    if g.refusal is not None:
        return g.refusal
    bound = g.fps_bound(ladder.index(r.tier))
    if bound is None:
        return None
    def model() -> str:  # only for a refusal (formatted for every report: 0.3 us each)
        return (f"{MODEL_SLACK:g} x the cost model's {bound / MODEL_SLACK:.3g} FPS of {g.profile_id} "
                f"at {r.tier!r}")

    if r.probe_fps is not None and r.probe_fps > bound:
        return f"probe_fps {r.probe_fps:g} over what this GPU can run ({model()})"
    if g.kind == "scaled" and r.avg_fps > bound:
        return f"avg_fps {r.avg_fps:g} over what this scaled GPU can run ({model()})"
    return None


def _problems(r: SessionReportIn, profile_id: str, display_hz: float, served: Served | None,
              ladder: TierLadder, cfg: ServiceSettings, counts: list[int] | str,
              cur: Current | None = None, received_at: datetime | None = None,
              gpu: ReportGpu | None = None) -> str | None:
    if r.tier not in ladder.names:
        return f"unknown tier {r.tier!r}"
    if r.final_tier is not None and r.final_tier not in ladder.names:
        return f"unknown final_tier {r.final_tier!r}"
    if r.duration_s < cfg.min_report_s:
        return f"duration_s {r.duration_s:g} under the minimum of {cfg.min_report_s:g} s"
    if r.duration_s > cfg.max_session_s:
        return (f"duration_s {r.duration_s:g} over the longest plausible session of {cfg.max_session_s:g} s "
                "(FIDELITY_MAX_SESSION_S)")
    if len(r.thermal) > max_thermal_samples(r.duration_s):
        return (f"{len(r.thermal)} thermal samples in {r.duration_s:g} s: at most one per "
                f"{THERMAL_EVERY_S:g} s (plus {THERMAL_EXTRA})")
    if not r.charging and r.battery_start_pct is not None and r.battery_end_pct is not None:
        if r.battery_end_pct > r.battery_start_pct + BATTERY_STEP_PCT:
            return (f"battery rose from {r.battery_start_pct:g} to {r.battery_end_pct:g} % "
                    "while not charging")
        drop = max(r.battery_start_pct - r.battery_end_pct, 0.0)
        if drop > cfg.max_drain_pct_per_h * r.duration_s / 3600.0 + BATTERY_STEP_PCT:
            return (f"battery fell {drop:g} % in {r.duration_s:g} s, over "
                    f"{cfg.max_drain_pct_per_h:g} %/h (plus one gauge step)")
    if isinstance(counts, str):
        return counts
    frames = sum(counts)
    if frames <= 0 or r.avg_fps <= 0:
        return "a session has frames: avg_fps and the frame-time histogram must be positive"
    expected = r.avg_fps * r.duration_s
    if abs(frames - expected) > FRAMES_SLACK * expected + 2:
        return (f"{frames} frames in the histogram, but avg_fps x duration_s = {expected:.0f} "
                f"(at most {FRAMES_SLACK:.0%} apart)")
    lo, hi = mean_bounds_ms(counts)
    mean = 1000.0 / r.avg_fps
    if not (lo / FPS_SLACK <= mean <= hi * FPS_SLACK):
        return (f"avg_fps {r.avg_fps:g} (mean frame {mean:.2f} ms) outside what the histogram allows "
                f"({lo:.2f}-{hi:.2f} ms)")
    if r.avg_fps > display_hz * FPS_SLACK:
        return f"avg_fps {r.avg_fps:g} over the display's {display_hz:g} Hz"
    if r.probe_fps is not None and r.probe_fps > PROBE_HEADROOM * display_hz:
        return (f"probe_fps {r.probe_fps:g} over {PROBE_HEADROOM:g} x the display's {display_hz:g} Hz "
                "(an uncapped probe of a phone GPU at a tier it plays)")
    if gpu is not None and (why := _gpu_problems(r, gpu, ladder)):
        return why
    if r.thermal and max(map(_T_S, r.thermal)) > r.duration_s + 60.0:
        return "thermal samples after the end of the session"
    if r.settings_version == 0:
        # version 0: no settings from the server; the server's fallback, or the game's bundled
        # offline default (client/data/default_settings.json: the lowest tier) -- never above the fallback
        low = r.tier in ladder.names and ladder.names.index(r.tier) <= ladder.names.index(FALLBACK_TIER)
        want = Served(r.tier if low else FALLBACK_TIER, FALLBACK_TARGET, "*")
        if cur is not None and cur.tier != r.tier and cur.changed_at is not None and (
                received_at - cur.changed_at > timedelta(days=OFFLINE_DEFAULT_DAYS)):
            return (f"settings_version 0 (no settings from the server) on {profile_id}, which every game "
                    f"start has been served {cur.tier!r} (version {cur.version}) since "
                    f"{cur.changed_at.date()}: more than {OFFLINE_DEFAULT_DAYS} days")
    elif served is None:
        return f"settings_version {r.settings_version} was never served to {profile_id}"
    else:
        want = served
    if r.tier != want.tier:
        return f"tier {r.tier!r} is not what settings_version {r.settings_version} serves ({want.tier!r})"
    if r.target_fps != want.target_fps:
        return (f"target_fps {r.target_fps} is not what settings_version {r.settings_version} serves "
                f"({want.target_fps})")
    if want.app_version not in ("*", r.app_version or ""):
        return (f"settings_version {r.settings_version} was served to release {want.app_version!r}, "
                f"not {r.app_version or ''!r}")
    return None


def _served_row(r: SessionReportIn, gpu_id: str, kind: str, served: Callable[[str, int], Served | None],
                current: Callable[[str, str], Current | None] | None,
                soc_row: Callable[[str, str, str | None], tuple[str, str] | None] | None) -> str:
    """The settings row the report was served (`service.soc_settings`): its SoC's where the SoC has
    one and it served the report's version (version 0: where a game start is served the SoC's row
    now), else its GPU's."""
    soc = soc_row(gpu_id, kind, r.device_model) if soc_row is not None else None
    if soc is None:
        return gpu_id
    if r.settings_version:
        return soc[0] if served(soc[0], r.settings_version) is not None else gpu_id
    if current is None:
        return gpu_id
    return row_to_serve(gpu_id, soc[0], current, r.app_version or "")


def check(
    reports: list[SessionReportIn],
    resolve: Callable[[str, str | None], tuple[str, str]],
    display_hz: Callable[[str, str], float],
    served: Callable[[str, int], Served | None],
    ladder: TierLadder,
    cfg: ServiceSettings,
    received_at: datetime,
    current: Callable[[str, str], Current | None] | None = None,
    gpus: Callable[[str, str | None], ReportGpu] | None = None,
    soc_row: Callable[[str, str, str | None], tuple[str, str] | None] | None = None,
) -> list[dict]:
    """The rows to store for `reports`, or `Implausible` with every refusal. `current`: the
    settings a GPU and release are served now (a version-0 report is checked against them).
    `gpus`: what each GPU string lets ingest believe (`service.gpu_bounds`): its bounds, and whose
    evidence the row is (stored as its `profile_id`). `soc_row`: the per-SoC settings row a device
    of the GPU could have been served (`ServiceState.soc_row`): a report naming a version checks
    it against what that version served under the SoC's row, else under the GPU's (versions are
    the GPU's one sequence, so only one can have served it), and is evidence of the row that
    served it."""
    rows: list[dict] = []
    refusals: list[Refusal] = []
    for r in reports:
        gpu_id, kind = resolve(r.gpu, r.device_model)
        g = gpus(r.gpu, r.device_model) if gpus is not None else None
        profile_id = _served_row(r, gpu_id, kind, served, current, soc_row)
        try:
            counts: list[int] | str = rebin(r.frame_time_histogram.edges_ms, r.frame_time_histogram.counts)
        except ValueError as exc:
            counts = str(exc)
        fm = first_minute(r, counts)
        why = _started(r, received_at, cfg) or _problems(
            r, profile_id, display_hz(gpu_id, kind),
            served(profile_id, r.settings_version) if r.settings_version else None, ladder, cfg, counts,
            current(profile_id, r.app_version or "") if current and not r.settings_version else None,
            received_at, g) or (fm if isinstance(fm, str) else None)
        if why is not None:
            refusals.append(Refusal(r.session_id, why))
            continue
        assert isinstance(counts, list)
        rows.append({
            "install_id": r.install_id, "session_id": r.session_id, "received_at": received_at,
            # a scaled GPU's sessions are its own evidence, not the profiled GPU's it is served;
            # a SoC's row's sessions are that row's
            "profile_id": profile_id if profile_id != gpu_id or g is None else g.evidence_id,
            "gpu": r.gpu, "device_model": r.device_model, "os": r.os or "",
            "app_version": r.app_version or "", "tier": r.tier, "settings_version": r.settings_version,
            "target_fps": r.target_fps, "duration_s": r.duration_s, "avg_fps": r.avg_fps,
            "frames": sum(counts), "frame_counts": counts, "first_minute_counts": fm,
            "battery_start_pct": r.battery_start_pct, "battery_end_pct": r.battery_end_pct,
            "charging": r.charging, "drain_pct_per_h": drain_pct_per_h(r, cfg),
            "on_target": session_on_target(r.avg_fps, r.target_fps), "final_tier": r.final_tier,
            "probe_fps": r.probe_fps, "thermal": r.thermal,  # typed dicts: stored as they are
            "content_hash": content_hash(r),
        })
    if refusals:
        raise Implausible(refusals)
    return rows
