"""Admin: register the game's releases, pin and unpin a GPU's settings (for every release, or one),
list them, run the policy."""

from __future__ import annotations

from typing import Annotated

from fastapi import APIRouter, Body, Depends, HTTPException, Path, Query

from service import store
from service.api_docs import (
    GPU_SETTINGS_EXAMPLE,
    OVERRIDE_EXAMPLES,
    RECOMPUTE_EXAMPLE,
    THROTTLED,
    errors,
    ok,
)
from service.deps import DbSession, ServiceState, State, require_admin
from service.policy import run_recompute
from service.rollouts import lifecycle
from service.schemas import (
    APP_VERSION_PATTERN,
    ErrorOut,
    GpuSettingsOut,
    OverrideIn,
    RecomputeOut,
    ReleaseIn,
    ReleaseOut,
)
from service.tables import ALL_RELEASES

router = APIRouter(tags=["admin"], dependencies=[Depends(require_admin)],
                   responses={**errors(401, 403), **THROTTLED})

GpuPath = Annotated[str, Path(max_length=512, description="a GPU profile id, or a GL_RENDERER string "
                                                          "that names exactly one profile",
                              openapi_examples={"a profile id": {"value": "adreno-530"}})]
Release = Annotated[str | None, Query(max_length=64, pattern=APP_VERSION_PATTERN,
                                      description="pin for this release only (default: every release)",
                                      openapi_examples={"a release": {"value": "1.4.2"}})]


def _profile(state: ServiceState, gpu: str) -> str:
    """Admin paths name one GPU exactly (`ServiceState.exact_gpu`: `Mali` would pin whichever Mali
    profile the family rules pick), and one that can run the game."""
    pid, supported, reason = state.exact_gpu(gpu)
    if not supported:  # no tier can be pinned for a GPU that cannot run the game
        raise HTTPException(422, f"{pid} is unsupported: {reason}")
    return pid


def gpu_out(cur: store.Current) -> GpuSettingsOut:
    return GpuSettingsOut(profile=cur.profile_id, app_version=cur.app_version, tier=cur.tier,
                          target_fps=cur.target_fps, settings_version=cur.version, source=cur.source,
                          override=cur.override)


@router.put("/v1/admin/gpus/{gpu}/settings", response_model=GpuSettingsOut, summary="Pin a GPU's settings",
            description="An override the policy leaves alone, for every release or one. Example request: "
            "`PUT /v1/admin/gpus/adreno-530/settings?app_version=1.4.2` with the body below.",
            responses={**ok(GPU_SETTINGS_EXAMPLE), **errors(404, 422)})
def pin(state: State, gpu: GpuPath, body: Annotated[OverrideIn, Body(openapi_examples=OVERRIDE_EXAMPLES)],
        app_version: Release = None) -> GpuSettingsOut:
    if body.tier not in state.ladder.names:
        raise HTTPException(422, f"unknown tier {body.tier!r}")
    pid = _profile(state, gpu)
    rel = app_version or ALL_RELEASES
    with state.factory() as s, s.begin():
        # the lock order (service.store.locks): the GPU's running rollouts before its settings rows,
        # as the policy run takes them (the other way round, a pin and a run deadlocked)
        lifecycle.abort_pair(s, pid, rel, f"forced: an admin pinned {body.tier} ({body.reason})")
        if rel != ALL_RELEASES:  # a pin for a release says it exists: registered with it
            store.register_release(s, rel, "registered by a pin")
        if store.row(s, pid, rel) is None:  # a row to hold the pin (a release's: dropped on unpin)
            base = store.current(s, pid, rel)
            tier, target = (base.tier, base.target_fps) if base else (body.tier, body.target_fps)
            store.change(s, pid, tier, target, "override", "created by override", app_version=rel)
        store.set_override(s, pid, body.tier, body.target_fps,
                           f"override: {body.reason} (forced: no rollout)", app_version=rel)
        cur = store.row(s, pid, rel)
    state.cache.invalidate()
    assert cur is not None
    return gpu_out(cur)


@router.delete("/v1/admin/gpus/{gpu}/settings", response_model=GpuSettingsOut, summary="Remove a pin",
               description="The GPU (and release) gets what it had before the pin. Example request: "
               "`DELETE /v1/admin/gpus/adreno-530/settings?app_version=1.4.2`.",
               responses={**ok({**GPU_SETTINGS_EXAMPLE, "source": "policy", "override": False}),
                          **errors(404, 422)})
def unpin(state: State, gpu: GpuPath, app_version: Release = None) -> GpuSettingsOut:
    pid = _profile(state, gpu)
    rel = app_version or ALL_RELEASES
    with state.factory() as s, s.begin():
        cur = store.row(s, pid, rel)
        if cur is None or not cur.override:
            raise HTTPException(404, f"{pid} has no override" + (f" for release {rel}" if app_version else ""))
        if rel != ALL_RELEASES and cur.source == "override":
            store.delete_row(s, pid, rel, "override removed")
        else:
            store.set_override(s, pid, None, None, "override removed", app_version=rel)
        after = store.current(s, pid, rel)
    state.cache.invalidate()
    if after is None:
        raise HTTPException(404, f"{pid} has no settings")
    return gpu_out(after)


@router.get("/v1/admin/gpus", response_model=list[GpuSettingsOut], summary="Every settings row",
            description="Per GPU, its settings for every release and those of single releases. "
            "Example request: `GET /v1/admin/gpus`.", responses=ok([GPU_SETTINGS_EXAMPLE]))
def list_gpus(s: DbSession) -> list[GpuSettingsOut]:
    return [gpu_out(c) for c in store.all_rows(s).values()]


@router.post("/v1/admin/recompute", response_model=RecomputeOut, summary="Run the policy now",
             description="What the periodic run does (one run at a time across workers). "
             "Example request: `POST /v1/admin/recompute` (no body).", responses=ok(RECOMPUTE_EXAMPLE))
def recompute(state: State) -> RecomputeOut:
    return run_recompute(state.factory, state.cfg, state.ladder, state.cache)


RELEASE_EXAMPLE = {"app_version": "1.4.2", "note": "store build 118", "registered_at": "2025-06-01T12:00:00Z"}
ReleasePath = Annotated[str, Path(max_length=64, pattern=APP_VERSION_PATTERN, description="the release, "
                                  "as the game sends it in app_version",
                                  openapi_examples={"a release": {"value": "1.4.2"}})]


def _release_out(r: object) -> ReleaseOut:
    return ReleaseOut.model_validate(r, from_attributes=True)


@router.get("/v1/admin/releases", response_model=list[ReleaseOut], summary="The registered releases",
            description="Only these have evidence, learned settings and dashboard rows of their own; a "
            "report naming another counts toward every release's settings ('*'). Example request: "
            "`GET /v1/admin/releases`.", responses=ok([RELEASE_EXAMPLE]))
def list_releases(s: DbSession) -> list[ReleaseOut]:
    return [_release_out(r) for r in store.releases(s)]


@router.put("/v1/admin/releases/{app_version}", response_model=ReleaseOut, summary="Register a release",
            description="Idempotent. From now on (every worker within FIDELITY_SETTINGS_CACHE_S) its reports "
            "are evidence for it alone, and the policy may learn settings for it. Pinning settings for "
            "a release registers it too. Example request: `PUT /v1/admin/releases/1.4.2` with the body "
            "below.", responses={**ok(RELEASE_EXAMPLE), **errors(422)})
def register_release(state: State, app_version: ReleasePath,
                     body: Annotated[ReleaseIn | None, Body(openapi_examples={
                         "with a note": {"value": {"note": "store build 118"}}})] = None) -> ReleaseOut:
    with state.factory() as s, s.begin():
        r, _ = store.register_release(s, app_version, body.note if body else "")
        out = _release_out(r)
    state.cache.invalidate()
    return out


@router.delete("/v1/admin/releases/{app_version}", response_model=ReleaseOut, summary="Forget a release",
               description="Its later reports count toward every release's settings again. Refused "
               "while the release has settings of its own (unpin them first). Example request: "
               "`DELETE /v1/admin/releases/1.4.2`.",
               responses={**ok(RELEASE_EXAMPLE), **errors(404, 422),
                          409: {"description": "the release still has settings of its own",
                                "model": ErrorOut, "content": {"application/json": {"example": {
                                    "detail": "release 1.4.2 has settings of its own on 2 GPUs: "
                                              "unpin them first"}}}}})
def unregister_release(state: State, app_version: ReleasePath) -> ReleaseOut:
    with state.factory() as s, s.begin():
        have = {r.app_version: r for r in store.releases(s)}
        if app_version not in have:
            raise HTTPException(404, f"release {app_version} is not registered")
        n = store.release_rows(s, app_version)
        if n:
            raise HTTPException(409, f"release {app_version} has settings of its own on {n} GPUs: "
                                     "unpin them first")
        out = _release_out(have[app_version])
        store.unregister_release(s, app_version)
    state.cache.invalidate()
    return out
