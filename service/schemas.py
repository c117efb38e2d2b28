"""The API's public contract: request and response models (documented in the OpenAPI schema)."""

from __future__ import annotations

import math
from datetime import datetime
from typing import Literal

from pydantic import BaseModel, ConfigDict, Field, field_validator, model_validator

ID_PATTERN = r"^[A-Za-z0-9][A-Za-z0-9._:\-]{0,63}$"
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
    supported: bool = Field(True, description="false when the GPU cannot run the game (OpenGL ES "
                            "2.0 only): then tier, knobs and target_fps are empty and `reason` says why")
    reason: str | None = Field(None, description="why the GPU is unsupported (only when supported is false)")
    tier: str | None
    knobs: dict[str, str | int | float | bool]
    target_fps: int | None
    settings_version: int
    source: Literal["seed", "policy", "override", "default", "unsupported"]


class Histogram(BaseModel):
    model_config = ConfigDict(extra="forbid")
    edges_ms: list[float] = Field(min_length=1, max_length=64,
                                  description="bucket lower bounds, increasing; the last bucket is open")
    counts: list[int] = Field(min_length=1, max_length=64)

    @model_validator(mode="after")
    def _shape(self) -> Histogram:
        if len(self.counts) != len(self.edges_ms):
            raise ValueError("counts must have one entry per edge (bucket lower bounds)")
        if any(not math.isfinite(e) or e < 0 for e in self.edges_ms):
            raise ValueError("edges_ms must be finite and >= 0")
        if any(b <= a for a, b in zip(self.edges_ms, self.edges_ms[1:], strict=False)):
            raise ValueError("edges_ms must be strictly increasing")
        if any(c < 0 or c > 10**9 for c in self.counts):
            raise ValueError("counts must be in [0, 1e9]")
        return self


class ThermalSample(BaseModel):
    model_config = ConfigDict(extra="forbid")
    t_s: float = Field(ge=0, le=86400)
    headroom: float = Field(ge=0, le=100, description="Android getThermalHeadroom; 1.0 = severe")
    status: int = Field(ge=0, le=6, description="Android thermal status 0 (none) .. 6 (shutdown)")


class SessionReportIn(BaseModel):
    model_config = ConfigDict(extra="forbid")
    session_id: str = Field(pattern=ID_PATTERN)
    install_id: str = Field(pattern=ID_PATTERN)
    gpu: str = Field(max_length=256, description="GL_RENDERER as the device reports it")
    device_model: str = Field(max_length=128)
    tier: str = Field(max_length=32, description="the tier the session was served")
    settings_version: int = Field(ge=0, le=10**9)
    duration_s: float = Field(gt=0, le=86400)
    avg_fps: float = Field(ge=0, le=1000)
    target_fps: int = Field(gt=0, le=240)
    frame_time_histogram: Histogram
    # null battery levels (both, never one) mean "unknown": no battery (a desktop, a CI runner) or
    # an OS that does not say. Such a session counts toward FPS and never toward battery drain.
    battery_start_pct: float | None = Field(ge=0, le=100, description="null: unknown (no battery)")
    battery_end_pct: float | None = Field(ge=0, le=100, description="null: unknown (no battery)")
    charging: bool
    thermal: list[ThermalSample] = Field(default_factory=list, max_length=10000)
    # optional extras
    final_tier: str | None = Field(None, max_length=32, description="the tier the session ended on")
    probe_fps: float | None = Field(None, ge=0, le=1000,
                                    description="uncapped FPS the client measured at the served tier")
    os: str | None = Field(None, max_length=64)
    app_version: str | None = Field(None, max_length=64)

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
    model_config = ConfigDict(extra="forbid")
    sessions: list[SessionReportIn] = Field(min_length=1)


class IngestOut(BaseModel):
    accepted: int = Field(description="reports stored by this request")
    duplicates: list[str] = Field(description="session ids already stored (nothing stored twice)")


class OverrideIn(BaseModel):
    model_config = ConfigDict(extra="forbid")
    tier: str = Field(max_length=32)
    target_fps: Literal[30, 60]
    reason: str = Field("manual override", max_length=300)

    @field_validator("tier", "reason")
    @classmethod
    def _text(cls, v: str) -> str:
        return _no_nul(v) or ""


class ChangeOut(BaseModel):
    version: int
    from_tier: str | None
    to_tier: str
    target_fps: int
    reason: str
    at: datetime


class GpuSettingsOut(BaseModel):
    profile: str
    tier: str
    target_fps: int
    settings_version: int
    source: str
    override: bool


class PolicyChangeOut(ChangeOut):
    profile: str


class RecomputeOut(BaseModel):
    examined: int = Field(description="GPUs whose sessions were looked at")
    changed: list[PolicyChangeOut]


class FpsStats(BaseModel):
    mean: float | None
    median: float | None
    p10: float | None


class DrainStats(BaseModel):
    mean: float | None
    p90: float | None


class GroupStats(BaseModel):
    sessions: int
    devices: int
    fps: FpsStats
    on_target_pct: float | None
    battery_drain_pct_per_h: DrainStats


class GpuDashboard(GroupStats):
    profile: str
    tier: str | None
    target_fps: int | None
    settings_version: int | None
    changes: list[ChangeOut]


class TierDashboard(GroupStats):
    tier: str


class Totals(BaseModel):
    sessions: int
    devices: int
    gpus: int
    on_target_pct: float | None


class DashboardOut(BaseModel):
    since: datetime | None
    totals: Totals
    gpus: list[GpuDashboard]
    tiers: list[TierDashboard]
