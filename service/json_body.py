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
import re
from collections.abc import Callable, Coroutine
from typing import Any

from fastapi import Request, Response
from fastapi.routing import APIRoute
from pydantic import TypeAdapter, ValidationError

# the first key of a JSON object, when it is plain (no escapes)
_FIRST_KEY = re.compile(rb'\s*\{\s*"([A-Za-z_][A-Za-z0-9_]{0,31})"\s*:')


def parsed_body_route(body_type: Any, by_first_key: dict[str, Any] | None = None) -> type[APIRoute]:
    """An APIRoute class for routes whose JSON body is `body_type` (the annotation the endpoint
    declares, without its `Body(...)`). `by_first_key`: a body whose first key is one of these is
    validated as that key's type alone, the member of `body_type` a discriminator on that key
    picks: a callable discriminator has pydantic build the whole body's Python objects first, to
    call it (a third of a batch's parse: 2.5 against 1.8 ms for 100 reports of 30 thermal
    samples). A body that fails there goes the whole way, for the whole way's errors."""
    adapter: TypeAdapter[Any] = TypeAdapter(body_type)
    direct = {k.encode(): TypeAdapter(t) for k, t in (by_first_key or {}).items()}

    def validate(body: bytes) -> Any:
        m = _FIRST_KEY.match(body) if direct else None
        fast = direct.get(m.group(1)) if m else None
        if fast is not None:
            try:
                return fast.validate_json(body)
            except ValidationError:
                pass
        return adapter.validate_json(body)

    class _ParsedRequest(Request):
        async def json(self) -> Any:
            if not hasattr(self, "_json"):
                body = await self.body()
                try:
                    self._json = validate(body)
                except ValidationError:  # FastAPI's own path, for its own errors
                    self._json = json.loads(body)
            return self._json

    class ParsedBodyRoute(APIRoute):
        parse = staticmethod(validate)  # the body's bytes to the payload, as a request does it

        def get_route_handler(self) -> Callable[[Request], Coroutine[Any, Any, Response]]:
            handler = super().get_route_handler()

            async def route(request: Request) -> Response:
                return await handler(_ParsedRequest(request.scope, request.receive))

            return route

    return ParsedBodyRoute
