"""How many thermal samples a session report may carry: the client's recorder keeps no more
(`client.session_recorder`), and the service's plausibility check refuses more (`service.ingest`:
thousands of samples in a short session are a fabricated report, or a flood)."""

from __future__ import annotations

THERMAL_EVERY_S = 5.0  # at most one sample per this many seconds of the session ...
THERMAL_EXTRA = 10  # ... and this many more


def max_thermal_samples(duration_s: float) -> float:
    """The most thermal samples a report of a session of `duration_s` seconds may carry."""
    return duration_s / THERMAL_EVERY_S + THERMAL_EXTRA
