"""The rollouts' part of the API contract (admin endpoints, the settings answer's `rollout`)."""

from __future__ import annotations

from datetime import datetime
from typing import Literal

from pydantic import BaseModel, ConfigDict, Field

from service.rollouts.plan import RolloutPlan

APP_VERSION_PATTERN = r"^[A-Za-z0-9][A-Za-z0-9._+\-]{0,63}$"  # as service.schemas (no import cycle)


class RolloutRef(BaseModel):
    id: int = Field(description="the rollout this answer belongs to")
    arm: Literal["control", "canary"] = Field(
        description="the install's arm: the candidate settings (canary) or the settings in force")


class ArmOut(BaseModel):
    tier: str
    target_fps: int
    settings_version: int


class DecisionOut(BaseModel):
    at: datetime
    by: str = Field(description="policy (the plan's statistics) or admin (by hand)")
    action: str = Field(description="start, collect (a look without a decision), promote, revert, abort")
    share_from: float
    share_to: float
    reason: str
    statistics: dict | None = Field(None, description="the decision's statistics per metric: effect "
                                    "(canary - control), repeated confidence interval, z and its "
                                    "sequential boundary, nominal p-value, verdict")


class RolloutOut(BaseModel):
    id: int
    profile: str
    app_version: str
    direction: Literal["up", "down"]
    status: Literal["running", "promoted", "reverted", "aborted"]
    share: float = Field(description="share of the GPU's installs on the canary")
    control: ArmOut
    canary: ArmOut
    plan: dict = Field(description="the pre-registered plan (service.rollouts.plan.RolloutPlan)")
    source: str
    reason: str
    started_at: datetime
    ended_at: datetime | None
    latest: dict | None = Field(description="the latest evaluation: action, reason, look, statistics")
    decisions: list[DecisionOut] = Field(default_factory=list)


class RolloutIn(BaseModel):
    model_config = ConfigDict(extra="forbid", allow_inf_nan=False, json_schema_extra={"examples": [
        {"tier": "high", "reason": "new release is lighter", "plan": {"horizon_installs": 100}}]})
    tier: str = Field(max_length=32, description="the candidate tier")
    target_fps: int | None = Field(None, gt=0, le=240, description="candidate target (default: unchanged)")
    app_version: str | None = Field(None, max_length=64, pattern=APP_VERSION_PATTERN,
                                    description="one release's settings (default: every release's)")
    reason: str = Field(min_length=1, max_length=300)
    plan: RolloutPlan | None = Field(None, description="the plan (default: the service's)")


class PromoteIn(BaseModel):
    model_config = ConfigDict(extra="forbid", allow_inf_nan=False)
    share: float | None = Field(None, gt=0.0, le=1.0, description="new canary share (default: the "
                                "plan's next stage; 1 applies the candidate to every install)")
    reason: str = Field(min_length=1, max_length=300)


class AbortIn(BaseModel):
    model_config = ConfigDict(extra="forbid", allow_inf_nan=False)
    reason: str = Field(min_length=1, max_length=300)
