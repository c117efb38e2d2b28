"""A route class whose JSON body pydantic parses and validates from its bytes in one pass.

FastAPI reads a body as `json.loads` (Python objects for every value) and then validates those
objects; for a batch of 100 reports that was 1.2 ms of CPU, half of it building the dicts and
lists only to be walked again. `TypeAdapter.validate_json` does both in Rust. The route's
signature stays as it was (the OpenAPI document is FastAPI's own); FastAPI still validates what
`Request.json()` gave it, which for a model instance is a pass-through. A body that fails here
is handed to FastAPI as `json.loads` reads it, so every error (invalid JSON, a field's 422) is
exactly the one FastAPI writes."""

from __future__ import annotations

import json
from collections.abc import Callable, Coroutine
from typing import Any

from fastapi import Request, Response
from fastapi.routing import APIRoute
from pydantic import TypeAdapter, ValidationError


def parsed_body_route(body_type: Any) -> type[APIRoute]:
    """An APIRoute class for routes whose JSON body is `body_type` (the annotation the endpoint
    declares, without its `Body(...)`)."""
    adapter: TypeAdapter[Any] = TypeAdapter(body_type)

    class _ParsedRequest(Request):
        async def json(self) -> Any:
            if not hasattr(self, "_json"):
                body = await self.body()
                try:
                    self._json = adapter.validate_json(body)
                except ValidationError:  # FastAPI's own path, for its own errors
                    self._json = json.loads(body)
            return self._json

    class ParsedBodyRoute(APIRoute):
        def get_route_handler(self) -> Callable[[Request], Coroutine[Any, Any, Response]]:
            handler = super().get_route_handler()

            async def route(request: Request) -> Response:
                return await handler(_ParsedRequest(request.scope, request.receive))

            return route

    return ParsedBodyRoute
