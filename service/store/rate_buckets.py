"""The shared token buckets (`rate_buckets`, PostgreSQL): take tokens, read what is left, prune
buckets full again. Times are the database's clock, read after the row lock; what the buckets
limit, and why there, is `service.fleet_limits`'."""

from __future__ import annotations

import re
from collections.abc import Callable

from sqlalchemy import text
from sqlalchemy.engine import Connection
from sqlalchemy.orm import Session

from service.store.batch import driver

NAME_CHARS = 128  # rate_buckets.name: an install id is at most 64, an address at most 45

# refilled to now: LEAST(burst, tokens + elapsed x rate); elapsed never negative (clocks of
# concurrent statements: the later lock holder may have read its clock first)
_REFILLED = ("LEAST(:burst, b.tokens + GREATEST(0.0, EXTRACT(EPOCH FROM clock_timestamp() - b.at)) "
             "* :rate)")

# a new bucket starts full less the need; an existing one refilled, less the need (never more
# than a burst below zero); rows locked in name order, so two takes never wait for each other
# both ways
_TAKE = text(f"""
INSERT INTO rate_buckets AS b (scope, name, tokens, at)
SELECT :scope, n.name, :burst - n.need, clock_timestamp()
FROM unnest(CAST(:names AS text[]), CAST(:needs AS float8[])) AS n(name, need)
ORDER BY n.name
ON CONFLICT (scope, name) DO UPDATE
SET tokens = GREATEST(-:burst, {_REFILLED} - (:burst - EXCLUDED.tokens)), at = clock_timestamp()
RETURNING b.tokens
""")

# the same on the driver's cursor (psycopg's parameters), for ingest's pipeline
_TAKE_DRIVER = re.sub(r":(\w+)", r"%(\1)s", str(_TAKE))

_LEFT = text(f"SELECT {_REFILLED} FROM rate_buckets AS b WHERE b.scope = :scope AND b.name = :name")

_PRUNE = text(f"""
DELETE FROM rate_buckets WHERE ctid = ANY (ARRAY(
    SELECT b.ctid FROM rate_buckets AS b WHERE b.scope = :scope AND {_REFILLED} >= :burst LIMIT :limit))
""")


def take(s: Session | Connection, scope: str, needs: dict[str, float], burst: float, rate: float) -> float:
    """Take each name's need from its bucket (in `s`'s transaction); the fewest tokens any of
    them has left (below 0: it was short by that much; a rollback gives every token back)."""
    names, vals = _names(needs)
    left = s.execute(_TAKE, {"scope": scope, "names": names, "needs": vals,
                             "burst": burst, "rate": rate}).scalars().all()
    return float(min(left))


def take_later(s: Session, scope: str, needs: dict[str, float], burst: float,
               rate: float) -> Callable[[], float]:
    """As `take`, sent now on the session's driver connection and read when called: inside
    `batch.pipeline` (ingest) it rides on the round trip of the statements after it."""
    names, vals = _names(needs)
    cur = driver(s).cursor()
    cur.execute(_TAKE_DRIVER, {"scope": scope, "names": names, "needs": vals, "burst": burst, "rate": rate})

    def read() -> float:
        with cur:
            return float(min(r[0] for r in cur.fetchall()))

    return read


def _names(needs: dict[str, float]) -> tuple[list[str], list[float]]:
    """Names cut to the column's width (two that meet there share one bucket), needs summed."""
    names: dict[str, float] = {}
    for n, k in needs.items():
        names[n[:NAME_CHARS]] = names.get(n[:NAME_CHARS], 0.0) + float(k)
    return list(names), list(names.values())


def left(c: Session | Connection, scope: str, name: str, burst: float, rate: float) -> float | None:
    """The tokens in `name`'s bucket now (None: no row, a full bucket)."""
    got = c.execute(_LEFT, {"scope": scope, "name": name[:NAME_CHARS], "burst": burst, "rate": rate}).scalar()
    return None if got is None else float(got)


def prune(s: Session, scope: str, burst: float, rate: float, limit: int) -> int:
    """Delete at most `limit` rows of `scope` whose buckets are full again (a missing row is a full
    bucket: nothing changes); how many."""
    return int(s.execute(_PRUNE, {"scope": scope, "rate": rate, "burst": burst,  # type: ignore[attr-defined]
                                  "limit": limit}).rowcount)
