"""Where the client keeps what must outlive a process: the install id, the settings cache, the
analytics queue. Every file is written whole or not at all (temp file, fsync, rename), so a crash
or a power cut leaves the old file or the new one, never half of one."""

from __future__ import annotations

import json
import os
import re
import secrets
import tempfile
from pathlib import Path

# the service's id pattern (ID_PATTERN of its API): letters, digits and ._:- , at most 64
ID_RE = re.compile(r"^[A-Za-z0-9][A-Za-z0-9._:\-]{0,63}$")
INSTALL_ID_FILE = "install_id"


def default_state_dir() -> Path:
    """$FIDELITY_CLIENT_DIR, else the XDG state home (~/.local/state/fidelity-client)."""
    if env := os.environ.get("FIDELITY_CLIENT_DIR"):
        return Path(env)
    base = os.environ.get("XDG_STATE_HOME") or str(Path.home() / ".local" / "state")
    return Path(base) / "fidelity-client"


def atomic_write_bytes(path: Path, data: bytes) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
    try:
        with os.fdopen(fd, "wb") as fh:
            fh.write(data)
            fh.flush()
            os.fsync(fh.fileno())
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise
    # the rename itself is durable only once the directory entry is
    dfd = os.open(path.parent, os.O_RDONLY)
    try:
        os.fsync(dfd)
    finally:
        os.close(dfd)


def atomic_write_json(path: Path, obj: object) -> None:
    atomic_write_bytes(path, json.dumps(obj, sort_keys=True).encode())


def read_json(path: Path) -> object | None:
    """The file's JSON, or None when it is missing or unreadable (a cache is never fatal)."""
    try:
        return json.loads(path.read_bytes())
    except (OSError, ValueError):
        return None


def install_id(state_dir: str | Path) -> str:
    """This install's id: random, made once, kept in the state directory (no hardware id)."""
    path = Path(state_dir) / INSTALL_ID_FILE
    try:
        text = path.read_text().strip()
        if ID_RE.match(text):
            return text
    except OSError:
        pass
    new = f"inst-{secrets.token_hex(12)}"
    atomic_write_bytes(path, new.encode())
    return new
