"""The FastAPI application: state, middleware, error handlers, the routers, the periodic policy run."""

from __future__ import annotations

import asyncio
import contextlib
import gc
import logging
import math
import sqlite3
from collections.abc import AsyncIterator, Callable

import psycopg
from fastapi import FastAPI, Request
from fastapi.exceptions import RequestValidationError
from fastapi.middleware.cors import CORSMiddleware
from fastapi.responses import JSONResponse
from sqlalchemy.exc import OperationalError
from starlette.concurrency import run_in_threadpool

from service import store
from service.api_docs import document_body_limit, mount_offline_docs
from service.config import ServiceSettings, get_settings
from service.deps import ServiceState
from service.middleware import BodyLimit, RelativeRedirects
from service.policy import run_recompute
from service.retention import maintain
from service.routers import admin, analytics, dashboard, health, rollouts, settings
from service.web import pages

log = logging.getLogger("fidelity.service")


def create_app(cfg: ServiceSettings | None = None) -> FastAPI:
    state = ServiceState.build(cfg or get_settings())
    cfg = state.cfg

    async def _every(interval_s: float, job: Callable[[], object], what: str) -> None:
        while True:
            await asyncio.sleep(interval_s)
            try:
                await run_in_threadpool(job)
            except Exception:  # keep the loop alive; the next run retries
                log.exception("periodic %s failed", what)

    def _maintain() -> None:
        maintain(state.engine, state.factory, cfg)

    @contextlib.asynccontextmanager
    async def lifespan(_: FastAPI) -> AsyncIterator[None]:
        try:  # partitions ahead before the first report; a failure here must not stop serving
            await run_in_threadpool(_maintain)
        except Exception:
            log.exception("maintenance at start failed")
        # what start-up made (modules, profiles, the ladder, tables) lives as long as the worker: out
        # of the collector's reach, a full collection walks only what requests made. It had walked
        # everything: a dashboard call that met one took 90-150 ms instead of 35 (p95 at 1 M
        # reports 89 -> 38 ms in process)
        gc.collect()
        gc.freeze()
        tasks = []
        if cfg.recompute_interval_s > 0:
            tasks.append(asyncio.create_task(_every(cfg.recompute_interval_s, lambda: run_recompute(
                state.factory, cfg, state.ladder, state.cache), "recompute")))
        if cfg.maintenance_interval_s > 0:
            tasks.append(asyncio.create_task(_every(cfg.maintenance_interval_s, _maintain, "maintenance")))
        yield
        for t in tasks:
            t.cancel()
        state.engine.dispose()

    app = FastAPI(
        title="fidelity quality service",
        version="1",
        description="Per-GPU quality settings at game start; FPS and battery analytics in; "
        "a policy that learns better settings; the analytics dashboard.",
        lifespan=lifespan,
        docs_url=None,  # mount_offline_docs: the same pages, their assets served from here
        redoc_url=None,
    )
    app.state.service = state
    if cfg.cors_origins:
        app.add_middleware(CORSMiddleware, allow_origins=cfg.cors_origins, allow_methods=["*"],
                           allow_headers=["*"])
    app.add_middleware(BodyLimit, limit=cfg.max_body_bytes)  # type: ignore[arg-type]
    app.add_middleware(RelativeRedirects)  # type: ignore[arg-type]

    @app.exception_handler(RequestValidationError)
    async def _invalid(_: Request, exc: RequestValidationError) -> JSONResponse:
        # the offending input is not echoed back: it may be huge, or NaN (not JSON)
        detail = [{"loc": list(e.get("loc", ())), "msg": str(e.get("msg", "")),
                   "type": str(e.get("type", ""))} for e in exc.errors()]
        return JSONResponse({"detail": detail}, status_code=422)

    async def _busy(_: Request, exc: Exception) -> JSONResponse:
        # a lock not had in time (SQLite's busy write lock during a rebuild, a PostgreSQL lock
        # timeout or deadlock): nothing was written; the client tries again
        if store.lock_failure(exc):
            log.warning("database busy: %s", str(getattr(exc, "orig", exc))[:200])
            return JSONResponse({"detail": "the database is busy (another writer holds a lock): "
                                           "nothing was stored; try again"}, status_code=503,
                                headers={"Retry-After": str(max(1, math.ceil(cfg.db_lock_timeout_s / 10)))})
        log.exception("database error", exc_info=exc)
        return JSONResponse({"detail": "internal server error"}, status_code=500)

    # SQLAlchemy's errors, and the drivers' own where the store speaks to the driver (store.batch)
    for cls in (OperationalError, psycopg.OperationalError, sqlite3.OperationalError):
        app.add_exception_handler(cls, _busy)

    @app.exception_handler(Exception)
    async def _internal(_: Request, exc: Exception) -> JSONResponse:
        log.exception("unhandled error", exc_info=exc)
        return JSONResponse({"detail": "internal server error"}, status_code=500)

    for r in (settings.router, analytics.router, admin.router, rollouts.router, dashboard.router,
              health.router):
        app.include_router(r)
    app.include_router(pages.router(cfg, state.reader or state.factory))  # the dashboard's pages (web/)
    document_body_limit(app)
    mount_offline_docs(app)
    return app
