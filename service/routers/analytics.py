"""`POST /v1/analytics/sessions`: session reports in (untrusted: the key ships with the game)."""

from __future__ import annotations

from typing import Annotated

from fastapi import APIRouter, Body, Depends, HTTPException

from service import store
from service.deps import State, require_api_key
from service.schemas import IngestOut, SessionBatchIn, SessionReportIn

router = APIRouter(tags=["analytics"])


@router.post("/v1/analytics/sessions", response_model=IngestOut)
def ingest(state: State, key: Annotated[str, Depends(require_api_key)],
           payload: Annotated[SessionReportIn | SessionBatchIn, Body()]) -> IngestOut:
    reports = payload.sessions if isinstance(payload, SessionBatchIn) else [payload]
    if len(reports) > state.cfg.max_batch:
        raise HTTPException(413, f"at most {state.cfg.max_batch} sessions per request")
    names = state.ladder.names
    for r in reports:
        if r.tier not in names:
            raise HTTPException(422, f"session {r.session_id}: unknown tier {r.tier!r}")
        if r.final_tier is not None and r.final_tier not in names:
            raise HTTPException(422, f"session {r.session_id}: unknown final_tier")
    with state.factory() as s, s.begin():  # committed before the 2xx goes out
        accepted, dups = store.ingest(s, [(r, state.resolve_gpu(r.gpu, r.device_model)[0])
                                          for r in reports])
    return IngestOut(accepted=accepted, duplicates=dups)
