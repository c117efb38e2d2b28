"""The API's public contract: request and response models (documented in the OpenAPI schema)."""

from __future__ import annotations

import math
import operator
from datetime import date, datetime
from typing import Annotated, Any, Literal

from pydantic import (
    BaseModel,
    ConfigDict,
    Discriminator,
    Field,
    Tag,
    field_validator,
    model_validator,
    with_config,
)
from typing_extensions import TypedDict

from contracts.frame_histogram import FRAME_TIME_EDGES_MS
from service.rollouts.schemas import RolloutOut, RolloutRef

ID_PATTERN = r"^[A-Za-z0-9][A-Za-z0-9._:\-]{0,63}$"
# a release of the game ("1.4.2", "2024.05-rc1"); never "*", which means every release
APP_VERSION_PATTERN = r"^[A-Za-z0-9][A-Za-z0-9._+\-]{0,63}$"
MatchKind = Literal["exact", "rule", "family", "scaled", "default", "override"]


def _no_nul(v: str | None) -> str | None:
    # PostgreSQL text cannot hold NUL (it would be a 500 there, stored as is in SQLite): refuse it
    if v is not None and "\x00" in v:
        raise ValueError("must not contain NUL characters")
    return v


class SettingsOut(BaseModel):
    gpu: str = Field(description="the GL_RENDERER string asked for")
    profile: str = Field(description="the GPU profile it resolved to (device_profiles' resolver)")
    match: MatchKind = Field(description="how: the profile's own string (exact), an ordered rule, "
                             "the nearest not-stronger model of its series (family), a Mali core "
                             "count scaled from a sibling (scaled), the conservative default, or an "
                             "admin override")
    via: str = Field("", description="which string, rule, sibling or neighbour gave the answer")
    configuration: str = Field("", description="which configuration (core count) the answer assumed "
                               "and why: named in the string, the device model's, or, for a string "
                               "without a core count, the smallest that ships (empty when unsupported)")
    supported: bool = Field(True, description="false when the GPU cannot run the game (OpenGL ES "
                            "2.0 only): then tier, knobs and target_fps are empty and `reason` says why")
    reason: str | None = Field(None, description="why the GPU is unsupported (only when supported is false)")
    tier: str | None = Field(description="the quality tier to play (null when unsupported)")
    knobs: dict[str, str | int | float | bool] = Field(description="the tier's renderer settings")
    target_fps: int | None = Field(description="frame rate to cap at, FPS (null when unsupported)")
    settings_version: int = Field(description="report it back with the session (0: nothing "
                                  "stored for this GPU yet, the fallback tier)")
    source: Literal["seed", "policy", "override", "default", "rollout", "unsupported"]
    app_version: str = Field("", description="the release these settings were chosen for "
                             "('*': every release without its own settings)")
    rollout: RolloutRef | None = Field(None, description="the staged rollout this GPU is in, and the "
                                       "install's arm (by its install_id; without one: control)")
    soc: str = Field("", description="the SoC whose own settings these are (its GPU's tier rule answer "
                     "differs there: the device model named a phone or SoC with this GPU at another "
                     "clock or CPU); empty: the GPU's settings")


_FIXED_EDGES = list(FRAME_TIME_EDGES_MS)  # a list: compared with the parsed list in one C-level pass


class Histogram(BaseModel):
    model_config = ConfigDict(extra="forbid")
    edges_ms: list[float] = Field(
        min_length=1, max_length=64,
        description="bucket lower bounds in milliseconds of frame time, increasing; the last bucket "
        "is open. The service's fixed layout (or one that refines it): "
        + ", ".join(f"{e:g}" for e in FRAME_TIME_EDGES_MS))
    counts: list[int] = Field(min_length=1, max_length=64, description="frames per bucket")

    @model_validator(mode="after")
    def _shape(self) -> Histogram:
        # by C-level passes (map, min, max): per-element generators were a third of a batch's parse
        edges, counts = self.edges_ms, self.counts
        if len(counts) != len(edges):
            raise ValueError("counts must have one entry per edge (bucket lower bounds)")
        if edges != _FIXED_EDGES:  # the service's own layout (nearly every report) is valid as it is
            if not all(map(math.isfinite, edges)) or min(edges) < 0:
                raise ValueError("edges_ms must be finite and >= 0")
            if not all(map(operator.lt, edges, edges[1:])):
                raise ValueError("edges_ms must be strictly increasing")
        if min(counts) < 0 or max(counts) > 10**9:
            raise ValueError("counts must be in [0, 1e9]")
        return self


# A typed dict, not a model: a session carries up to one a 5 s (180 in 15 minutes), and as a
# model each was an object built at parse and taken apart again into a dict to store (a batch of
# 100 such reports: 61 ms of CPU, against 5.5 ms with one sample each). Validated the same (bounds,
# no other keys), the same JSON, and the same bytes in the content hash.
@with_config(ConfigDict(extra="forbid"))
class ThermalSample(TypedDict):
    """One thermal reading of the session (at most one per 5 s of it, plus 10)."""

    t_s: Annotated[float, Field(ge=0, le=86400, description="seconds since the session started")]
    headroom: Annotated[float, Field(ge=0, le=100, description="Android getThermalHeadroom "
                                     "(dimensionless; 1.0 = severe throttling)")]
    status: Annotated[int, Field(ge=0, le=6, description="Android thermal status 0 (none) .. 6 (shutdown)")]


REPORT_EXAMPLE = {
    "session_id": "s-000042", "install_id": "install-7f3a", "gpu": "Adreno (TM) 530",
    "device_model": "Samsung Galaxy S7 (Snapdragon 820)", "tier": "high", "settings_version": 3,
    "duration_s": 900.0, "avg_fps": 30.0, "target_fps": 30,
    "frame_time_histogram": {"edges_ms": list(FRAME_TIME_EDGES_MS),
                             "counts": [0] * 22 + [40, 26800, 160] + [0] * 11},
    "first_minute_histogram": {"edges_ms": list(FRAME_TIME_EDGES_MS),
                               "counts": [0] * 22 + [30, 1740, 30] + [0] * 11},
    "battery_start_pct": 90.0, "battery_end_pct": 84.0, "charging": False,
    "thermal": [{"t_s": 60.0, "headroom": 0.6, "status": 0}],
    "final_tier": "high", "probe_fps": 44.5, "os": "Android 13", "app_version": "1.4.2",
    "started_at": "2025-06-01T12:00:00Z",
}


class SessionReportIn(BaseModel):
    """One played session. Checked for plausibility across fields (see the 422 answer): the tier,
    target and settings_version must be what the server served this GPU; avg_fps must agree with
    the histogram and the display; the battery may not rise unless charging."""

    model_config = ConfigDict(extra="forbid", json_schema_extra={"examples": [REPORT_EXAMPLE]})
    session_id: str = Field(pattern=ID_PATTERN, description="the install's own id of the session "
                            "(ids are scoped per install; a retry reuses it)")
    install_id: str = Field(pattern=ID_PATTERN, description="stable id of the game installation")
    gpu: str = Field(max_length=256, description="GL_RENDERER as the device reports it")
    device_model: str = Field(max_length=128, description="device model (Build.MODEL or marketing name)")
    tier: str = Field(max_length=32, description="the tier the session was served")
    settings_version: int = Field(ge=0, le=10**9, description="settings_version of the settings "
                                  "answer the session started from")
    duration_s: float = Field(gt=0, le=86400, description="session length, seconds")
    avg_fps: float = Field(ge=0, le=1000, description="frames presented / duration, FPS")
    target_fps: int = Field(gt=0, le=240, description="the target served (the frame cap), FPS")
    frame_time_histogram: Histogram = Field(description="frame times of every frame of the session")
    first_minute_histogram: Histogram | None = Field(
        None, description="frame times of the frames presented in the session's first 60 s (they are in "
        "frame_time_histogram too), in the same layout: Android vitals' slow sessions judge the frames "
        "after the first minute (more than 25 % over 50 ms, or over 34 ms at a target of 30 FPS). "
        "Absent: the session is not judged for slow sessions")
    # null battery levels (both, never one) mean "unknown": no battery (a desktop, a CI runner) or
    # an OS that does not say. Such a session counts toward FPS and never toward battery drain.
    battery_start_pct: float | None = Field(ge=0, le=100, description="battery level at start, "
                                            "percent (null: unknown, no battery)")
    battery_end_pct: float | None = Field(ge=0, le=100, description="battery level at end, percent "
                                          "(null: unknown, no battery)")
    charging: bool = Field(description="plugged in at any time during the session")
    thermal: list[ThermalSample] = Field(default_factory=list, max_length=10000,
                                         description="thermal samples over the session")
    # optional extras
    final_tier: str | None = Field(None, max_length=32, description="the tier the session ended on "
                                   "(the client's governor may have left the served one)")
    probe_fps: float | None = Field(None, ge=0, le=1000,
                                    description="uncapped FPS the client measured at the served tier, FPS")
    os: str | None = Field(None, max_length=64, description="OS version")
    app_version: str | None = Field(None, pattern=APP_VERSION_PATTERN, description="the game's release "
                                    "(absent: ''); evidence of one release never decides for another. A "
                                    "release no admin registered counts toward every release's ('*')")
    # optional for now (deprecated without it: FIDELITY_REQUIRE_STARTED_AT=true refuses such reports)
    started_at: datetime | None = Field(None, description="when the session started (any offset; none: "
                                        "UTC). A report that started before the raw retention is refused "
                                        "(422): the service no longer holds what it would be a retry of. "
                                        "Without it, a replay after the retention cannot be told from a new "
                                        "report; it will be required")

    @field_validator("avg_fps", "duration_s", "battery_start_pct", "battery_end_pct")
    @classmethod
    def _finite(cls, v: float | None) -> float | None:
        if v is not None and not math.isfinite(v):
            raise ValueError("must be finite")
        return v

    @model_validator(mode="after")
    def _battery_both_or_neither(self) -> SessionReportIn:
        if (self.battery_start_pct is None) != (self.battery_end_pct is None):
            raise ValueError("battery_start_pct and battery_end_pct are both known or both null")
        return self

    @property
    def battery_known(self) -> bool:
        return self.battery_start_pct is not None

    @field_validator("gpu", "device_model", "tier", "final_tier", "os", "app_version")
    @classmethod
    def _text(cls, v: str | None) -> str | None:
        return _no_nul(v)


class SessionBatchIn(BaseModel):
    model_config = ConfigDict(extra="forbid", json_schema_extra={"examples": [{"sessions": [REPORT_EXAMPLE]}]})
    sessions: list[SessionReportIn] = Field(min_length=1, description="stored whole or not at all")


def _ingest_shape(v: Any) -> str:
    return "batch" if isinstance(v, SessionBatchIn) or (isinstance(v, dict) and "sessions" in v) else "report"


# a `sessions` key makes a batch: a malformed body is checked against its own shape only (as a
# plain union, a batch's one bad field came back among every "Field required" of a single report)
IngestBody = Annotated[Annotated[SessionReportIn, Tag("report")] | Annotated[SessionBatchIn, Tag("batch")],
                       Discriminator(_ingest_shape)]


class IngestOut(BaseModel):
    model_config = ConfigDict(json_schema_extra={"examples": [{"accepted": 1, "duplicates": []}]})
    accepted: int = Field(description="reports stored by this request")
    duplicates: list[str] = Field(description="session ids this install already stored with the same "
                                  "content (a retry: nothing stored twice)")


class OverrideIn(BaseModel):
    model_config = ConfigDict(extra="forbid", json_schema_extra={"examples": [
        {"tier": "medium", "target_fps": 30, "reason": "1.4.2 hitches on this GPU"}]})
    tier: str = Field(max_length=32)
    target_fps: Literal[30, 60]
    reason: str = Field("manual override", max_length=300)

    @field_validator("tier", "reason")
    @classmethod
    def _text(cls, v: str) -> str:
        return _no_nul(v) or ""


class ChangeOut(BaseModel):
    version: int
    app_version: str = Field(description="the release the change applies to ('*': every release)")
    from_tier: str | None
    to_tier: str
    target_fps: int
    reason: str
    at: datetime
    rollout: int | None = Field(None, description="the rollout this entry belongs to (its canary's start, "
                                "ramps, revert or abort: history of a canary share, not a change of what "
                                "everyone gets); null: a change of the settings in force")


class GpuSettingsOut(BaseModel):
    model_config = ConfigDict(json_schema_extra={"examples": [
        {"profile": "adreno-530", "app_version": "*", "tier": "high", "target_fps": 30,
         "settings_version": 4, "source": "override", "override": True}]})
    profile: str
    app_version: str = Field(description="the release ('*': every release without its own)")
    tier: str
    target_fps: int
    settings_version: int
    source: str
    override: bool


class ReleaseIn(BaseModel):
    model_config = ConfigDict(extra="forbid", json_schema_extra={"examples": [{"note": "store build 118"}]})
    note: str = Field("", max_length=200, description="free text kept with the registration")

    @field_validator("note")
    @classmethod
    def _text(cls, v: str) -> str:
        return _no_nul(v) or ""


class ReleaseOut(BaseModel):
    model_config = ConfigDict(json_schema_extra={"examples": [
        {"app_version": "1.4.2", "note": "store build 118", "registered_at": "2025-06-01T12:00:00Z"}]})
    app_version: str = Field(description="a release of the game with evidence and settings of its own")
    note: str
    registered_at: datetime


class PolicyChangeOut(ChangeOut):
    profile: str
    rollout: int | None = Field(None, description="the rollout this change started (the version is its "
                                "canary's, served to the canary share only); null: everyone gets it")


class RecomputeOut(BaseModel):
    model_config = ConfigDict(json_schema_extra={"examples": [{"examined": 51, "changed": [{
        "profile": "adreno-320", "app_version": "1.4.2", "version": 5, "from_tier": "high",
        "to_tier": "medium", "target_fps": 30, "at": "2025-01-01T12:00:00Z",
        "reason": "step down: 75% of 24 installs missed 1.3x30 FPS on high"}]}]})
    examined: int = Field(description="(GPU, release) pairs with evidence on their settings in force")
    changed: list[PolicyChangeOut] = Field(description="settings versions made: rollouts started "
                                           "(the canary's version), promotions, changes applied at once")
    skipped: bool = Field(False, description="true: another policy run held the lock (PostgreSQL, "
                          "another worker or replica); this one examined nothing")
    rollouts: list[dict] = Field(default_factory=list, description="every running rollout's "
                                 "evaluation in this run: rollout, profile, action, reason, statistics")


# -- the dashboard ------------------------------------------------------------------------------

# the named session metrics (contracts.session_metrics): one name and one description wherever shown
ON_TARGET_DOC = ("on target: sessions whose average FPS met the target served (contracts.on_target: "
                 "the mean frame time within 2 % of the target's), percent")
HELD_TIER_DOC = ("held the tier served: sessions the client did not end below the tier it was served "
                 "(its governor steps down when it cannot hold one), percent; null: not known (rollups "
                 "from before it was counted)")
SLOW_SESSION_DOC = ("slow sessions (Android vitals): judged sessions with more than 25 % of the frames after "
                    "their first minute slow (over 50 ms; over 34 ms at a target of 30 FPS), percent; null: "
                    "none judged")


class FpsStats(BaseModel):
    mean: float | None = Field(description="mean of the sessions' average FPS")
    median: float | None = Field(description="median session, FPS (2-FPS bins, interpolated)")
    p10: float | None = Field(description="10th percentile session, FPS")


class DrainStats(BaseModel):
    mean: float | None = Field(description="mean battery drain, %/h (sessions of 5 min or more)")
    p90: float | None = Field(description="90th percentile session drain, %/h (4 %/h bins)")


class FrameTimeStats(BaseModel):
    p50: float | None = Field(description="median frame time over every frame, ms")
    p90: float | None = Field(description="90th percentile frame time, ms")
    p99: float | None = Field(description="99th percentile frame time, ms (interpolated inside the "
                              "fixed buckets: at most one bucket's width off)")
    slow_frame_pct: float | None = Field(description="share of frames over the target's frame time "
                                         "(plus the on-target slack), percent")


class GroupStats(BaseModel):
    sessions: int
    install_days: int = Field(description="install-days, not distinct installs: each day's distinct "
                              "installs per (settings version, tier, release), summed over those and the "
                              "days (an install that played on three days counts three times)")
    hours: float = Field(description="hours played")
    fps: FpsStats
    on_target_pct: float | None = Field(description=ON_TARGET_DOC)
    held_tier_pct: float | None = Field(None, description=HELD_TIER_DOC)
    slow_session_pct: float | None = Field(None, description=SLOW_SESSION_DOC)
    vitals_sessions: int = Field(0, description="sessions judged for slow sessions (those that reported "
                                 "their first minute apart and played past it)")
    battery_drain_pct_per_h: DrainStats
    frame_time_ms: FrameTimeStats
    frame_time_histogram: list[int] = Field(description="frames per bucket of the fixed layout "
                                            "(`frame_time_edges_ms` of the dashboard)")


class DayPoint(BaseModel):
    day: date
    sessions: int
    installs: int = Field(description="that day's distinct installs per (settings version, tier, "
                          "release), summed: an install that played two of them that day counts twice")
    on_target_pct: float | None = Field(description=ON_TARGET_DOC)
    fps_mean: float | None
    drain_mean: float | None = Field(description="%/h")
    slow_frame_pct: float | None
    held_tier_pct: float | None = Field(None, description=HELD_TIER_DOC)
    slow_session_pct: float | None = Field(None, description=SLOW_SESSION_DOC)


class TierStats(GroupStats):
    tier: str


class ReleaseSettingsOut(GpuSettingsOut):
    pass


class CanaryOut(BaseModel):
    rollout: int
    tier: str
    target_fps: int
    settings_version: int
    share: float = Field(description="share of the release's installs on the canary (0-1)")


class ServedOut(BaseModel):
    """What a player of one release gets now on this GPU (the answer of GET /v1/settings)."""

    app_version: str = Field(description="a registered release, or '*': every release without settings "
                             "of its own")
    tier: str | None = Field(description="the tier served (null: nothing stored, the fallback)")
    target_fps: int | None
    settings_version: int | None
    source: str | None
    own: bool = Field(description="the release's own settings row (false: it gets every release's)")
    override: bool
    canary: CanaryOut | None = Field(None, description="a running rollout's canary, served to its share "
                                     "of the installs instead")


class EvidenceOut(BaseModel):
    """What the policy sees of one (GPU, release) on its settings in force."""

    app_version: str
    settings_version: int
    installs: int = Field(description="distinct installs with a session long enough to count")
    missed_pct: float | None = Field(description="installs whose median session missed, percent")
    long_installs: int = Field(description="installs with a session long enough to prove room")
    room_pct: float | None = Field(description="of those, with room for the next tier, percent")
    drain_over_pct: float | None = Field(description="installs whose mean drain is over the limit, percent")


class PredictedOut(BaseModel):
    """What the tier rule (`simulator.tier_rule`, the rule `fidelity settings seed` seeds by) gives
    a GPU for the service's game: the served settings beside it show what the policy made of it."""

    tier: str
    target_fps: int = Field(description="FPS")
    holds_margin: bool = Field(description="the tier holds 1.3 x the target once the device has "
                               "heated (false: even the lowest tier does not, or the fallback profile)")
    settled_fps: float | None = Field(description="FPS on that tier once heated, as simulated (none "
                                      "for the fallback profile: GPUs no profile knows)")


class GpuDashboard(GroupStats):
    profile: str
    tier: str | None = Field(description="settings served (to the release asked for, else to "
                             "releases without their own)")
    target_fps: int | None
    settings_version: int | None
    source: str | None
    override: bool
    releases: list[ReleaseSettingsOut] = Field(description="every settings row of this GPU")
    served: list[ServedOut] = Field(default_factory=list, description="what a player gets now: one entry "
                                    "per registered release (its own settings, else every release's) and "
                                    "one for every other release ('*'); with a release filter, that one")
    evidence: list[EvidenceOut]
    tiers: list[TierStats]
    trend: list[DayPoint]
    changes: list[ChangeOut] = Field(description="the history: settings versions, and rollout ramps, "
                                     "reverts and aborts, oldest first")
    rollouts: list[RolloutOut] = Field(default_factory=list, description="running rollouts and those "
                                       "started in the window (default: 30 days), with their evidence")
    predicted: PredictedOut | None = Field(None, description="what the tier rule gives this GPU for "
                                           "the service's game (what a seed would be)")


class TierDashboard(GroupStats):
    tier: str


class Totals(BaseModel):
    sessions: int
    install_days: int
    gpus: int = Field(description="GPUs with sessions in the window")
    hours: float
    on_target_pct: float | None = Field(description=ON_TARGET_DOC)
    slow_frame_pct: float | None
    held_tier_pct: float | None = Field(None, description=HELD_TIER_DOC)
    slow_session_pct: float | None = Field(None, description=SLOW_SESSION_DOC)


class DashboardOut(BaseModel):
    since: date | None = Field(description="first UTC day included (rollups are per UTC day)")
    until: date = Field(description="last UTC day included")
    app_version: str | None = Field(description="the release filtered on, if any")
    frame_time_edges_ms: list[float] = Field(description="lower bounds of the frame-time buckets, ms")
    totals: Totals
    days: list[DayPoint]
    gpus: list[GpuDashboard]
    tiers: list[TierDashboard]


class ErrorOut(BaseModel):
    detail: str | list[dict] = Field(description="what was wrong")


class RefusalOut(BaseModel):
    session_id: str
    reason: str


class ImplausibleOut(BaseModel):
    detail: str
    refusals: list[RefusalOut] = Field(description="every refused report and why")


class ConflictOut(BaseModel):
    detail: str
    conflicts: list[str] = Field(description="session ids that already hold a different report")


class HealthOut(BaseModel):
    status: str = Field(description="ok / ready, or what is wrong")
