"""Real servers for tests and benchmarks: `fidelity serve` (uvicorn) in a subprocess on loopback, on a
fresh SQLite file or a fresh database of a PostgreSQL server (the development machines run one on
127.0.0.1:5432, trust auth; `FIDELITY_TEST_PG` names another).

The test suite (`tests/servers.py`) and the load benchmarks (`bench/`) both start the service through
this module, so what a benchmark measures is the server the tests checked.
"""

from __future__ import annotations

import os
import signal
import socket
import subprocess
import sys
import time
import uuid
from dataclasses import dataclass, field
from pathlib import Path

import httpx
import psycopg

PG_ADMIN = os.environ.get("FIDELITY_TEST_PG", "host=127.0.0.1 port=5432 user=postgres dbname=postgres")
# the console script of this interpreter's environment (the one the tests and benchmarks run in)
FIDELITY = str(Path(sys.executable).with_name("fidelity"))
LOOPBACK = "127.0.0.1"


def free_port() -> int:
    with socket.socket() as s:
        s.bind((LOOPBACK, 0))
        return int(s.getsockname()[1])


def create_pg_database(prefix: str = "fidelity_test") -> tuple[str, str]:
    """A new empty database: (name, SQLAlchemy URL); fails loudly when PostgreSQL is not reachable."""
    name = f"{prefix}_{uuid.uuid4().hex[:12]}"
    with psycopg.connect(PG_ADMIN, autocommit=True, connect_timeout=5) as c:
        c.execute(f'CREATE DATABASE "{name}"')
    params = dict(p.split("=", 1) for p in PG_ADMIN.split())
    url = (f"postgresql+psycopg://{params.get('user', 'postgres')}@{params.get('host', LOOPBACK)}:"
           f"{params.get('port', '5432')}/{name}")
    return name, url


def drop_pg_database(name: str) -> None:
    with psycopg.connect(PG_ADMIN, autocommit=True, connect_timeout=5) as c:
        c.execute(f'DROP DATABASE IF EXISTS "{name}" WITH (FORCE)')


@dataclass
class Server:
    """`fidelity serve` on loopback with `env` added to this process's environment; `start` returns
    once `/readyz` answers 200 (60 s at most)."""

    database_url: str
    env: dict[str, str]
    port: int = field(default_factory=free_port)
    proc: subprocess.Popen[bytes] | None = None
    workers: int = 1
    log_path: Path | None = None  # server output to this file (long runs) instead of a pipe
    nofile: int | None = None  # the server's descriptor limit (RLIMIT_NOFILE), else this process's

    @property
    def url(self) -> str:
        return f"http://{LOOPBACK}:{self.port}"

    def start(self) -> None:
        env = {**os.environ, **self.env, "FIDELITY_DATABASE_URL": self.database_url}
        err_to = self.log_path.open("ab") if self.log_path else subprocess.PIPE
        self.proc = subprocess.Popen(
            [FIDELITY, "serve", "--host", LOOPBACK, "--port", str(self.port), "--workers", str(self.workers),
             "--log-level", "warning"],
            env=env, stdout=subprocess.DEVNULL, stderr=err_to, start_new_session=True,
            preexec_fn=None if self.nofile is None else self._limit_descriptors,
        )
        if self.log_path:
            err_to.close()  # type: ignore[union-attr]  # the child holds its own descriptor
        deadline = time.monotonic() + 60
        while time.monotonic() < deadline:
            if self.proc.poll() is not None:
                err = (self.log_path.read_text() if self.log_path
                       else self.proc.stderr.read().decode() if self.proc.stderr else "")
                raise RuntimeError(f"server exited: {err[-2000:]}")
            try:
                if httpx.get(f"{self.url}/readyz", timeout=1).status_code == 200:
                    return
            except httpx.TransportError:
                pass
            time.sleep(0.1)
        self.stop()
        raise RuntimeError("server did not become ready in 60 s")

    def _limit_descriptors(self) -> None:  # in the child, before exec
        import resource

        assert self.nofile is not None
        resource.setrlimit(resource.RLIMIT_NOFILE, (self.nofile, self.nofile))

    def kill(self) -> None:
        """SIGKILL: no shutdown hooks, no flushing; what was committed must survive."""
        if self.proc and self.proc.poll() is None:
            os.killpg(self.proc.pid, signal.SIGKILL)  # the uvicorn supervisor and its workers
            self.proc.wait(10)

    def stop(self) -> None:
        if self.proc and self.proc.poll() is None:
            os.killpg(self.proc.pid, signal.SIGTERM)
            try:
                self.proc.wait(15)
            except subprocess.TimeoutExpired:
                os.killpg(self.proc.pid, signal.SIGKILL)
                self.proc.wait(5)

    def __enter__(self) -> Server:
        self.start()
        return self

    def __exit__(self, *exc: object) -> None:
        self.stop()
