"""`GET /v1/dashboard`: the analytics as JSON, for a read token (or the admin token)."""

from __future__ import annotations

from datetime import datetime
from typing import Annotated

from fastapi import APIRouter, Depends, Query, Response

from service import dashboard
from service.api_docs import DASHBOARD_EXAMPLE, errors, ok
from service.deps import DbSession, require_reader
from service.schemas import APP_VERSION_PATTERN, DashboardOut

router = APIRouter(tags=["dashboard"], dependencies=[Depends(require_reader)])


@router.get("/v1/dashboard", response_model=DashboardOut, summary="The analytics",
            description="Totals, per GPU (settings, evidence, per tier, per day, history), per tier and "
            "per day, from the daily rollups (UTC days). Example request: "
            "`GET /v1/dashboard?days=14&app_version=1.4.2` with `Authorization: Bearer <token>`.",
            responses={**ok(DASHBOARD_EXAMPLE), **errors(401, 403, 422)})
def get_dashboard(
    s: DbSession,
    since: Annotated[datetime | None, Query(
        description="from the UTC day of this instant (any offset; no offset = UTC)",
        openapi_examples={"an instant": {"value": "2025-01-01T00:00:00Z"}})] = None,
    days: Annotated[int | None, Query(ge=1, le=3660, description="the last N UTC days, today included",
                                      openapi_examples={"two weeks": {"value": 14}})] = None,
    app_version: Annotated[str | None, Query(max_length=64, pattern=APP_VERSION_PATTERN,
                                             description="one release only",
                                             openapi_examples={"a release": {"value": "1.4.2"}})] = None,
    profile: Annotated[str | None, Query(max_length=64, description="one GPU profile only",
                                         openapi_examples={"a GPU": {"value": "adreno-530"}})] = None,
) -> Response:
    # serialised here: returned as a model, FastAPI would validate the whole answer again
    # against the response model (a third of the endpoint's time on 100 GPUs x 30 days)
    out = dashboard.build(s, dashboard.Query.make(since, days, app_version, profile))
    return Response(out.model_dump_json(), media_type="application/json")
