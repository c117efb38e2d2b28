"""Liveness and readiness probes (GET, and HEAD for load balancers that probe with it)."""

from __future__ import annotations

from fastapi import APIRouter
from fastapi.responses import JSONResponse
from starlette.concurrency import run_in_threadpool

from service import store
from service.api_docs import errors, ok
from service.deps import State
from service.schemas import HealthOut

router = APIRouter(tags=["health"])


_LIVE = dict(response_model=HealthOut, summary="Liveness", responses=ok({"status": "ok"}),
             description="The process answers. Example request: `GET /healthz` (or `HEAD`).")
_READY = dict(response_model=HealthOut, summary="Readiness",
              responses={**ok({"status": "ready"}), **errors(503)},
              description="The database answers a query. Example request: `GET /readyz` (or `HEAD`).")


@router.get("/healthz", operation_id="healthz", **_LIVE)  # type: ignore[arg-type]
@router.head("/healthz", operation_id="healthz_head", **_LIVE)  # type: ignore[arg-type]
async def healthz() -> dict[str, str]:
    return {"status": "ok"}


@router.get("/readyz", operation_id="readyz", **_READY)  # type: ignore[arg-type]
@router.head("/readyz", operation_id="readyz_head", **_READY)  # type: ignore[arg-type]
async def readyz(state: State) -> JSONResponse:
    if not await run_in_threadpool(store.ping, state.engine):
        return JSONResponse({"status": "database unreachable"}, status_code=503)
    return JSONResponse({"status": "ready"})
