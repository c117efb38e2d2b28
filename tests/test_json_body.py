"""The ingest route's body parser (`service.json_body`): a body that opens with "sessions" is
validated as a batch at once, anything else (and any batch that fails) the whole way: the same
payload and the same errors either way. In process, on the route class alone; the real server's
ingest tests post through it too."""

from __future__ import annotations

import json
from typing import Annotated, Any

from fastapi import APIRouter, Body, FastAPI
from fastapi.testclient import TestClient

from service.json_body import parsed_body_route
from service.schemas import IngestBody, SessionBatchIn

from .servers import session_report


def _client(fast: bool) -> TestClient:
    by_first_key = {"sessions": SessionBatchIn} if fast else None
    router = APIRouter(route_class=parsed_body_route(IngestBody, by_first_key))

    @router.post("/in")
    async def take(payload: Annotated[IngestBody, Body()]) -> dict[str, Any]:
        return {"kind": type(payload).__name__, "dump": payload.model_dump(mode="json")}

    app = FastAPI()
    app.include_router(router)
    return TestClient(app)


def _post(client: TestClient, body: str) -> tuple[int, Any]:
    r = client.post("/in", content=body, headers={"content-type": "application/json"})
    return r.status_code, r.json()


BATCH = {"sessions": [session_report("a"), session_report("b", install_id="other")]}
BODIES = {
    "a batch": json.dumps(BATCH),
    "a batch, spaced": "  {\n  \"sessions\" :" + json.dumps(BATCH["sessions"]) + "}",
    "one report": json.dumps(session_report("c")),
    "a batch with a bad field": json.dumps({"sessions": [session_report("d", avg_fps="fast")]}),
    "a batch with an extra key": json.dumps({**BATCH, "x": 1}),
    "a report that opens with sessions": json.dumps({"sessions": 3, **session_report("e")}),
    "not json": '{"sessions": [',
}


class _Direct(SessionBatchIn):
    """A batch as the fast path validates it, told apart by its type (the whole way gives the
    union's member, SessionBatchIn)."""


def test_a_batch_takes_the_fast_path_and_anything_else_the_whole_way() -> None:
    """Equal answers alone would pass with a fast path that never ran (a first-key pattern that
    matches nothing): the payload's type says which way it went."""
    router = APIRouter(route_class=parsed_body_route(IngestBody, {"sessions": _Direct}))

    @router.post("/in")
    async def take(payload: Annotated[IngestBody, Body()]) -> dict[str, Any]:
        return {"kind": type(payload).__name__}

    app = FastAPI()
    app.include_router(router)
    client = TestClient(app)
    ways = {name: _post(client, BODIES[name])[1].get("kind") for name in
            ("a batch", "a batch, spaced", "one report", "a batch with an extra key")}
    assert ways == {"a batch": "_Direct", "a batch, spaced": "_Direct", "one report": "SessionReportIn",
                    "a batch with an extra key": None}  # refused (422) the whole way


def test_the_fast_path_gives_what_the_whole_way_gives() -> None:
    fast, whole = _client(True), _client(False)
    for name, body in BODIES.items():
        assert _post(fast, body) == _post(whole, body), name
    status, out = _post(fast, BODIES["a batch"])
    assert status == 200 and out["kind"] == "SessionBatchIn" and len(out["dump"]["sessions"]) == 2
    status, out = _post(fast, BODIES["a batch with a bad field"])
    assert status == 422 and out["detail"][0]["loc"][:4] == ["body", "batch", "sessions", 0]
