"""The dashboard logins' epochs (`auth_epochs`): read at every cookie check, raised at a logout."""

from __future__ import annotations

from sqlalchemy import select, update
from sqlalchemy.exc import IntegrityError
from sqlalchemy.orm import Session

from service.tables import AuthEpoch


def epoch(s: Session, principal: str) -> int:
    """The principal's epoch now (0 before its first logout)."""
    got = s.execute(select(AuthEpoch.epoch).where(AuthEpoch.principal == principal)).scalar()
    return int(got or 0)


def revoke(s: Session, principal: str) -> int:
    """Raise the principal's epoch (every cookie it holds stops working); the new epoch. One
    UPDATE, atomic on both backends; the first logout inserts the row (a race of two first
    logouts: the loser's update then finds it)."""
    if s.execute(update(AuthEpoch).where(AuthEpoch.principal == principal)
                 .values(epoch=AuthEpoch.epoch + 1)).rowcount == 0:  # type: ignore[attr-defined]
        try:
            with s.begin_nested():
                s.add(AuthEpoch(principal=principal, epoch=1))
        except IntegrityError:
            s.execute(update(AuthEpoch).where(AuthEpoch.principal == principal)
                      .values(epoch=AuthEpoch.epoch + 1))
    return epoch(s, principal)
