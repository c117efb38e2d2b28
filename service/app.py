"""The FastAPI application: settings, analytics ingest, admin, dashboard, health."""

from __future__ import annotations

import asyncio
import contextlib
import functools
import hashlib
import hmac
import json
import logging
from collections.abc import AsyncIterator
from datetime import datetime
from typing import Annotated

from fastapi import Body, Depends, FastAPI, Header, HTTPException, Path, Query, Request, Response
from fastapi.exceptions import RequestValidationError
from fastapi.middleware.cors import CORSMiddleware
from fastapi.responses import JSONResponse
from sqlalchemy import select, text
from starlette.concurrency import run_in_threadpool
from starlette.types import ASGIApp, Message, Receive, Scope, Send

from device_profiles import Match, match
from service import dashboard, policy, store
from service.config import ServiceSettings, get_settings
from service.db import make_engine, session_factory
from service.schemas import (
    DashboardOut,
    GpuSettingsOut,
    IngestOut,
    OverrideIn,
    PolicyChangeOut,
    RecomputeOut,
    SessionBatchIn,
    SessionReportIn,
    SettingsOut,
)
from service.tables import GpuSettings
from service.web import pages
from simulator.workload import game_workload

log = logging.getLogger("fidelity.service")
ON_TARGET_SLACK = 0.97  # a session is on target when its average FPS is within 3 % of the target
FALLBACK_TIER = "low"  # a GPU nobody has seeded yet: conservative until it is


class BodyLimit:
    """Refuse request bodies over `limit` bytes with 413, whether announced or streamed."""

    def __init__(self, app: ASGIApp, limit: int) -> None:
        self.app = app
        self.limit = limit

    async def __call__(self, scope: Scope, receive: Receive, send: Send) -> None:
        if scope["type"] != "http":
            await self.app(scope, receive, send)
            return
        for name, value in scope.get("headers", []):
            if name == b"content-length" and value.isdigit() and int(value) > self.limit:
                await _too_large(send, self.limit)
                return
        seen = 0

        async def limited() -> Message:
            nonlocal seen
            msg = await receive()
            if msg["type"] == "http.request":
                seen += len(msg.get("body", b""))
                if seen > self.limit:
                    raise _BodyTooLarge
            return msg

        try:
            await self.app(scope, limited, send)
        except _BodyTooLarge:
            await _too_large(send, self.limit)


class _BodyTooLarge(Exception):
    pass


async def _too_large(send: Send, limit: int) -> None:
    body = json.dumps({"detail": f"request body over {limit} bytes"}).encode()
    await send({"type": "http.response.start", "status": 413,
                "headers": [(b"content-type", b"application/json"),
                            (b"content-length", str(len(body)).encode())]})
    await send({"type": "http.response.body", "body": body})


def _const_eq(given: str, expected: str) -> bool:
    return hmac.compare_digest(given.encode(), expected.encode())


def create_app(cfg: ServiceSettings | None = None) -> FastAPI:
    cfg = cfg or get_settings()
    engine = make_engine(cfg.database_url)
    factory = session_factory(engine)
    cache = store.SettingsCache(factory, cfg.settings_cache_s)
    workload = game_workload()
    tiers = {t.name: t for t in workload.tiers}

    @contextlib.asynccontextmanager
    async def lifespan(_: FastAPI) -> AsyncIterator[None]:
        task = None
        if cfg.recompute_interval_s > 0:
            task = asyncio.create_task(_periodic())
        yield
        if task is not None:
            task.cancel()
        engine.dispose()

    async def _periodic() -> None:
        while True:
            await asyncio.sleep(cfg.recompute_interval_s)
            try:
                await run_in_threadpool(_recompute)
            except Exception:  # keep the loop alive; the next run retries
                log.exception("periodic recompute failed")

    app = FastAPI(
        title="fidelity quality service",
        version="1",
        description="Per-GPU quality settings at game start; FPS and battery analytics in; "
        "a policy that learns better settings; the analytics dashboard.",
        lifespan=lifespan,
    )
    if cfg.cors_origins:
        app.add_middleware(CORSMiddleware, allow_origins=cfg.cors_origins, allow_methods=["*"],
                           allow_headers=["*"])
    app.add_middleware(BodyLimit, limit=cfg.max_body_bytes)  # type: ignore[arg-type]

    @app.exception_handler(RequestValidationError)
    async def _invalid(_: Request, exc: RequestValidationError) -> JSONResponse:
        # the offending input is not echoed back: it may be huge, or NaN (not JSON)
        detail = [{"loc": list(e.get("loc", ())), "msg": str(e.get("msg", "")),
                   "type": str(e.get("type", ""))} for e in exc.errors()]
        return JSONResponse({"detail": detail}, status_code=422)

    @app.exception_handler(Exception)
    async def _internal(_: Request, exc: Exception) -> JSONResponse:
        log.exception("unhandled error", exc_info=exc)
        return JSONResponse({"detail": "internal server error"}, status_code=500)

    # -- auth ------------------------------------------------------------------------
    def require_api_key(x_api_key: Annotated[str | None, Header()] = None) -> None:
        if not cfg.api_keys:
            raise HTTPException(403, "ingest is disabled: no API keys are configured "
                                     "(set FIDELITY_API_KEYS)")
        if not x_api_key:
            raise HTTPException(401, "missing X-Api-Key header")
        if not any(_const_eq(x_api_key, k) for k in cfg.api_keys):
            raise HTTPException(403, "invalid API key")

    def require_admin(authorization: Annotated[str | None, Header()] = None) -> None:
        if not cfg.admin_token:
            raise HTTPException(403, "admin is disabled: set FIDELITY_ADMIN_TOKEN")
        if not authorization or not authorization.startswith("Bearer "):
            raise HTTPException(401, "missing bearer token", headers={"WWW-Authenticate": "Bearer"})
        if not _const_eq(authorization[7:], cfg.admin_token):
            raise HTTPException(403, "invalid admin token")

    def resolve_gpu(gpu: str, device_model: str | None = None) -> Match:
        """device_profiles' one resolver, as the CLI and the simulator use it."""
        return match(gpu, device_model or "")

    # -- settings --------------------------------------------------------------------
    @functools.lru_cache(maxsize=4096)  # keyed by the settings row too: a change renders anew
    def _render_settings(gpu: str, profile_id: str, kind: str, via: str, reason: str | None,
                         cur: store.Current | None) -> tuple[bytes, str]:
        if reason is not None:  # cannot run the game: no tier, a reason (documented in the schema)
            body = SettingsOut(gpu=gpu, profile=profile_id, match=kind, via=via,  # type: ignore[arg-type]
                               supported=False, reason=reason, tier=None, knobs={},
                               target_fps=None, settings_version=0, source="unsupported")
        else:
            if cur is None:
                tier, target, version, source = FALLBACK_TIER, 30, 0, "default"
            else:
                tier, target, version, source = cur.tier, cur.target_fps, cur.version, cur.source
                if cur.override:
                    kind = "override"
            knobs = tiers[tier].knobs if tier in tiers else {}
            body = SettingsOut(gpu=gpu, profile=profile_id, match=kind, via=via, supported=True,  # type: ignore[arg-type]
                               tier=tier, knobs=knobs, target_fps=target,
                               settings_version=version, source=source)  # type: ignore[arg-type]
        raw = body.model_dump_json().encode()
        return raw, '"' + hashlib.sha256(raw).hexdigest()[:32] + '"'

    def _current(m: Match) -> store.Current | None:
        """A GPU's own settings row, else (a profile derived at match time) its proxy's."""
        cur = cache.peek(m.profile_id)
        if cur is None and m.settings_profile and m.settings_profile != m.profile_id:
            cur = cache.peek(m.settings_profile)
        return cur

    # The hottest endpoint (every game start) reads its query by hand: FastAPI's per-parameter
    # validation was a third of its CPU. The parameters are still documented in the schema.
    settings_params = [
        ("gpu", True, 512, "GL_RENDERER string as the device reports it"),
        ("device_model", False, 128, "device model (picks among configurations of one GPU)"),
        ("os", False, 64, "OS version"),
        ("app_version", False, 64, "game version"),
    ]

    @app.get("/v1/settings", response_model=SettingsOut, tags=["settings"],
             responses={304: {"description": "not modified (If-None-Match)"},
                        422: {"description": "missing or over-long parameter"}},
             openapi_extra={"parameters": [
                 {"name": n, "in": "query", "required": req, "description": d,
                  "schema": {"type": "string", "maxLength": limit}}
                 for n, req, limit, d in settings_params]})
    async def get_settings_for_gpu(request: Request) -> Response:
        q = request.query_params
        for name, required, limit, _ in settings_params:
            v = q.get(name)
            if (v is None and required) or (v is not None and len(v) > limit):
                msg = "Field required" if v is None else f"at most {limit} characters"
                return JSONResponse({"detail": [{"loc": ["query", name], "msg": msg,
                                                 "type": "missing" if v is None else "string_too_long"}]},
                                    status_code=422)
        gpu = q["gpu"]
        # async: the hot path is CPU only and skips the thread-pool hop; the cache reload (a query,
        # at most every settings_cache_s) still runs in the thread pool, off the event loop
        if cache.stale():
            await run_in_threadpool(cache.refresh)
        m = resolve_gpu(gpu, q.get("device_model"))
        reason = None if m.supported else m.reason
        raw, etag = _render_settings(gpu, m.profile_id, m.kind, m.via, reason,
                                     None if reason else _current(m))
        headers = {"ETag": etag, "Cache-Control": "private, max-age=60, must-revalidate"}
        inm = request.headers.get("if-none-match")
        if inm and etag in [t.strip().removeprefix("W/") for t in inm.split(",")]:
            return Response(status_code=304, headers=headers)
        return Response(raw, media_type="application/json", headers=headers)

    # -- analytics -------------------------------------------------------------------
    @app.post("/v1/analytics/sessions", response_model=IngestOut, tags=["analytics"],
              dependencies=[Depends(require_api_key)])
    def ingest(payload: Annotated[SessionReportIn | SessionBatchIn, Body()]) -> IngestOut:
        reports = payload.sessions if isinstance(payload, SessionBatchIn) else [payload]
        if len(reports) > cfg.max_batch:
            raise HTTPException(413, f"at most {cfg.max_batch} sessions per request")
        for r in reports:
            if r.tier not in tiers:
                raise HTTPException(422, f"session {r.session_id}: unknown tier {r.tier!r}")
            if r.final_tier is not None and r.final_tier not in tiers:
                raise HTTPException(422, f"session {r.session_id}: unknown final_tier")
        with factory() as s, s.begin():  # committed before the 2xx goes out
            accepted, dups = store.ingest(
                s, [(r, resolve_gpu(r.gpu, r.device_model).profile_id) for r in reports],
                ON_TARGET_SLACK)
        return IngestOut(accepted=accepted, duplicates=dups)

    # -- admin -----------------------------------------------------------------------
    def _admin_profile(gpu: str) -> str:
        m = resolve_gpu(gpu)
        if m.kind == "default" and gpu != m.profile_id:
            raise HTTPException(404, f"no GPU profile matches {gpu!r}")
        if not m.supported:
            raise HTTPException(422, f"{m.profile_id} is unsupported: {m.reason}")
        return m.profile_id

    @app.put("/v1/admin/gpus/{gpu}/settings", response_model=GpuSettingsOut, tags=["admin"],
             dependencies=[Depends(require_admin)])
    def pin(gpu: Annotated[str, Path(max_length=512)], body: OverrideIn) -> GpuSettingsOut:
        if body.tier not in tiers:
            raise HTTPException(422, f"unknown tier {body.tier!r}")
        pid = _admin_profile(gpu)
        with factory() as s, s.begin():
            if s.get(GpuSettings, pid) is None:
                store.change(s, pid, body.tier, body.target_fps, "override", "created by override")
            store.set_override(s, pid, body.tier, body.target_fps, f"override: {body.reason}")
            cur = store.effective(s.get(GpuSettings, pid))  # type: ignore[arg-type]
        cache.invalidate()
        return _gpu_out(cur)

    @app.delete("/v1/admin/gpus/{gpu}/settings", response_model=GpuSettingsOut, tags=["admin"],
                dependencies=[Depends(require_admin)])
    def unpin(gpu: Annotated[str, Path(max_length=512)]) -> GpuSettingsOut:
        pid = _admin_profile(gpu)
        with factory() as s, s.begin():
            row = s.get(GpuSettings, pid)
            if row is None or row.override_tier is None:
                raise HTTPException(404, f"{pid} has no override")
            store.set_override(s, pid, None, None, "override removed")
            cur = store.effective(row)
        cache.invalidate()
        return _gpu_out(cur)

    @app.get("/v1/admin/gpus", response_model=list[GpuSettingsOut], tags=["admin"],
             dependencies=[Depends(require_admin)])
    def list_gpus() -> list[GpuSettingsOut]:
        with factory() as s:
            return [_gpu_out(store.effective(r)) for r in s.scalars(
                select(GpuSettings).order_by(GpuSettings.profile_id))]

    def _recompute() -> RecomputeOut:
        with factory() as s, s.begin():
            examined, changes = policy.recompute(s, cfg)
            out = RecomputeOut(examined=examined, changed=[PolicyChangeOut(
                profile=c.profile_id, version=c.version, from_tier=c.from_tier, to_tier=c.to_tier,
                target_fps=c.target_fps, reason=c.reason, at=c.at or datetime.now().astimezone())
                for c in changes])
        cache.invalidate()
        return out

    @app.post("/v1/admin/recompute", response_model=RecomputeOut, tags=["admin"],
              dependencies=[Depends(require_admin)])
    def recompute() -> RecomputeOut:
        return _recompute()

    # -- dashboard and health --------------------------------------------------------
    @app.get("/v1/dashboard", response_model=DashboardOut, tags=["dashboard"])
    def get_dashboard(since: Annotated[datetime | None, Query()] = None) -> DashboardOut:
        with factory() as s:
            return dashboard.build(s, since)

    app.include_router(pages.router(cfg, factory))  # the same dashboard as web pages (service/web)

    @app.get("/healthz", tags=["health"])
    async def healthz() -> dict[str, str]:
        return {"status": "ok"}

    @app.get("/readyz", tags=["health"])
    def readyz() -> JSONResponse:
        try:
            with engine.connect() as c:
                c.execute(text("SELECT 1"))
        except Exception:
            return JSONResponse({"status": "database unreachable"}, status_code=503)
        return JSONResponse({"status": "ready"})

    return app


def _gpu_out(cur: store.Current) -> GpuSettingsOut:
    return GpuSettingsOut(profile=cur.profile_id, tier=cur.tier, target_fps=cur.target_fps,
                          settings_version=cur.version, source=cur.source, override=cur.override)
