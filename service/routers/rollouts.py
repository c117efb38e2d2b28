"""Admin: staged rollouts. Start one of a given tier for a GPU, list them with their evidence,
promote or abort one by hand. The policy runs them by their plans (`POST /v1/admin/recompute`)."""

from __future__ import annotations

from typing import Annotated, Literal

from fastapi import APIRouter, Depends, HTTPException, Path, Query

from service import store
from service.deps import DbSession, State, require_admin
from service.rollouts import lifecycle
from service.rollouts.schemas import AbortIn, PromoteIn, RolloutIn, RolloutOut
from service.routers.admin import GpuPath, _profile
from service.store import rollouts as rstore

router = APIRouter(tags=["rollouts"], dependencies=[Depends(require_admin)])
RolloutId = Annotated[int, Path(ge=1, le=2**31 - 1)]


def _one(s: DbSession, rollout_id: int) -> RolloutOut:
    ro = rstore.get(s, rollout_id)
    if ro is None:
        raise HTTPException(404, f"no rollout {rollout_id}")
    return lifecycle.out(ro, rstore.decisions(s, [ro.id]))


@router.post("/v1/admin/gpus/{gpu}/rollouts", response_model=RolloutOut, status_code=201,
             responses={409: {"description": "a rollout already runs for the GPU, or it is pinned"},
                        422: {"description": "unknown tier, or the settings it already plays"}})
def start(state: State, gpu: GpuPath, body: RolloutIn) -> RolloutOut:
    """A rollout of `tier` against the GPU's settings in force (for one release, or every
    release): the canary share of its installs gets it, the rest are the control."""
    pid = _profile(state, gpu)
    rel = body.app_version or "*"
    with state.factory() as s, s.begin():
        cur = store.current(s, pid, rel)
        if cur is None:
            raise HTTPException(404, f"{pid} has no settings yet (seed them first)")
        try:
            ro, _ = lifecycle.start(s, cur, rel, body.tier, body.target_fps or cur.target_fps, state.ladder,
                                    source="admin", reason=f"admin: {body.reason}",
                                    plan=body.plan or lifecycle.default_plan(state.cfg))
        except lifecycle.RolloutError as exc:
            raise HTTPException(exc.status, exc.reason) from None
        result = _one(s, ro.id)
    state.cache.invalidate()
    return result


@router.get("/v1/admin/rollouts", response_model=list[RolloutOut])
def list_rollouts(
    s: DbSession,
    status: Annotated[Literal["running", "promoted", "reverted", "aborted"] | None, Query()] = None,
    gpu: Annotated[str | None, Query(max_length=64, description="one GPU profile id")] = None,
    limit: Annotated[int, Query(ge=1, le=1000)] = 100,
) -> list[RolloutOut]:
    """Newest first, each with its latest evaluation's statistics and its decisions."""
    return lifecycle.listing(s, status, gpu, None, limit)


@router.get("/v1/admin/rollouts/{rollout_id}", response_model=RolloutOut)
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


@router.post("/v1/admin/rollouts/{rollout_id}/promote", response_model=RolloutOut)
def promote(state: State, rollout_id: RolloutId, body: PromoteIn) -> RolloutOut:
    """To the plan's next stage (or `share`); at 1 the candidate becomes the GPU's settings."""
    return _by_hand(state, rollout_id, "promote", body.reason, body.share)


@router.post("/v1/admin/rollouts/{rollout_id}/abort", response_model=RolloutOut)
def abort(state: State, rollout_id: RolloutId, body: AbortIn) -> RolloutOut:
    """End it: the canary installs are back on the settings in force at their next game start."""
    return _by_hand(state, rollout_id, "abort", body.reason)
