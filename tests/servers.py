"""Real servers for the service tests: `fidelity serve` (uvicorn) in a subprocess on loopback,
on a fresh SQLite file or a fresh PostgreSQL database of the machine's server (127.0.0.1:5432)."""

from __future__ import annotations

import os
import signal
import socket
import subprocess
import sys
import time
import uuid
from dataclasses import dataclass, field
from functools import lru_cache
from pathlib import Path

import httpx
import psycopg

PG_ADMIN = os.environ.get("FIDELITY_TEST_PG", "host=127.0.0.1 port=5432 user=postgres dbname=postgres")
API_KEY = "test-key-0123456789"
ADMIN_TOKEN = "test-admin-token-0123456789"
FIDELITY = str(Path(sys.executable).with_name("fidelity"))


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def create_pg_database(prefix: str = "fidelity_test") -> tuple[str, str]:
    """A new empty database; fails loudly when PostgreSQL is not reachable (never skips)."""
    name = f"{prefix}_{uuid.uuid4().hex[:12]}"
    with psycopg.connect(PG_ADMIN, autocommit=True, connect_timeout=5) as c:
        c.execute(f'CREATE DATABASE "{name}"')
    params = dict(p.split("=", 1) for p in PG_ADMIN.split())
    url = (f"postgresql+psycopg://{params.get('user', 'postgres')}@{params.get('host', '127.0.0.1')}:"
           f"{params.get('port', '5432')}/{name}")
    return name, url


def drop_pg_database(name: str) -> None:
    with psycopg.connect(PG_ADMIN, autocommit=True, connect_timeout=5) as c:
        c.execute(f'DROP DATABASE IF EXISTS "{name}" WITH (FORCE)')


@dataclass
class Server:
    database_url: str
    env: dict[str, str]
    port: int = field(default_factory=free_port)
    proc: subprocess.Popen[bytes] | None = None
    workers: int = 1
    log_path: Path | None = None  # server output to this file (long runs) instead of a pipe

    @property
    def url(self) -> str:
        return f"http://127.0.0.1:{self.port}"

    def start(self) -> None:
        env = {**os.environ, **self.env, "FIDELITY_DATABASE_URL": self.database_url}
        err_to = self.log_path.open("ab") if self.log_path else subprocess.PIPE
        self.proc = subprocess.Popen(
            [FIDELITY, "serve", "--port", str(self.port), "--workers", str(self.workers),
             "--log-level", "warning"],
            env=env, stdout=subprocess.DEVNULL, stderr=err_to, start_new_session=True,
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
        raise RuntimeError("server did not become ready")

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


def base_env(**extra: str) -> dict[str, str]:
    env = {
        "FIDELITY_API_KEYS": f"{API_KEY},second-key",
        "FIDELITY_ADMIN_TOKEN": ADMIN_TOKEN,
        "FIDELITY_POLICY_MIN_SESSIONS": "4",
        "FIDELITY_POLICY_COOLDOWN_S": "0",
        "FIDELITY_RECOMPUTE_INTERVAL_S": "0",
        "FIDELITY_SETTINGS_CACHE_S": "0",
    }
    env.update(extra)
    return env


@lru_cache(maxsize=1)
def simulated_seeds() -> tuple:
    from service.seed import simulate_seeds

    return tuple(simulate_seeds(minutes=20.0, seed=0))


def seed_database(url: str) -> None:
    from service.db import make_engine, session_factory, upgrade
    from service.seed import write_seeds

    upgrade(url)
    engine = make_engine(url)
    with session_factory(engine)() as s, s.begin():
        write_seeds(s, list(simulated_seeds()), force=True)
    engine.dispose()


def session_report(session_id: str, **over: object) -> dict[str, object]:
    body: dict[str, object] = {
        "session_id": session_id,
        "install_id": "install-1",
        "gpu": "Adreno (TM) 530",
        "device_model": "Samsung Galaxy S7 (Snapdragon 820)",
        "tier": "high",
        "settings_version": 1,
        "duration_s": 900.0,
        "avg_fps": 29.9,
        "target_fps": 30,
        "frame_time_histogram": {"edges_ms": [0.0, 16.67, 33.33, 50.0], "counts": [0, 10, 26000, 40]},
        "battery_start_pct": 90.0,
        "battery_end_pct": 84.0,
        "charging": False,
        "thermal": [{"t_s": 60.0, "headroom": 0.6, "status": 0}],
    }
    body.update(over)
    return body


def reset_database(url: str) -> None:
    from sqlalchemy import delete

    from service.db import make_engine, session_factory
    from service.seed import write_seeds
    from service.tables import GpuSettings, SessionReport, SettingsChange

    engine = make_engine(url)
    with session_factory(engine)() as s, s.begin():
        s.execute(delete(SessionReport))
        s.execute(delete(SettingsChange))
        s.execute(delete(GpuSettings))
        write_seeds(s, list(simulated_seeds()), force=True)
    engine.dispose()
