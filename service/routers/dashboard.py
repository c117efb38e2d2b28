"""`GET /v1/dashboard`: the analytics as JSON."""

from __future__ import annotations

from datetime import datetime
from typing import Annotated

from fastapi import APIRouter, Query

from service import dashboard
from service.deps import DbSession
from service.schemas import DashboardOut

router = APIRouter(tags=["dashboard"])


@router.get("/v1/dashboard", response_model=DashboardOut)
def get_dashboard(s: DbSession, since: Annotated[datetime | None, Query()] = None) -> DashboardOut:
    return dashboard.build(s, since)
