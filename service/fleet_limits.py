"""Rate limits that hold across replicas: token buckets in PostgreSQL (`rate_buckets`), shared by
every server process on the database, for what must be one limit whatever process is asked.

- **Failed credentials per source** (bearer tokens, the login form): `SharedFailures`. A guesser
  whose requests the proxy spreads over two replicas of four workers each got eight times the
  throttle's rate from per-process buckets. Here a failure is one UPSERT (failures are rare: an
  honest operator mistypes now and then), and every credentialed request reads its source's row
  by primary key before its credential is looked at (the admin paths and the dashboard's bearer
  calls: an operator's rate, not a player's; a cookie login reads nothing here).
- **Reports per install** (ingest): `SharedInstalls`. One statement in the batch's own transaction,
  before anything is stored (`rate_buckets` is first in ingest's lock order, `service.store.locks`):
  every install of the batch takes its reports' tokens, and the refused batch's rollback gives them
  back, so a refused request takes nothing, as in memory. It costs no round trip of its own (one
  multi-row UPSERT sent in the pipeline of the batch's insert, read after it; rows locked in
  install order, so two batches never wait for each other both ways; a refused batch's insert is
  rolled back with it); an honest install posts a batch per session, so its row is uncontended. The
  in-memory bucket of `service.ratelimit.RateLimiter` (the same limit) still runs first: a flood
  of one install at one process is refused there without a database round trip.

Times are the database's clock (`clock_timestamp()`, read after the row lock), so replicas whose
clocks disagree still agree on a bucket. A bucket may go below zero by what concurrent requests
took between one's check and its count (failures: at most `burst` below), which only delays the
source's next try: over time the rate holds exactly. Rows of buckets that are full again say
nothing a missing row does not (a missing row is a full bucket) and maintenance deletes them
(`prune`), so the table holds only the installs and sources still refilling.

Not here, and why: the ingest key's limit (every batch of the game would lock its one row: ingest
serialised) and the settings answer's per-source limit (the hottest path, answered from memory
with no database round trip): each process keeps those in memory at its share of the fleet's
limit (`ServiceSettings.limit_shares`: the configured limit / (FIDELITY_REPLICAS x workers)), and
the reverse proxy in front of the replicas holds the settings limit exactly for the whole
deployment (deploy/nginx.conf `limit_req`). SQLite is one process: its buckets stay in memory
(`service.ratelimit`).
"""

from __future__ import annotations

import math
from collections.abc import Callable

from sqlalchemy.engine import Engine
from sqlalchemy.orm import Session

from service.config import ServiceSettings
from service.store import rate_buckets


class SharedInstalls:
    """Reports per install, per hour, across every process (`take` in the ingest transaction)."""

    scope = "install"

    def __init__(self, per_h: float, burst: float) -> None:
        self.rate = per_h / 3600.0
        self.burst = burst

    def take(self, s: Session, per_install: dict[str, int]) -> float | None:
        """Take each install's reports from its bucket, in `s`'s transaction; None when every
        install had them, else the seconds the worst placed must wait (the caller refuses the
        batch and rolls `s` back: the tokens return). A need over the burst is the in-memory
        limiter's 413, checked before."""
        if not per_install:
            return None
        return self._wait(rate_buckets.take(s, self.scope, dict(per_install), self.burst, self.rate))

    def take_later(self, s: Session, per_install: dict[str, int]) -> Callable[[], float | None]:
        """As `take`, sent now and read when called (ingest's pipeline: no round trip of its own)."""
        read = rate_buckets.take_later(s, self.scope, dict(per_install), self.burst, self.rate)
        return lambda: self._wait(read())

    def _wait(self, worst: float) -> float | None:
        """None when the fewest tokens left is not below 0, else the wait until it is back at 0."""
        return None if worst >= 0.0 else (math.inf if self.rate <= 0 else -worst / self.rate)


class SharedFailures:
    """Failed credentials per source address across every process: `burst` at once, then one per
    1 / `per_s` s; the interface of `service.ratelimit.FailureLimiter`. Each call is a short
    transaction of its own: a failure counts whatever the request does next."""

    scope = "auth"

    def __init__(self, engine: Engine, per_s: float, burst: float) -> None:
        self.engine = engine
        self.rate = per_s
        self.burst = burst

    def blocked(self, source: str) -> float | None:
        """Seconds until `source` may try again (None: it may now)."""
        if self.rate <= 0:
            return None
        with self.engine.connect() as c:
            got = rate_buckets.left(c, self.scope, source, self.burst, self.rate)
        return None if got is None or got >= 1.0 else (1.0 - got) / self.rate

    def failed(self, source: str) -> None:
        if self.rate > 0:
            with self.engine.begin() as c:
                rate_buckets.take(c, self.scope, {source: 1.0}, self.burst, self.rate)


def prune(s: Session, cfg: ServiceSettings, limit: int) -> int:
    """Delete at most `limit` rows of buckets full again (both scopes, at the limits of `cfg`)."""
    n = 0
    scopes = ((SharedInstalls.scope, cfg.rate_install_burst, cfg.rate_install_per_h / 3600.0),
              (SharedFailures.scope, cfg.auth_failures_burst, cfg.auth_failures_per_min / 60.0))
    for scope, burst, rate in scopes:
        if rate > 0 and n < limit:
            n += rate_buckets.prune(s, scope, burst, rate, limit - n)
    return n
