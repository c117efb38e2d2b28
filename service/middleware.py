"""ASGI middleware of the service: the request-body limit (413), whether announced or streamed;
redirects that never repeat the request's Host header."""

from __future__ import annotations

import json

from fastapi import HTTPException
from starlette.types import ASGIApp, Message, Receive, Scope, Send


class BodyLimit:
    """Refuse request bodies over `limit` bytes with 413, whether announced or streamed."""

    def __init__(self, app: ASGIApp, limit: int) -> None:
        self.app = app
        self.limit = limit

    async def __call__(self, scope: Scope, receive: Receive, send: Send) -> None:
        if scope["type"] != "http":
            await self.app(scope, receive, send)
            return
        for name, value in scope.get("headers", []):
            if name == b"content-length" and value.isdigit() and int(value) > self.limit:
                await _too_large(send, self.limit)
                return
        seen = 0

        async def limited() -> Message:
            nonlocal seen
            msg = await receive()
            if msg["type"] == "http.request":
                seen += len(msg.get("body", b""))
                if seen > self.limit:
                    raise _BodyTooLarge(self.limit)
            return msg

        try:
            await self.app(scope, limited, send)
        except _BodyTooLarge:
            await _too_large(send, self.limit)


class _BodyTooLarge(HTTPException):
    """Raised from the body stream itself: FastAPI lets an HTTPException out of its body parsing
    as it is (any other error there became a 400 "error parsing the body"), so a streamed body
    over the limit is a 413 like an announced one."""

    def __init__(self, limit: int) -> None:
        super().__init__(413, f"request body over {limit} bytes")


async def _too_large(send: Send, limit: int) -> None:
    body = json.dumps({"detail": f"request body over {limit} bytes"}).encode()
    await send({"type": "http.response.start", "status": 413,
                "headers": [(b"content-type", b"application/json"),
                            (b"content-length", str(len(body)).encode())]})
    await send({"type": "http.response.body", "body": body})


class RelativeRedirects:
    """A redirect's Location without the request's Host: the trailing-slash redirect (Starlette's)
    wrote `Location: http://<whatever the Host header said>/path/`, so a forged Host was reflected
    (cache poisoning, links to another site). Only a location on the request's own host is made
    relative; the service redirects nowhere else."""

    def __init__(self, app: ASGIApp) -> None:
        self.app = app

    async def __call__(self, scope: Scope, receive: Receive, send: Send) -> None:
        if scope["type"] != "http":
            await self.app(scope, receive, send)
            return
        host = next((v for k, v in scope.get("headers", []) if k == b"host"), None)

        async def rewrite(msg: Message) -> None:
            if msg["type"] == "http.response.start" and 300 <= msg["status"] < 400:
                headers = []
                for k, v in msg.get("headers", []):
                    if k.lower() == b"location":
                        v = _relative(v, host)
                    headers.append((k, v))
                msg = {**msg, "headers": headers}
            await send(msg)

        await self.app(scope, receive, rewrite)


def _relative(location: bytes, host: bytes | None) -> bytes:
    for scheme in (b"http://", b"https://"):
        if location.startswith(scheme):
            rest = location[len(scheme):]
            netloc, _, path = rest.partition(b"/")
            if host is None or netloc == host or netloc.split(b":")[0] == host.split(b":")[0]:
                return b"/" + path
    return location
