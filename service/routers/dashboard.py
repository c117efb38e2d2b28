"""`GET /v1/dashboard`: the analytics as JSON, for a read token (or the admin token)."""

from __future__ import annotations

from datetime import datetime
from typing import Annotated

from fastapi import APIRouter, Depends, HTTPException, Query, Response

from service import dashboard
from service.api_docs import DASHBOARD_EXAMPLE, THROTTLED, errors, ok
from service.deps import DbSession, State, require_reader
from service.schemas import APP_VERSION_PATTERN, DashboardOut

router = APIRouter(tags=["dashboard"], dependencies=[Depends(require_reader)])


@router.get("/v1/dashboard", response_model=DashboardOut, summary="The analytics",
            description="Totals, per GPU (settings, evidence, per tier, per day, history), per tier and "
            f"per day, from the daily rollups (UTC days): the last {dashboard.DEFAULT_DAYS} days unless "
            f"`days` or `since` say otherwise (both: the later start), at most {dashboard.MAX_DAYS} (a longer "
            "window is a 422). `profile` names one GPU exactly, as on the admin paths (else a 404). "
            "Example request: "
            "`GET /v1/dashboard?days=14&app_version=1.4.2` with `Authorization: Bearer <token>`.",
            responses={**ok(DASHBOARD_EXAMPLE), **errors(401, 403, 404, 422), **THROTTLED})
def get_dashboard(
    s: DbSession,
    state: State,
    since: Annotated[datetime | None, Query(
        description=f"from the UTC day of this instant (any offset; no offset = UTC), at most "
        f"{dashboard.MAX_DAYS} days back",
        openapi_examples={"an instant": {"summary": "any instant of the last 90 days",
                                            "value": "2026-12-01T00:00:00Z"}})] = None,
    days: Annotated[int | None, Query(ge=1, le=dashboard.MAX_DAYS, description="the last N UTC days, "
                                      f"today included (default {dashboard.DEFAULT_DAYS})",
                                      openapi_examples={"two weeks": {"value": 14}})] = None,
    app_version: Annotated[str | None, Query(max_length=64, pattern=APP_VERSION_PATTERN,
                                             description="one release only",
                                             openapi_examples={"a release": {"value": "1.4.2"}})] = None,
    profile: Annotated[str | None, Query(max_length=512, description="one GPU only: a profile id, or a "
                                         "GL_RENDERER string that names exactly one profile",
                                         openapi_examples={"a GPU": {"value": "adreno-530"}})] = None,
) -> Response:
    # serialised here: returned as a model, FastAPI would validate the whole answer again
    # against the response model (a third of the endpoint's time on 100 GPUs x 30 days)
    try:
        pid = None if profile is None else state.exact_gpu(profile)[0]  # one GPU exactly, else 404
        q = dashboard.Query.make(since, days, app_version, pid)
    except dashboard.WindowTooLong as exc:
        raise HTTPException(422, str(exc)) from None
    out = dashboard.build(s, q, dashboard.predicted_tiers(state.ladder.workload))
    return Response(out.model_dump_json(), media_type="application/json")
