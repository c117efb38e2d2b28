"""`GET /v1/settings`: what a GPU gets at game start (the hottest endpoint: every game start)."""

from __future__ import annotations

import functools
import hashlib
import math

from fastapi import APIRouter, Request, Response
from fastapi.responses import JSONResponse
from starlette.concurrency import run_in_threadpool

from service import store
from service.api_docs import SETTINGS_EXAMPLES, ok
from service.deps import ServiceState
from service.ladder import TierLadder
from service.ratelimit import source_address
from service.rollouts import assign
from service.rollouts.lifecycle import canary_settings
from service.rollouts.schemas import RolloutRef
from service.schemas import ErrorOut, SettingsOut
from service.soc_settings import row_to_serve

router = APIRouter(tags=["settings"])

# The parameters are read by hand: FastAPI's per-parameter validation was a third of this
# endpoint's CPU. They are still documented in the schema.
PARAMS = [
    ("gpu", True, 512, "GL_RENDERER string as the device reports it", "Adreno (TM) 530"),
    ("device_model", False, 128, "device model (picks among configurations of one GPU)",
     "Samsung Galaxy S7 (Snapdragon 820)"),
    ("os", False, 64, "OS version", "Android 13"),
    ("app_version", False, 64, "the game's release: settings pinned or learned for it, else the "
     "GPU's settings for every release", "1.4.2"),
    ("install_id", False, 64, "the installation's stable id: its arm of a staged rollout, for an "
     "install known before the rollout started (without it, or new: the settings in force)",
     "install-7f3a"),
]


def _render(ladder: TierLadder, gpu: str, profile_id: str, kind: str, via: str, configuration: str,
            reason: str | None, cur: store.Current | None,
            rollout: tuple[int, str] | None = None, soc: str = "") -> tuple[bytes, str]:
    if reason is not None:  # cannot run the game: no tier, a reason (documented in the schema)
        body = SettingsOut(gpu=gpu, profile=profile_id, match=kind, via=via,  # type: ignore[arg-type]
                           configuration=configuration, supported=False, reason=reason, tier=None,
                           knobs={}, target_fps=None, settings_version=0, source="unsupported")
        raw = body.model_dump_json().encode()
        return raw, '"' + hashlib.sha256(raw).hexdigest()[:32] + '"'
    if cur is None:
        tier, target, version, source, rel = store.FALLBACK_TIER, store.FALLBACK_TARGET, 0, "default", "*"
    else:
        tier, target, version, source, rel = cur.tier, cur.target_fps, cur.version, cur.source, cur.app_version
        if cur.override:
            kind = "override"
    body = SettingsOut(gpu=gpu, profile=profile_id, match=kind, via=via, tier=tier,  # type: ignore[arg-type]
                       configuration=configuration,
                       knobs=ladder.knobs.get(tier, {}), target_fps=target,
                       settings_version=version, source=source, app_version=rel, soc=soc,  # type: ignore[arg-type]
                       rollout=None if rollout is None else RolloutRef(id=rollout[0], arm=rollout[1]))  # type: ignore[arg-type]
    raw = body.model_dump_json().encode()
    return raw, '"' + hashlib.sha256(raw).hexdigest()[:32] + '"'


def _renderer(state: ServiceState):  # type: ignore[no-untyped-def]
    """Rendered bodies and ETags, keyed by the settings row too: a change renders anew."""
    if state.render_cache is None:
        state.render_cache = functools.lru_cache(maxsize=4096)(functools.partial(_render, state.ladder))
    return state.render_cache


def _not_modified(inm: str, etag: str) -> bool:
    """If-None-Match: `*` matches any current representation (there always is one: an unknown GPU
    gets the fallback), otherwise a weak comparison of the listed tags (RFC 9110 13.1.2)."""
    tags = [t.strip() for t in inm.split(",")]
    return "*" in tags or etag in [t.removeprefix("W/") for t in tags]


@router.get("/v1/settings", response_model=SettingsOut, summary="Settings for a GPU at game start",
            description="The tier, its knobs and the target FPS for this GPU (and release). Unknown GPUs "
            "get a conservative fallback, never a stronger GPU's settings. Send the ETag back in "
            "`If-None-Match` (or `*`: any current settings) for a 304. Example request: "
            "`GET /v1/settings?gpu=Adreno%20(TM)%20530&device_model=SM-G930F&app_version=1.4.2`.",
            responses={**ok(SETTINGS_EXAMPLES, "the settings (ETag, Cache-Control), or that the GPU "
                                         "cannot run the game", named=True),
                       304: {"description": "not modified (If-None-Match matched, or was `*`)"},
                       429: {"description": "rate limit of the source address (FIDELITY_RATE_SOURCE_PER_S): "
                             "retry after `Retry-After` seconds", "model": ErrorOut,
                             "headers": {"Retry-After": {"description": "seconds to wait",
                                                         "schema": {"type": "integer"}}},
                             "content": {"application/json": {"example": {
                                 "detail": "rate limit: too many settings requests from this address"}}}},
                       422: {"description": "missing or over-long parameter", "content": {
                           "application/json": {"example": {"detail": [
                               {"loc": ["query", "gpu"], "msg": "Field required", "type": "missing"}]}}}}},
            openapi_extra={"parameters": [
                *({"name": n, "in": "query", "required": req, "description": d, "example": ex,
                   "schema": {"type": "string", "maxLength": limit}} for n, req, limit, d, ex in PARAMS),
                {"name": "If-None-Match", "in": "header", "required": False,
                 "description": "the ETag of the settings the client holds (or `*`): 304 when current",
                 "example": '"3f2a9c1e"', "schema": {"type": "string"}}]})
async def get_settings_for_gpu(request: Request) -> Response:
    state: ServiceState = request.app.state.service
    q = request.query_params
    for name, required, limit, _, _ in PARAMS:
        v = q.get(name)
        if (v is None and required) or (v is not None and len(v) > limit):
            msg = "Field required" if v is None else f"at most {limit} characters"
            return JSONResponse({"detail": [{"loc": ["query", name], "msg": msg,
                                             "type": "missing" if v is None else "string_too_long"}]},
                                status_code=422)
    if state.sources is not None:
        src = source_address(request.client.host if request.client else None,
                             request.headers.get(state.cfg.trusted_proxy_header), state.proxies)
        wait = state.sources.take(src)
        if wait is not None:
            return JSONResponse({"detail": "rate limit: too many settings requests from this address"},
                                status_code=429, headers={"Retry-After": str(max(1, math.ceil(wait)))})
    gpu = q["gpu"]
    # async: the hot path is CPU only and skips the thread-pool hop. A stale cache is reloaded in
    # the background, one reload at a time, and this request is answered from the snapshot; only
    # with none yet (the first request) or none allowed (settings_cache_s 0) does it wait, in the
    # thread pool, off the event loop
    if state.cache.stale():
        if state.cache.serves_stale():
            state.cache.revalidate()
        else:
            await run_in_threadpool(state.cache.refresh_if_stale)
    m = state.match_gpu(gpu, q.get("device_model"))
    profile_id = m.profile_id
    if not m.supported:  # OpenGL ES 2.0 only: 200 with "supported": false and the reason, no tier
        raw, etag = _renderer(state)(gpu, profile_id, m.kind, m.via, m.configuration,
                                     m.reason or "unsupported GPU", None)
    else:
        # a profile derived at match time is served the stored settings of the one it came from;
        # a device whose SoC has its own row, that row (`service.soc_settings`)
        release = q.get("app_version") or ""
        settings_id = m.settings_profile or profile_id
        soc = state.soc_row(settings_id, m.kind, q.get("device_model"))
        settings_id = row_to_serve(settings_id, soc and soc[0], state.cache.peek, release)
        soc_name = soc[1] if soc is not None and settings_id == soc[0] else ""
        cur = state.cache.peek(settings_id, release)
        # a staged rollout: the install's arm by a stable hash; each arm its own version, body and ETag
        ro = state.rollouts.lookup(cur, release)
        arm = None
        if ro is not None and cur is not None:
            install = q.get("install_id")
            arm = assign.arm(install, settings_id, ro.id, ro.share, ro.arm_key)
            # the canary only to installs known before the rollout started: an id invented now
            # plays control, so asking tells nobody which invented ids would land in the canary
            if arm == "canary" and not state.rollouts.known(ro, install):
                arm = "control"
            if arm == "canary":
                cur = canary_settings(cur, ro)
        raw, etag = _renderer(state)(gpu, profile_id, m.kind, m.via, m.configuration, None, cur,
                                     None if ro is None else (ro.id, arm), soc_name)
    headers = {"ETag": etag, "Cache-Control": "private, max-age=60, must-revalidate"}
    inm = request.headers.get("if-none-match")
    if inm and _not_modified(inm, etag):
        return Response(status_code=304, headers=headers)
    return Response(raw, media_type="application/json", headers=headers)
