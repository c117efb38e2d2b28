"""The service in a thread of this process: a real uvicorn server on loopback, for the commands that
drive it themselves (`fidelity demo`, `fidelity dashboard screenshot`) rather than talk to one; and the
demo's database, a fresh SQLite file migrated to head."""

from __future__ import annotations

import threading
import time
from pathlib import Path

from service.testing import free_port

__all__ = ["BackgroundServer", "free_port", "fresh_demo_database"]


class BackgroundServer:
    """A real uvicorn server on loopback, in a thread of this process."""

    def __init__(self, app: object, port: int) -> None:
        import uvicorn

        from service.http_protocol import GuardedHttpToolsProtocol

        self.server = uvicorn.Server(uvicorn.Config(app, host="127.0.0.1", port=port,  # type: ignore[arg-type]
                                                    log_level="warning", lifespan="on",
                                                    http=GuardedHttpToolsProtocol))
        self.thread = threading.Thread(target=self.server.run, daemon=True)
        self.url = f"http://127.0.0.1:{port}"

    def __enter__(self) -> BackgroundServer:
        self.thread.start()
        deadline = time.monotonic() + 30
        while not self.server.started:
            if time.monotonic() > deadline or not self.thread.is_alive():
                raise RuntimeError("the background server did not start")
            time.sleep(0.05)
        return self

    def __exit__(self, *exc: object) -> None:
        self.server.should_exit = True
        self.thread.join(timeout=30)


def fresh_demo_database(out: Path) -> tuple[Path, str]:
    """The demo's SQLite file in `out`, emptied (with its WAL files) and migrated to head."""
    from service.db import upgrade

    out.mkdir(parents=True, exist_ok=True)
    db = out / "demo.sqlite3"
    for suffix in ("", "-wal", "-shm"):
        Path(f"{db}{suffix}").unlink(missing_ok=True)
    url = f"sqlite:///{db}"
    upgrade(url)
    return db, url
