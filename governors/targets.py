"""Target frame rate from a measured FPS (step 2 of the talk's algorithm).

Candidates are the divisors of the display refresh down to 30 (60 Hz: 60 and 30). The target is
the highest candidate the measured FPS clears with the 30 % margin; if none, the lowest. So a
device stable at 25 FPS gets 30 (the talk's example: quality is then lowered until it reaches 40),
and 60 is only chosen where the top tier itself holds 78 FPS.
"""

from __future__ import annotations

MARGIN = 1.3
MIN_TARGET = 30


def candidates(refresh_hz: int) -> list[int]:
    out = [refresh_hz // k for k in range(1, refresh_hz // MIN_TARGET + 1) if refresh_hz % k == 0]
    return sorted({c for c in out if c >= MIN_TARGET}, reverse=True)


def choose_target(fps: float, refresh_hz: int) -> int:
    cands = candidates(refresh_hz)
    for c in cands:
        if fps >= MARGIN * c:
            return c
    return cands[-1]
