"""`GET /v1/dashboard`: the analytics as JSON, for a read token (or the admin token)."""

from __future__ import annotations

from datetime import datetime
from typing import Annotated

from fastapi import APIRouter, Depends, Query

from service import dashboard
from service.deps import DbSession, require_reader
from service.schemas import APP_VERSION_PATTERN, DashboardOut

router = APIRouter(tags=["dashboard"], dependencies=[Depends(require_reader)])


@router.get("/v1/dashboard", response_model=DashboardOut)
def get_dashboard(
    s: DbSession,
    since: Annotated[datetime | None, Query(description="from the UTC day of this instant (any offset; "
                                            "no offset = UTC)", examples=["2025-01-01T00:00:00Z"])] = None,
    days: Annotated[int | None, Query(ge=1, le=3660, description="the last N UTC days, today included",
                                      examples=[14])] = None,
    app_version: Annotated[str | None, Query(max_length=64, pattern=APP_VERSION_PATTERN,
                                             description="one release only", examples=["1.4.2"])] = None,
    profile: Annotated[str | None, Query(max_length=64, description="one GPU profile only",
                                         examples=["adreno-530"])] = None,
) -> DashboardOut:
    return dashboard.build(s, dashboard.Query.make(since, days, app_version, profile))
