"""uvicorn's httptools protocol with two guards it lacks: a limit on the size of the request line
and headers (431 Request Header Fields Too Large beyond `max_header_bytes`, about 16 KiB as
nginx and Node answer), and a header read timeout (`header_timeout_s`: a client that has not sent
a complete request head by then is answered 408 and disconnected; uvicorn's keep-alive timeout
covers only idle connections, so one byte every few seconds would hold a connection forever).

`fidelity serve` passes it to uvicorn by import path (each worker process imports it); the limits
come from the environment (FIDELITY_MAX_HEADER_BYTES, FIDELITY_HEADER_TIMEOUT_S).
"""

from __future__ import annotations

import asyncio
from typing import Any

from uvicorn.protocols.http.httptools_impl import HttpToolsProtocol

from service.config import get_settings

IMPORT_PATH = "service.http_protocol:GuardedHttpToolsProtocol"


def _plain(status: bytes, msg: bytes) -> bytes:
    return (b"HTTP/1.1 " + status + b"\r\ncontent-type: text/plain; charset=utf-8\r\ncontent-length: "
            + str(len(msg)).encode() + b"\r\nconnection: close\r\n\r\n" + msg)


class GuardedHttpToolsProtocol(HttpToolsProtocol):
    def __init__(self, *args: Any, **kwargs: Any) -> None:
        super().__init__(*args, **kwargs)
        cfg = get_settings()
        self.max_header_bytes = cfg.max_header_bytes
        self.header_timeout_s = cfg.header_timeout_s
        self._head_bytes = 0
        self._head_timer: asyncio.TimerHandle | None = None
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

    def connection_made(self, transport: asyncio.Transport) -> None:  # type: ignore[override]
        super().connection_made(transport)
        self._arm()  # a connection that sends nothing at all is timed too

    def connection_lost(self, exc: Exception | None) -> None:
        self._disarm()
        super().connection_lost(exc)

    def data_received(self, data: bytes) -> None:
        if self._refused:
            return
        super().data_received(data)

    # -- parser callbacks --------------------------------------------------------------------
    def on_message_begin(self) -> None:
        super().on_message_begin()
        self._head_bytes = 0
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
        super().on_headers_complete()

    def send_400_response(self, msg: str) -> None:
        if self._refused:  # the parser error was ours (431): already answered
            return
        super().send_400_response(msg)


class _HeadTooLarge(Exception):
    pass
