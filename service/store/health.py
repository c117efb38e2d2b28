"""Database reachability (the readiness probe)."""

from __future__ import annotations

from sqlalchemy import text
from sqlalchemy.engine import Engine


def ping(engine: Engine) -> bool:
    try:
        with engine.connect() as c:
            c.execute(text("SELECT 1"))
    except Exception:
        return False
    return True
