"""A wall clock and sleep under a test's control, for the settings client's deadlines and back-offs
(the HTTP calls stay real): `sleep` advances the clock and is remembered."""

from __future__ import annotations

START = 1_000_000.0


class FakeClock:
    def __init__(self, t: float = START) -> None:
        self.t = t
        self.sleeps: list[float] = []

    def __call__(self) -> float:
        return self.t

    def sleep(self, s: float) -> None:
        self.sleeps.append(s)
        self.t += s
