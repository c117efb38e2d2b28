"""One policy run at a time, across workers and replicas."""

from __future__ import annotations

from sqlalchemy import text
from sqlalchemy.orm import Session

_LOCK_KEY = 0x66696465  # advisory lock id of the policy run ("fide")


def try_policy_lock(s: Session) -> bool:
    """Take the policy lock for the rest of the transaction; False when another run holds it."""
    if s.get_bind().dialect.name == "postgresql":
        return bool(s.execute(text("SELECT pg_try_advisory_xact_lock(:k)"), {"k": _LOCK_KEY}).scalar())
    return True
