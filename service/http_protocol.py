"""uvicorn's httptools protocol with the guards it lacks against slow and many clients:

- a limit on the size of the request line and headers (431 Request Header Fields Too Large beyond
  `max_header_bytes`, about 16 KiB as nginx and Node answer);
- a header read timeout (`header_timeout_s`: a client that has not sent a complete request head
  by then is answered 408 and disconnected; uvicorn's keep-alive timeout covers only idle
  connections, so one byte every few seconds would hold a connection forever);
- a body read timeout (`body_timeout_s`: the whole body within it after the head, else 408 and
  disconnected: a body sent a byte every 2 s held its connection, and its descriptor, for as long
  as it liked);
- a bound on open connections per worker process (`max_connections`, by default the descriptor
  limit less a reserve for the database and logs): at the bound, a new connection displaces the
  oldest one still sending its request (head or body), which is answered 503 and closed; when
  every connection is past that (its request being served), the new one is refused with 503. So
  1,100 slow clients against 1,024 descriptors never exhaust them (accept() failed and nobody,
  /healthz included, could connect), and a client that sends its request at once is served.

`fidelity serve` passes it to uvicorn by import path (each worker process imports it); the limits
come from the environment (FIDELITY_MAX_HEADER_BYTES, FIDELITY_HEADER_TIMEOUT_S,
FIDELITY_BODY_TIMEOUT_S, FIDELITY_MAX_CONNECTIONS).
"""

from __future__ import annotations

import asyncio
import resource
from collections import OrderedDict
from typing import Any, ClassVar

from uvicorn.protocols.http.httptools_impl import HttpToolsProtocol

from service.config import get_settings

IMPORT_PATH = "service.http_protocol:GuardedHttpToolsProtocol"
FD_RESERVE = 100  # descriptors kept for the database pool, log files, the listening socket, epoll


def connection_bound(configured: int) -> int:
    """`configured`, or (0) the process's descriptor limit less `FD_RESERVE` (at least 16)."""
    if configured > 0:
        return configured
    soft, _ = resource.getrlimit(resource.RLIMIT_NOFILE)
    if soft == resource.RLIM_INFINITY:
        return 65536
    return max(16, soft - FD_RESERVE)


def _plain(status: bytes, msg: bytes) -> bytes:
    return (b"HTTP/1.1 " + status + b"\r\ncontent-type: text/plain; charset=utf-8\r\ncontent-length: "
            + str(len(msg)).encode() + b"\r\nconnection: close\r\n\r\n" + msg)


class GuardedHttpToolsProtocol(HttpToolsProtocol):
    # every open connection of this process, and those still sending a request, oldest first
    _open: ClassVar[set[GuardedHttpToolsProtocol]] = set()
    _sending: ClassVar[OrderedDict[GuardedHttpToolsProtocol, None]] = OrderedDict()
    _bound: ClassVar[int | None] = None

    def __init__(self, *args: Any, **kwargs: Any) -> None:
        super().__init__(*args, **kwargs)
        cfg = get_settings()
        self.max_header_bytes = cfg.max_header_bytes
        self.header_timeout_s = cfg.header_timeout_s
        self.body_timeout_s = cfg.body_timeout_s
        if GuardedHttpToolsProtocol._bound is None:
            GuardedHttpToolsProtocol._bound = connection_bound(cfg.max_connections)
        self._head_bytes = 0
        self._head_timer: asyncio.TimerHandle | None = None
        self._body_timer: asyncio.TimerHandle | None = None
        self._refused = False

    # -- the header read timeout -------------------------------------------------------------
    def _arm(self) -> None:
        if self._head_timer is None and self.header_timeout_s > 0:
            self._head_timer = self.loop.call_later(self.header_timeout_s, self._head_timeout)

    def _disarm(self) -> None:
        if self._head_timer is not None:
            self._head_timer.cancel()
            self._head_timer = None

    def _head_timeout(self) -> None:
        self._head_timer = None
        if not self.transport.is_closing():
            self._refuse(b"408 Request Timeout", b"request headers not received in time")

    def _refuse(self, status: bytes, msg: bytes) -> None:
        self._refused = True
        self.transport.write(_plain(status, msg))
        self.transport.close()

    # -- the body read timeout ----------------------------------------------------------------
    def _body_timeout(self) -> None:
        self._body_timer = None
        if self.transport.is_closing():
            return
        if self.cycle is not None and self.cycle.response_started:
            self._refused = True
            self.transport.close()  # an answer is on its way: nothing more can be said
        else:
            self._refuse(b"408 Request Timeout", b"request body not received in time")

    def _body_disarm(self) -> None:
        if self._body_timer is not None:
            self._body_timer.cancel()
            self._body_timer = None

    # -- the bound on open connections -------------------------------------------------------
    def _shed(self) -> None:
        """Over the bound: the oldest connection still sending its request makes room (503), or,
        when none does, this one is refused."""
        cls = GuardedHttpToolsProtocol
        victim = next((p for p in cls._sending if p is not self), None)
        if victim is None:
            self._refuse(b"503 Service Unavailable", b"too many connections")
            return
        cls._sending.pop(victim, None)
        victim._disarm()
        victim._body_disarm()
        victim._refuse(b"503 Service Unavailable", b"too many connections: the slowest request made room")

    def connection_made(self, transport: asyncio.Transport) -> None:  # type: ignore[override]
        super().connection_made(transport)
        cls = GuardedHttpToolsProtocol
        cls._open.add(self)
        cls._sending[self] = None
        if len(cls._open) > (cls._bound or 0):
            self._shed()
        if not self._refused:
            self._arm()  # a connection that sends nothing at all is timed too

    def connection_lost(self, exc: Exception | None) -> None:
        self._disarm()
        self._body_disarm()
        GuardedHttpToolsProtocol._open.discard(self)
        GuardedHttpToolsProtocol._sending.pop(self, None)
        super().connection_lost(exc)

    def data_received(self, data: bytes) -> None:
        if self._refused:
            return
        super().data_received(data)

    # -- parser callbacks --------------------------------------------------------------------
    def on_message_begin(self) -> None:
        super().on_message_begin()
        self._head_bytes = 0
        GuardedHttpToolsProtocol._sending[self] = None
        self._arm()

    def _count(self, n: int) -> None:
        self._head_bytes += n
        if self._head_bytes > self.max_header_bytes and not self._refused:
            self._disarm()
            self._refuse(b"431 Request Header Fields Too Large",
                         f"request line and headers over {self.max_header_bytes} bytes".encode())
            raise _HeadTooLarge  # stops the parser; data_received's error path sees _refused

    def on_url(self, url: bytes) -> None:
        self._count(len(url))
        super().on_url(url)

    def on_header(self, name: bytes, value: bytes) -> None:
        self._count(len(name) + len(value) + 4)
        super().on_header(name, value)

    def on_headers_complete(self) -> None:
        self._disarm()
        if self.body_timeout_s > 0 and self._body_timer is None:
            self._body_timer = self.loop.call_later(self.body_timeout_s, self._body_timeout)
        super().on_headers_complete()

    def on_message_complete(self) -> None:
        self._body_disarm()
        GuardedHttpToolsProtocol._sending.pop(self, None)  # served now, not displaced
        super().on_message_complete()

    def send_400_response(self, msg: str) -> None:
        if self._refused:  # the parser error was ours (431): already answered
            return
        super().send_400_response(msg)


class _HeadTooLarge(Exception):
    pass
