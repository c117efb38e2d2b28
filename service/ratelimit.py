"""Per-install and per-key rate limits on ingest (token buckets, counted in reports, not requests);
per-source limits on the settings answer (`SourceLimiter`, behind trusted proxies by their header).

The per-install limit bounds what one install can post (an honest game posts a report per
session, a few an hour, a queue of them after a time offline); the per-key limit bounds the whole
game's traffic (the key ships with every copy). A request over either is refused whole, with 429
and `Retry-After`, and takes no tokens.

The buckets live in each worker process. SQLite is one process: they are the limits. On
PostgreSQL, with several processes (workers, replicas) behind a balancer, the per-install limit
and the failed-credential throttle are held across all of them by buckets in the database
(`service.fleet_limits`; this per-install bucket still runs first, a free pre-filter at the same
limit), and the per-key and per-source limits here are this process's share of the fleet's
(`ServiceSettings.limit_shares`: the configured limit / (FIDELITY_REPLICAS x workers); with the
proxy spreading requests evenly the fleet allows about the configured limit).

Memory: beyond `max_installs` buckets, the least recently seen *full* ones are forgotten (a
forgotten install starts again with a full bucket: forgetting a full one changes nothing). A bucket
still refilling is kept, so cycling through made-up install ids cannot flush a limited install
back to a full bucket. The buckets still refilling are bounded by what the keys let through: every
report takes a key token too, and a bucket refills at `install_per_h`, so at most about
key_per_s / (install_per_h / 3600) per key are short at once (120,000 at the defaults, plus a key
burst), beyond `max_installs`.
"""

from __future__ import annotations

import ipaddress
import math
import threading
import time
from collections import OrderedDict
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any


@dataclass
class _Bucket:
    tokens: float
    at: float


class RateLimiter:
    def __init__(self, install_per_h: float, install_burst: float, key_per_s: float, key_burst: float,
                 max_installs: int = 200_000, clock: Callable[[], float] = time.monotonic) -> None:
        self.install_rate = install_per_h / 3600.0
        self.install_burst = install_burst
        self.key_rate = key_per_s
        self.key_burst = key_burst
        self.max_installs = max_installs
        self.clock = clock
        self._installs: OrderedDict[str, _Bucket] = OrderedDict()
        self._keys: dict[str, _Bucket] = {}
        self._lock = threading.Lock()

    @staticmethod
    def _fill(b: _Bucket, rate: float, burst: float, now: float) -> None:
        b.tokens = min(burst, b.tokens + (now - b.at) * rate)
        b.at = now

    @staticmethod
    def _wait(b: _Bucket, need: float, rate: float, burst: float) -> float | None:
        if need <= b.tokens:
            return None
        if need > burst or rate <= 0:
            return math.inf
        return (need - b.tokens) / rate

    def _forget(self, now: float, tries: int) -> None:
        """Forget least recently seen full buckets while over `max_installs`: at most `tries`
        looked at (8 per new install; one still refilling goes to the back, kept): O(1) per install."""
        for _ in range(tries):
            if len(self._installs) <= self.max_installs:
                return
            install, b = next(iter(self._installs.items()))
            self._fill(b, self.install_rate, self.install_burst, now)
            if b.tokens >= self.install_burst:
                del self._installs[install]
            else:
                self._installs.move_to_end(install)

    def take(self, key: str, per_install: dict[str, int]) -> float | None:
        """Take the tokens of one request (reports per install); None when allowed, else the
        seconds to wait (infinite: more than a full bucket in one request)."""
        now = self.clock()
        with self._lock:
            kb = self._keys.setdefault(key, _Bucket(self.key_burst, now))
            self._fill(kb, self.key_rate, self.key_burst, now)
            waits = [self._wait(kb, sum(per_install.values()), self.key_rate, self.key_burst)]
            buckets = []
            new = 0
            for install, n in per_install.items():
                b = self._installs.get(install)
                if b is None:
                    b = self._installs[install] = _Bucket(self.install_burst, now)
                    new += 1
                else:
                    self._installs.move_to_end(install)
                self._fill(b, self.install_rate, self.install_burst, now)
                waits.append(self._wait(b, n, self.install_rate, self.install_burst))
                buckets.append((b, n))
            worst = max((w for w in waits if w is not None), default=None)
            if worst is None:
                kb.tokens -= sum(per_install.values())
                for b, n in buckets:
                    b.tokens -= n
            # after the tokens are taken: this request's buckets are no longer full, never forgotten
            if new:
                self._forget(now, 8 * new)
            return worst


class SourceLimiter:
    """Requests per source address (token buckets, one per address; `/v1/settings`): whoever asks
    for settings at game-start rates is served, whoever sweeps install ids is slowed. Per worker
    process, at its share of the fleet's limit (the proxy in front holds the exact fleet limit:
    deploy/nginx.conf). Memory: at most `max_sources` buckets; beyond, the least recently
    seen goes (a forgotten source starts again with a full bucket: a sweep from more addresses
    than that gets through at the burst rate of each, which the limit cannot stop anyway)."""

    def __init__(self, per_s: float, burst: float, max_sources: int = 100_000,
                 clock: Callable[[], float] = time.monotonic) -> None:
        self.rate = per_s
        self.burst = burst
        self.max_sources = max_sources
        self.clock = clock
        self._sources: OrderedDict[str, _Bucket] = OrderedDict()
        self._lock = threading.Lock()

    def take(self, source: str) -> float | None:
        """None when allowed (one token taken), else the seconds until a token is back."""
        return self._bucket_wait(source, take=True)

    def peek(self, source: str) -> float | None:
        """As `take`, taking nothing (and remembering no new source)."""
        return self._bucket_wait(source, take=False)

    def _bucket_wait(self, source: str, take: bool) -> float | None:
        """The one bucket lookup of `take` and `peek`: refilled to now; a token taken when `take`."""
        if self.rate <= 0:
            return None
        now = self.clock()
        with self._lock:
            b = self._sources.get(source)
            if b is None:
                if not take:
                    return None  # never seen: a full bucket
                b = self._sources[source] = _Bucket(self.burst, now)
                while len(self._sources) > self.max_sources:
                    self._sources.popitem(last=False)
            else:
                self._sources.move_to_end(source)
            RateLimiter._fill(b, self.rate, self.burst, now)
            if b.tokens >= 1.0:
                if take:
                    b.tokens -= 1.0
                return None
            return (1.0 - b.tokens) / self.rate


def source_address(peer: str | None, forwarded: str | None, trusted: list[IPNetwork]) -> str:
    """The address a request came from: the peer's, or, when the peer is a trusted proxy, the
    right-most address of its forwarding header (`forwarded`, X-Forwarded-For's layout) that is
    not itself a trusted proxy (the entries left of it are the client's to write)."""
    addr = peer or ""
    if not forwarded or not _trusted(addr, trusted):
        return addr
    for hop in reversed([h.strip() for h in forwarded.split(",") if h.strip()]):
        if not _trusted(hop, trusted):
            return hop
    return addr


IPNetwork = ipaddress.IPv4Network | ipaddress.IPv6Network


def networks(specs: list[str]) -> list[IPNetwork]:
    """Addresses or CIDR ranges (FIDELITY_TRUSTED_PROXIES); a bad one raises ValueError."""
    return [ipaddress.ip_network(x, strict=False) for x in specs]


def _trusted(addr: str, trusted: list[IPNetwork]) -> bool:
    try:
        ip = ipaddress.ip_address(addr)
    except ValueError:
        return False
    return any(ip in n for n in trusted)


class FailureLimiter:
    """Failed credentials per source address (bearer tokens, the login form): `burst` failures at
    once, then one per 1 / `per_s` seconds; while a source has none left, every attempt of it is
    refused (429) before its credential is looked at, right or wrong. 1,000 guesses took 1.7 s.
    In memory: SQLite's one process; on PostgreSQL `service.fleet_limits.SharedFailures`."""

    def __init__(self, per_s: float, burst: float) -> None:
        self._b = SourceLimiter(per_s, burst)

    def blocked(self, source: str) -> float | None:
        """Seconds until `source` may try again (None: it may now)."""
        return self._b.peek(source)

    def failed(self, source: str) -> None:
        self._b.take(source)


def throttle_failures(request: Any) -> str:
    """The request's source address, or 429 while its failed credentials are used up. The app's
    state (`request.app.state.service`) holds the limiter, the trusted proxies and their header."""
    from fastapi import HTTPException

    state = request.app.state.service
    src = source_address(request.client.host if request.client else None,
                         request.headers.get(state.cfg.trusted_proxy_header), state.proxies)
    limiter = state.auth_failures
    if limiter is not None and (wait := limiter.blocked(src)) is not None:
        raise HTTPException(429, "too many failed tokens or logins from this address",
                            headers={"Retry-After": str(max(1, math.ceil(wait)))})
    return src


def failed(request: Any, source: str) -> None:
    """Count a failed credential of `source`."""
    limiter = request.app.state.service.auth_failures
    if limiter is not None:
        limiter.failed(source)
