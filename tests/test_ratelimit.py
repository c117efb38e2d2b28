"""The token buckets of `service.ratelimit` on their own (a fake clock): the server tests
(test_service_auth_limits, test_service_ingest) show them in the real server."""

from __future__ import annotations

from service.ratelimit import FailureLimiter


def test_the_failure_limiter_peeks_without_taking() -> None:
    """`blocked` looks at the same bucket `failed` takes from (one lookup for both), takes nothing
    and remembers no address it asks about."""
    t = [0.0]
    lim = FailureLimiter(per_s=0.5, burst=2)
    lim._b.clock = lambda: t[0]
    assert lim.blocked("a") is None and len(lim._b._sources) == 0
    lim.failed("a")
    assert lim.blocked("a") is None and lim.blocked("a") is None  # peeking took nothing: 1 left
    lim.failed("a")
    assert lim.blocked("a") == 2.0  # none left: one back in 1 / 0.5 s
    t[0] = 2.0
    assert lim.blocked("a") is None
