"""Slow and many clients against the real server (`fidelity serve` on loopback; the transport is the
same whatever the database, so SQLite): 1,100 connections that send a body one byte every 2 s
against a server with 1,024 descriptors leave /healthz answering; a body not sent in time is 408;
a streamed body over the limit is 413, as an announced one is."""

from __future__ import annotations

import socket
import threading
import time
from collections.abc import Iterator

import httpx
import pytest

from .servers import HTTP, KEY, Server, base_env, seed_database, session_report

SLOW_HEAD = (b"POST /v1/analytics/sessions HTTP/1.1\r\nHost: 127.0.0.1\r\nContent-Type: application/json\r\n"
             b"X-Api-Key: test-key-0123456789\r\nContent-Length: 100000\r\n\r\n")


@pytest.fixture(scope="module")
def db(tmp_path_factory: pytest.TempPathFactory) -> str:
    url = f"sqlite:///{tmp_path_factory.mktemp('slow') / 'service.sqlite3'}"
    seed_database(url)
    return url


@pytest.fixture(scope="module")
def strict(db: str) -> Iterator[Server]:
    """Short limits: a body within 2 s, at most 20 kB."""
    s = Server(db, base_env(FIDELITY_BODY_TIMEOUT_S="2", FIDELITY_MAX_BODY_BYTES="20000"))
    s.start()
    try:
        yield s
    finally:
        s.stop()


class Slowloris(threading.Thread):
    """`n` connections, each sending the head of a 100 kB request and then one byte every `every`
    seconds; one the server closes is opened again (the attack keeps its pressure)."""

    def __init__(self, port: int, n: int, every: float = 2.0) -> None:
        super().__init__(daemon=True)
        self.port, self.n, self.every = port, n, every
        self.stop = threading.Event()
        self.socks: list[socket.socket | None] = [None] * n
        self.reopened = 0
        self.opened = threading.Event()

    def _open(self) -> socket.socket | None:
        try:
            s = socket.create_connection(("127.0.0.1", self.port), timeout=2)
            s.sendall(SLOW_HEAD)
            return s
        except OSError:
            return None

    def run(self) -> None:
        for i in range(self.n):
            self.socks[i] = self._open()
        self.opened.set()
        while not self.stop.wait(self.every):
            for i, s in enumerate(self.socks):
                try:
                    if s is None:
                        raise OSError
                    s.sendall(b"{")
                except OSError:
                    if s is not None:
                        s.close()
                    self.socks[i] = self._open()
                    self.reopened += 1
        for s in self.socks:
            if s is not None:
                s.close()


def test_1100_slow_bodies_against_1024_descriptors_leave_healthz_answering(db: str) -> None:
    srv = Server(db, base_env(), nofile=1024)
    srv.start()
    attack = Slowloris(srv.port, 1100)
    try:
        attack.start()
        assert attack.opened.wait(60)
        took = []
        for _ in range(20):  # 10 s of the attack, every 0.5 s
            t0 = time.monotonic()
            r = HTTP.get(f"{srv.url}/healthz", timeout=5)
            took.append(time.monotonic() - t0)
            assert r.status_code == 200
            time.sleep(0.5)
        assert max(took) < 3.0, took
        assert attack.reopened > 0  # the bound was reached: the slowest made room, and came back
        assert srv.proc is not None and srv.proc.poll() is None
    finally:
        attack.stop.set()
        attack.join(30)
        srv.stop()


def test_a_body_not_sent_in_time_is_408(strict: Server) -> None:
    with socket.create_connection(("127.0.0.1", strict.port), timeout=10) as s:
        s.sendall(SLOW_HEAD.replace(b"100000", b"1000") + b'{"sess')  # within the limit, never finished
        t0 = time.monotonic()
        got = s.recv(4096)
        assert got.startswith(b"HTTP/1.1 408") and b"body not received in time" in got, got
        assert 1.5 < time.monotonic() - t0 < 8


def test_a_streamed_body_over_the_limit_is_413_like_an_announced_one(strict: Server) -> None:
    one = session_report("s1")
    big = b'{"sessions": [' + b", ".join([httpx.Request("POST", "/", json=one).content] * 40) + b"]}"
    assert len(big) > 20000

    def chunks() -> Iterator[bytes]:
        for k in range(0, len(big), 4096):
            yield big[k:k + 4096]

    streamed = HTTP.post(f"{strict.url}/v1/analytics/sessions", content=chunks(),
                          headers={**KEY, "Content-Type": "application/json"}, timeout=30)
    assert streamed.status_code == 413, streamed.text
    assert "request body over 20000 bytes" in streamed.json()["detail"]
    announced = HTTP.post(f"{strict.url}/v1/analytics/sessions", content=big,
                           headers={**KEY, "Content-Type": "application/json"}, timeout=30)
    assert announced.status_code == 413 and announced.json() == streamed.json()
