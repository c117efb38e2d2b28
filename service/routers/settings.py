"""`GET /v1/settings`: what a GPU gets at game start (the hottest endpoint: every game start)."""

from __future__ import annotations

import functools
import hashlib

from fastapi import APIRouter, Request, Response
from fastapi.responses import JSONResponse
from starlette.concurrency import run_in_threadpool

from service import store
from service.deps import FALLBACK_TIER, ServiceState
from service.ladder import TierLadder
from service.schemas import SettingsOut

router = APIRouter(tags=["settings"])

# The parameters are read by hand: FastAPI's per-parameter validation was a third of this
# endpoint's CPU. They are still documented in the schema.
PARAMS = [
    ("gpu", True, 512, "GL_RENDERER string as the device reports it"),
    ("device_model", False, 128, "device model (picks among configurations of one GPU)"),
    ("os", False, 64, "OS version"),
    ("app_version", False, 64, "game version"),
]


def _render(ladder: TierLadder, gpu: str, profile_id: str, kind: str,
            cur: store.Current | None) -> tuple[bytes, str]:
    if cur is None:
        tier, target, version, source = FALLBACK_TIER, 30, 0, "default"
    else:
        tier, target, version, source = cur.tier, cur.target_fps, cur.version, cur.source
        if cur.override:
            kind = "override"
    body = SettingsOut(gpu=gpu, profile=profile_id, match=kind, tier=tier,  # type: ignore[arg-type]
                       knobs=ladder.knobs.get(tier, {}), target_fps=target,
                       settings_version=version, source=source)  # type: ignore[arg-type]
    raw = body.model_dump_json().encode()
    return raw, '"' + hashlib.sha256(raw).hexdigest()[:32] + '"'


def _renderer(state: ServiceState):  # type: ignore[no-untyped-def]
    """Rendered bodies and ETags, keyed by the settings row too: a change renders anew."""
    if state.render_cache is None:
        state.render_cache = functools.lru_cache(maxsize=4096)(functools.partial(_render, state.ladder))
    return state.render_cache


@router.get("/v1/settings", response_model=SettingsOut,
            responses={304: {"description": "not modified (If-None-Match)"},
                       422: {"description": "missing or over-long parameter"}},
            openapi_extra={"parameters": [
                {"name": n, "in": "query", "required": req, "description": d,
                 "schema": {"type": "string", "maxLength": limit}} for n, req, limit, d in PARAMS]})
async def get_settings_for_gpu(request: Request) -> Response:
    state: ServiceState = request.app.state.service
    q = request.query_params
    for name, required, limit, _ in PARAMS:
        v = q.get(name)
        if (v is None and required) or (v is not None and len(v) > limit):
            msg = "Field required" if v is None else f"at most {limit} characters"
            return JSONResponse({"detail": [{"loc": ["query", name], "msg": msg,
                                             "type": "missing" if v is None else "string_too_long"}]},
                                status_code=422)
    gpu = q["gpu"]
    # async: the hot path is CPU only and skips the thread-pool hop; the cache reload (a query,
    # at most every settings_cache_s) still runs in the thread pool, off the event loop
    if state.cache.stale():
        await run_in_threadpool(state.cache.refresh)
    profile_id, kind = state.resolve_gpu(gpu, q.get("device_model"))
    raw, etag = _renderer(state)(gpu, profile_id, kind, state.cache.peek(profile_id))
    headers = {"ETag": etag, "Cache-Control": "private, max-age=60, must-revalidate"}
    inm = request.headers.get("if-none-match")
    if inm and etag in [t.strip().removeprefix("W/") for t in inm.split(",")]:
        return Response(status_code=304, headers=headers)
    return Response(raw, media_type="application/json", headers=headers)
