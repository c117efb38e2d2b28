"""`POST /v1/analytics/sessions`: session reports in. Untrusted: the key ships with the game."""

from __future__ import annotations

import math
from collections import Counter
from datetime import UTC, datetime, timedelta
from typing import Annotated

from fastapi import APIRouter, Body, Depends, HTTPException
from fastapi.responses import JSONResponse

from service import rollups, store
from service.deps import ServiceState, State, require_api_key
from service.ingest import Implausible, check
from service.rollouts import lifecycle
from service.schemas import IngestOut, SessionBatchIn, SessionReportIn

router = APIRouter(tags=["analytics"])


def _partition_ready(state: ServiceState, now: datetime) -> None:
    """Today's partition exists (made ahead by maintenance; checked once a day per worker)."""
    today = now.date()
    if today not in state.partition_days:
        store.ensure_today(state.engine, today, state.cfg.partitions_ahead_days)
        state.partition_days.update(today + timedelta(days=i) for i in range(state.cfg.partitions_ahead_days))


@router.post("/v1/analytics/sessions", response_model=IngestOut)
def ingest(state: State, key: Annotated[str, Depends(require_api_key)],
           payload: Annotated[SessionReportIn | SessionBatchIn, Body()]) -> IngestOut | JSONResponse:
    cfg = state.cfg
    reports = payload.sessions if isinstance(payload, SessionBatchIn) else [payload]
    if len(reports) > cfg.max_batch:
        raise HTTPException(413, f"at most {cfg.max_batch} sessions per request")
    wait = state.limiter.take(key, Counter(r.install_id for r in reports))
    if wait is not None:
        if math.isinf(wait):
            wait = cfg.rate_install_burst * 3600.0 / max(cfg.rate_install_per_h, 1e-9)
            msg = (f"more reports for one install than it may post at once "
                   f"({cfg.rate_install_burst:g}): send them in smaller batches")
        else:
            msg = "rate limit: too many reports from this install or under this key"
        raise HTTPException(429, msg, headers={"Retry-After": str(max(1, math.ceil(wait)))})
    now = datetime.now(UTC)
    if state.cache.stale():
        state.cache.refresh()
    try:
        rows = check(reports, state.resolve_gpu, state.display_hz, state.cache.served, state.ladder,
                     cfg, now)
    except Implausible as exc:
        return JSONResponse({"detail": f"{len(exc.refusals)} of {len(reports)} reports are implausible; "
                                       "nothing was stored",
                             "refusals": [{"session_id": r.session_id, "reason": r.reason}
                                          for r in exc.refusals]}, status_code=422)
    _partition_ready(state, now)
    try:
        with state.factory() as s, s.begin():  # committed before the 2xx goes out
            stored, dups = store.insert(s, rows)
            if cfg.rollups_at_ingest:
                rollups.record(s, stored, state.ladder, cfg)
            lifecycle.record_sessions(s, stored, state.ladder, cfg)  # evidence of running rollouts
    except store.Conflict as exc:
        return JSONResponse({"detail": "a different report is already stored under these session ids "
                                       "of this install; nothing was stored",
                             "conflicts": exc.session_ids}, status_code=409)
    return IngestOut(accepted=len(stored), duplicates=dups)
