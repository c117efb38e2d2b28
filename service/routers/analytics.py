"""`POST /v1/analytics/sessions`: session reports in. Untrusted: the key ships with the game.

Where a batch's time went (PostgreSQL, 100 reports, CPU per batch measured in process by phase, and
a cProfile of the endpoint's thread; bench/service_load.py at 3,600-4,700 reports/s): the raw
INSERT run as an executemany, 3.2 ms (a statement per row on the server, a parameter set per row
in the driver); the plausibility check 3.5 ms, most of it resolving each report's GPU twice (a Path
of the profiles' folder per call) and the histograms' per-bucket generators; the rollups 1.8 ms;
parsing the body ~2 ms (a third of it the Histogram validator's generators); and ten round trips to
the server, each of which a busy worker pays for with a wait for the GIL besides the server's own
work. Now: the keys and rows in one statement (`store.insert`), sent in one pipeline with BEGIN, the
lock bound and the rollout check; the daily and votes upserts in another; the check's hot paths by
C-level passes; five round trips in all (the pool's ping, the two pipelines, the install sums'
RETURNING, COMMIT).

Then (bench/ingest_cpu.py: CPU per batch of 100 in process, the least of 5 rounds; d2c752a ->
this, two runs each, alternating, load 3.4-5.3 on 2 cores): the whole request through the ASGI app
6.60/6.31 -> 5.86/5.80 ms; parsing 1.16 -> 0.95 ms (`service.json_body`: pydantic from the bytes in
one pass); FastAPI's thread-pool hand-offs four -> one (this endpoint async, its work in the pool
once; `get_state` and `require_api_key` async); the insert 0.91/0.87 -> 0.73/0.74 ms (the JSON
columns dumped once per column, the nullable columns' arrays by C-level passes); `content_hash`
0.46 -> 0.40 ms (the serializer's bytes); no pool ping (`service.db`: a connection is checked by
its socket at checkout, pinged only when the server may have closed it or after 10 s idle): four
round trips. What is left, per batch: the plausibility check 1.15 ms and its rows' hashes 0.40,
the insert 0.74, the install sums' upsert 0.37 (0.52 before its rows went as columns), the
rollups' accumulation 0.39, parsing 0.95, the rest of the endpoint (session, commit, limits)
about 0.7; the cyclic GC about 0.1. Under bench/service_load.py (its /proc counters, alternating
runs of d2c752a and fdca817): at load 6.0-6.5 the server 8.2/8.0/8.8 -> 7.1/7.5/7.3 ms per batch;
at load 1.7-2.9 7.9/8.0/7.8/7.8/7.2/7.5/7.5 -> 8.3/7.7/7.4/7.2/7.2/7.2/7.0 ms (both at
15,400-17,100 reports/s there); PostgreSQL's backends 3.0-3.6 ms for both (its ping was cheap
for the server, a round trip for the worker), the client 1.2 ms: about 11.7 ms in all, a
ceiling of about 17,000 reports/s on 2 otherwise idle cores.

Then the bench itself: its eight keep-alive connections, held for the whole run, stayed with the
worker that accepted them, and a run that found 8 of 8 on one worker measured that worker alone
on one core (10-11k reports/s against 15-16k for a 4/4 split of the same server); it now reconnects
per batch, as a game posting its session's report does, and prints each process's share of the
server's CPU. With the split even: at most `ingest_concurrency` (2) batches per worker at once,
instead of anyio's default of 40 threads: more only switched between threads for the GIL and
queued on the rows every batch adds to (four alternating runs each, load 1.2-2.1 on 2 cores, this
code with 2 against 40: 18,474/18,195/18,775/17,973 reports/s against 15,967/16,101/15,852/14,121;
server CPU 6.7-7.1 ms per batch against 7.4-8.5, PostgreSQL 2.9-3.0 against 3.3-3.7); the COMMIT
in the round trip of the last upserts (`store.commit_in_pipeline`): three round trips, and the
rows every batch adds to locked only while the server writes them; the fixed histogram layout
validated by one comparison (parse 0.94 -> 0.83 ms per batch).

A report as a game sends it carries thermal samples (30 for a reading every 30 s, client/fleet.py's;
up to 180 in 15 minutes): at 180 a batch cost 61 ms of CPU here against 5.5 ms with one sample,
a model object per sample parsed, dumped back to a dict and quoted into an array literal. Now a
typed dict (`schemas.ThermalSample`), stored as parsed, and the column sent as one JSON text
(`store.reports`): 24 ms at 180 samples. bench/service_load.py --ingest-thermal 30, the old server
against this one alternating (load 1.8-2.4): 7,223/7,097 -> 11,132/11,027 reports/s; one sample
(the default, load 0.7-1.6): 15,687/14,225/16,904 -> 18,184/18,012/16,559."""

from __future__ import annotations

import math
from collections import Counter
from datetime import UTC, datetime, timedelta
from typing import Annotated

import anyio
import anyio.to_thread
from fastapi import APIRouter, Body, Depends, HTTPException
from fastapi.responses import JSONResponse

from service import rollups, store
from service.api_docs import BUSY, INGEST_BODY_EXAMPLES, errors, ok
from service.deps import ServiceState, State, require_api_key
from service.ingest import Implausible, check
from service.json_body import parsed_body_route
from service.rollouts import lifecycle
from service.schemas import IngestBody, IngestOut, SessionBatchIn, SessionReportIn
from service.store import rollouts as rstore
from service.tables import ALL_RELEASES

# the body parsed and validated from its bytes in one pass (service.json_body); a body that opens
# with "sessions" is a batch (what schemas._ingest_shape says), validated as one at once
router = APIRouter(tags=["analytics"], route_class=parsed_body_route(IngestBody, {"sessions": SessionBatchIn}))


def _partition_ready(state: ServiceState, now: datetime) -> None:
    """Today's partition exists (made ahead by maintenance; checked once a day per worker)."""
    today = now.date()
    if today in state.partition_days:
        return
    for attempt in (1, 2):  # two workers making the same partition at once: the loser looks again
        try:
            store.ensure_today(state.engine, today, state.cfg.partitions_ahead_days)
            break
        except Exception:
            if attempt == 2:
                raise
    state.partition_days.update(today + timedelta(days=i) for i in range(state.cfg.partitions_ahead_days))


def _limited(wait: float | None) -> None:
    if wait is not None:
        raise HTTPException(429, "rate limit: too many reports from this install",
                            headers={"Retry-After": str(max(1, math.ceil(min(wait, 86400.0))))})


@router.post("/v1/analytics/sessions", response_model=IngestOut, summary="Post session reports",
             description="One report or a batch, stored whole or not at all, committed before the 2xx. "
             "Idempotent per install and session id: a retry answers its ids as duplicates; another "
             "report under a used id is a 409. Every report is checked for plausibility against what "
             "the server served (422 with the reason per report; one that started before the raw "
             "retention too), and installs and keys are rate limited (429; a batch larger than a whole "
             "bucket: 413). A release no admin registered counts toward every release's settings ('*'). "
             "Example request: `POST /v1/analytics/sessions` with `X-Api-Key` and one of the bodies below.",
             responses={**ok({"accepted": 1, "duplicates": []}), **errors(401, 403, 409, 413, 422, 429),
                        **BUSY})
async def ingest(state: State, key: Annotated[str, Depends(require_api_key)],
                 payload: Annotated[IngestBody, Body(openapi_examples=INGEST_BODY_EXAMPLES)],
                 ) -> IngestOut | JSONResponse:
    # async, the work in the thread pool once: a sync endpoint is one hand-off to a thread and
    # back, and FastAPI validates its answer in another; at most cfg.ingest_concurrency at once
    if state.ingest_slots is None:
        state.ingest_slots = anyio.CapacityLimiter(state.cfg.ingest_concurrency)
    return await anyio.to_thread.run_sync(ingest_batch, state, key, payload, limiter=state.ingest_slots)


def ingest_batch(state: ServiceState, key: str, payload: SessionReportIn | SessionBatchIn,
                 ) -> IngestOut | JSONResponse:
    """The endpoint's work (blocking: the database)."""
    cfg = state.cfg
    reports = payload.sessions if isinstance(payload, SessionBatchIn) else [payload]
    if len(reports) > cfg.max_batch:
        raise HTTPException(413, f"at most {cfg.max_batch} sessions per request")
    per_install = Counter(r.install_id for r in reports)
    wait = state.limiter.take(key, per_install)
    if wait is not None:
        if math.isinf(wait):  # waiting never helps: no Retry-After, a 413 that says what to do
            raise HTTPException(413, f"more reports for one install than it may post at once "
                                     f"({cfg.rate_install_burst:g}), or under one key "
                                     f"({cfg.rate_key_burst:g}): send them in smaller batches")
        raise HTTPException(429, "rate limit: too many reports from this install or under this key",
                            headers={"Retry-After": str(max(1, math.ceil(wait)))})
    now = datetime.now(UTC)
    state.cache.ensure()  # stale: reloaded in the background, this batch checked against the snapshot
    # what the batch's settings versions served: one indexed query for those not cached
    # (under the GPU's row and, for a phone whose SoC may have its own, the SoC's row)
    keys = set()
    for r in reports:
        if r.settings_version:
            gpu_id, kind = state.resolve_gpu(r.gpu, r.device_model)
            keys.add((gpu_id, r.settings_version))
            if (soc := state.soc_row(gpu_id, kind, r.device_model)) is not None:
                keys.add((soc[0], r.settings_version))
    state.cache.prefetch(keys)
    try:
        rows = check(reports, state.resolve_gpu, state.display_hz, state.cache.served, state.ladder,
                     cfg, now, state.cache.peek, state.report_gpu, state.soc_row)
    except Implausible as exc:
        return JSONResponse({"detail": f"{len(exc.refusals)} of {len(reports)} reports are implausible; "
                                       "nothing was stored",
                             "refusals": [{"session_id": r.session_id, "reason": r.reason}
                                          for r in exc.refusals]}, status_code=422)
    for row in rows:  # an unregistered release counts toward every release's settings
        if not state.cache.known_release(row["app_version"]):
            row["app_version"] = ALL_RELEASES
    _partition_ready(state, now)
    try:
        with state.factory() as s, s.begin():  # committed before the 2xx goes out
            # PostgreSQL: BEGIN, the lock bound, the installs' shared limit, whether a rollout runs
            # on the batch's GPUs and the insert in one round trip (the module docstring says why)
            with store.pipeline(s):
                store.bound_waits(s, cfg.db_lock_timeout_s)  # a lock not had in time: 503, Retry-After
                # PostgreSQL: the installs' limit across every process (service.fleet_limits)
                over = None if state.installs is None else state.installs.take_later(s, per_install)
                running = rstore.running_later(s, {r["profile_id"] for r in rows})
                stored, dups = store.insert(s, rows)
            if over is not None:
                _limited(over())  # over it: 429, the whole transaction (tokens, insert) rolled back
            lifecycle.record_sessions(s, stored, state.ladder, cfg, running)  # evidence of running rollouts
            # last: the rollups' rows every batch adds to (a GPU's day, its votes) stay locked
            # from their upsert to the commit, which goes in the same round trip (PostgreSQL)
            if cfg.rollups_at_ingest:
                rollups.record(s, stored, state.ladder, cfg, commit=True)
    except store.Conflict as exc:
        return JSONResponse({"detail": "a different report is already stored under these session ids "
                                       "of this install; nothing was stored",
                             "conflicts": exc.session_ids}, status_code=409)
    return IngestOut(accepted=len(stored), duplicates=dups)
