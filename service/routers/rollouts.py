"""Admin: staged rollouts. Start one of a given tier for a GPU, list them with their evidence,
promote or abort one by hand. The policy runs them by their plans (`POST /v1/admin/recompute`)."""

from __future__ import annotations

from typing import Annotated, Literal

from fastapi import APIRouter, Body, Depends, HTTPException, Path, Query

from service import store
from service.api_docs import THROTTLED, errors, ok
from service.deps import DbSession, State, require_admin
from service.rollouts import lifecycle
from service.rollouts.schemas import AbortIn, PromoteIn, RolloutIn, RolloutOut
from service.routers.admin import GpuPath, _profile
from service.schemas import ErrorOut
from service.store import rollouts as rstore

router = APIRouter(tags=["rollouts"], dependencies=[Depends(require_admin)],
                   responses={**errors(401, 403), **THROTTLED})
RolloutId = Annotated[int, Path(ge=1, le=2**31 - 1, description="the rollout's id",
                                openapi_examples={"a rollout": {"value": 3}})]

_METRIC = {"name": "held_tier_share", "role": "primary", "test": "two-proportion z (installs' session shares)",
           "control": 0.95, "canary": 0.2, "effect": -0.75, "ci_low": -0.93, "ci_high": -0.57,
           "tolerance": 0.0, "z_harm": 7.1, "boundary_harm": 2.04, "p_harm": 6e-13, "z_promote": -6.3,
           "boundary_promote": 1.73, "verdict": "worse"}
ROLLOUT_EXAMPLE = {
    "id": 3, "profile": "adreno-302", "app_version": "*", "direction": "up", "status": "reverted",
    "share": 0.1, "control": {"tier": "medium", "target_fps": 30, "settings_version": 4},
    "canary": {"tier": "ultra", "target_fps": 30, "settings_version": 5}, "plan": {"alpha": 0.05, "...": "..."},
    "source": "admin", "reason": "admin: new shaders", "started_at": "2025-06-01T12:00:00Z",
    "ended_at": "2025-06-02T12:00:00Z",
    "latest": {"action": "revert", "share_from": 0.1, "share_to": 0.0,
               "reason": "revert at look 1 (information 0.31, 180/22 installs): held_tier_share ...",
               "look": {"index": 1, "info_fraction": 0.31, "final": False, "installs_control": 180,
                        "installs_canary": 22}, "metrics": [_METRIC], "frame_time_p90_ms": [33.9, 41.0]},
    "decisions": [{"at": "2025-06-02T12:00:00Z", "by": "policy", "action": "revert", "share_from": 0.1,
                   "share_to": 0.0, "reason": "revert at look 1 ...", "statistics": {"metrics": [_METRIC]}}],
}
_CONFLICT = {409: {"description": "a rollout already runs for the GPU, the GPU is pinned, or the "
                   "rollout has ended", "model": ErrorOut, "content": {"application/json": {
                       "example": {"detail": "rollout 3 is already running for adreno-302 "
                                             "(one at a time per GPU)"}}}}}
_MISSING = {404: {"description": "no such GPU or rollout", "model": ErrorOut, "content": {
    "application/json": {"example": {"detail": "no rollout 3"}}}}}
_INVALID = {422: {"description": "malformed input, an unknown tier, or the settings it already plays",
                  "model": ErrorOut, "content": {"application/json": {"example": {
                      "detail": "unknown tier 'epic'"}}}}}


def _one(s: DbSession, rollout_id: int) -> RolloutOut:
    ro = rstore.get(s, rollout_id)
    if ro is None:
        raise HTTPException(404, f"no rollout {rollout_id}")
    return lifecycle.out(ro, rstore.decisions(s, [ro.id]))


@router.post("/v1/admin/gpus/{gpu}/rollouts", response_model=RolloutOut, status_code=201,
             summary="Start a staged rollout of a tier",
             description="The candidate tier goes to the plan's canary share of the GPU's installs (by a "
             "stable hash of rollout, GPU and install id), the rest stay on the settings in force as the "
             "control; every policy run judges it by its plan. Example request: "
             "`POST /v1/admin/gpus/adreno-302/rollouts` with the body below.",
             responses={201: {"description": "started", "content": {"application/json": {
                 "example": {**ROLLOUT_EXAMPLE, "status": "running", "ended_at": None, "latest": None}}}},
                 **_MISSING, **_CONFLICT, **_INVALID})
def start(state: State, gpu: GpuPath, body: Annotated[RolloutIn, Body(openapi_examples={"a tier up": {
        "value": {"tier": "high", "reason": "the 1.5 shaders are lighter",
                  "plan": {"horizon_installs": 400}}}})]) -> RolloutOut:
    pid = _profile(state, gpu)
    rel = body.app_version or "*"
    with state.factory() as s, s.begin():
        cur = store.current(s, pid, rel)
        if cur is None:
            raise HTTPException(404, f"{pid} has no settings yet (seed them first)")
        try:
            ro, _ = lifecycle.start(s, cur, rel, body.tier, body.target_fps or cur.target_fps, state.ladder,
                                    source="admin", reason=f"admin: {body.reason}",
                                    plan=body.plan or lifecycle.default_plan(state.cfg),
                                    arm_secret=state.cfg.arm_secret)
        except lifecycle.RolloutError as exc:
            raise HTTPException(exc.status, exc.reason) from None
        result = _one(s, ro.id)
    state.cache.invalidate()
    return result


@router.get("/v1/admin/rollouts", response_model=list[RolloutOut], summary="List rollouts with their evidence",
            description="Newest first, each with its latest evaluation's statistics and every decision. "
            "Example request: `GET /v1/admin/rollouts?status=running`.",
            responses={**ok([ROLLOUT_EXAMPLE]), **_INVALID})
def list_rollouts(
    s: DbSession,
    status: Annotated[Literal["running", "promoted", "reverted", "aborted"] | None, Query(
        openapi_examples={"running": {"value": "running"}})] = None,
    gpu: Annotated[str | None, Query(max_length=64, description="one GPU profile id",
                                     openapi_examples={"a profile id": {"value": "adreno-302"}})] = None,
    limit: Annotated[int, Query(ge=1, le=1000, openapi_examples={"ten": {"value": 10}})] = 100,
) -> list[RolloutOut]:
    return lifecycle.listing(s, status, gpu, None, limit)


@router.get("/v1/admin/rollouts/{rollout_id}", response_model=RolloutOut, summary="One rollout",
            description="With every look and decision and their statistics. Example request: "
            "`GET /v1/admin/rollouts/3`.", responses={**ok(ROLLOUT_EXAMPLE), **_MISSING, **_INVALID})
def get_rollout(s: DbSession, rollout_id: RolloutId) -> RolloutOut:
    return _one(s, rollout_id)


def _by_hand(state: State, rollout_id: int, action: str, reason: str, share: float | None = None
             ) -> RolloutOut:
    with state.factory() as s, s.begin():
        try:
            lifecycle.by_hand(s, rollout_id, action, reason, share)
        except lifecycle.RolloutError as exc:
            raise HTTPException(exc.status, exc.reason) from None
        result = _one(s, rollout_id)
    state.cache.invalidate()
    return result


@router.post("/v1/admin/rollouts/{rollout_id}/promote", response_model=RolloutOut,
             summary="Promote a rollout by hand",
             description="To the plan's next stage (or `share`); at 1 the candidate becomes the GPU's "
             "settings (a new version for everyone). Recorded as the admin's. Example request: "
             "`POST /v1/admin/rollouts/3/promote` with the body below.",
             responses={**ok({**ROLLOUT_EXAMPLE, "status": "running", "share": 0.5}), **_MISSING,
                        **_CONFLICT, **_INVALID})
def promote(state: State, rollout_id: RolloutId, body: Annotated[PromoteIn, Body(openapi_examples={
        "next stage": {"value": {"reason": "looks fine on our test phones"}}})]) -> RolloutOut:
    return _by_hand(state, rollout_id, "promote", body.reason, body.share)


@router.post("/v1/admin/rollouts/{rollout_id}/abort", response_model=RolloutOut, summary="Abort a rollout",
             description="End it: the canary installs are back on the settings in force at their next "
             "game start. Example request: `POST /v1/admin/rollouts/3/abort` with the body below.",
             responses={**ok({**ROLLOUT_EXAMPLE, "status": "aborted"}), **_MISSING, **_CONFLICT,
                        **_INVALID})
def abort(state: State, rollout_id: RolloutId, body: Annotated[AbortIn, Body(openapi_examples={
        "abort": {"value": {"reason": "a crash report on this GPU"}}})]) -> RolloutOut:
    return _by_hand(state, rollout_id, "abort", body.reason)
