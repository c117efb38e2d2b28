"""Admin: pin and unpin a GPU's settings, list them, run the policy."""

from __future__ import annotations

from typing import Annotated

from fastapi import APIRouter, Depends, HTTPException, Path

from service import store
from service.deps import DbSession, ServiceState, State, require_admin
from service.policy import run_recompute
from service.schemas import GpuSettingsOut, OverrideIn, RecomputeOut

router = APIRouter(tags=["admin"], dependencies=[Depends(require_admin)])

GpuPath = Annotated[str, Path(max_length=512, description="a GPU profile id, or a GL_RENDERER string")]


def _profile(state: ServiceState, gpu: str) -> str:
    pid, kind = state.resolve_gpu(gpu)
    if kind == "default" and gpu != pid:
        raise HTTPException(404, f"no GPU profile matches {gpu!r}")
    return pid


def gpu_out(cur: store.Current) -> GpuSettingsOut:
    return GpuSettingsOut(profile=cur.profile_id, tier=cur.tier, target_fps=cur.target_fps,
                          settings_version=cur.version, source=cur.source, override=cur.override)


@router.put("/v1/admin/gpus/{gpu}/settings", response_model=GpuSettingsOut)
def pin(state: State, gpu: GpuPath, body: OverrideIn) -> GpuSettingsOut:
    if body.tier not in state.ladder.names:
        raise HTTPException(422, f"unknown tier {body.tier!r}")
    pid = _profile(state, gpu)
    with state.factory() as s, s.begin():
        if store.current(s, pid) is None:
            store.change(s, pid, body.tier, body.target_fps, "override", "created by override")
        store.set_override(s, pid, body.tier, body.target_fps, f"override: {body.reason}")
        cur = store.current(s, pid)
    state.cache.invalidate()
    assert cur is not None
    return gpu_out(cur)


@router.delete("/v1/admin/gpus/{gpu}/settings", response_model=GpuSettingsOut)
def unpin(state: State, gpu: GpuPath) -> GpuSettingsOut:
    pid = _profile(state, gpu)
    with state.factory() as s, s.begin():
        cur = store.current(s, pid)
        if cur is None or not cur.override:
            raise HTTPException(404, f"{pid} has no override")
        store.set_override(s, pid, None, None, "override removed")
        cur = store.current(s, pid)
    state.cache.invalidate()
    assert cur is not None
    return gpu_out(cur)


@router.get("/v1/admin/gpus", response_model=list[GpuSettingsOut])
def list_gpus(s: DbSession) -> list[GpuSettingsOut]:
    return [gpu_out(c) for c in store.all_current(s).values()]


@router.post("/v1/admin/recompute", response_model=RecomputeOut)
def recompute(state: State) -> RecomputeOut:
    return run_recompute(state.factory, state.cfg, state.ladder, state.cache)
