"""Per-install evidence of a rollout arm: what one session says, what one install says (all its
counted sessions together), and an arm as arrays of installs for the statistics.

A session is *on target* for a rollout when its mean frame rate met the target
(`contracts.on_target`) **on the tier it was served**: the client governor restores the frame rate
by leaving a tier it cannot hold, so frame rate alone would call a tier that is too high a success.
An install is on target when at least half of its counted sessions are; its slow-frame share is
over all its frames; its drain is the median of its sessions' (charging sessions say nothing).
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Sequence
from dataclasses import dataclass, field, replace

import numpy as np

from contracts.frame_histogram import BUCKETS, FRAME_TIME_EDGES_MS, slow_frames
from contracts.on_target import session_on_target
from service.bins import quantile


@dataclass(frozen=True)
class SessionOutcome:
    on_target: bool
    slow_frames: int
    frames: int
    drain_pct_per_h: float | None
    histogram: tuple[int, ...]


def session_outcome(avg_fps: float, target_fps: float, tier: str, final_tier: str | None,
                    tiers: Sequence[str], counts: Sequence[int],
                    drain_pct_per_h: float | None) -> SessionOutcome:
    """`counts` in the fixed layout of `contracts.frame_histogram`."""
    if len(counts) != BUCKETS:
        raise ValueError(f"histogram must have {BUCKETS} buckets (contracts.frame_histogram)")
    held = final_tier is None or final_tier not in tiers or tier not in tiers or (
        tiers.index(final_tier) >= tiers.index(tier))
    return SessionOutcome(session_on_target(avg_fps, target_fps) and held,
                          slow_frames(counts, target_fps), int(sum(counts)), drain_pct_per_h,
                          tuple(int(c) for c in counts))


@dataclass(frozen=True)
class InstallEvidence:
    sessions: int = 0
    on_target_sessions: int = 0
    slow_frames: int = 0
    frames: int = 0
    drains: tuple[float, ...] = ()
    histogram: tuple[int, ...] = field(default=(0,) * BUCKETS)

    def add(self, s: SessionOutcome, max_sessions: int) -> InstallEvidence:
        """This install with one more session (unchanged once it has `max_sessions`)."""
        if self.sessions >= max_sessions:
            return self
        drains = self.drains if s.drain_pct_per_h is None else (*self.drains, float(s.drain_pct_per_h))
        return replace(self, sessions=self.sessions + 1,
                       on_target_sessions=self.on_target_sessions + int(s.on_target),
                       slow_frames=self.slow_frames + s.slow_frames, frames=self.frames + s.frames,
                       drains=drains,
                       histogram=tuple(a + b for a, b in zip(self.histogram, s.histogram, strict=True)))

    @property
    def on_target(self) -> bool:
        return 2 * self.on_target_sessions >= self.sessions

    @property
    def slow_share(self) -> float:
        return self.slow_frames / self.frames if self.frames else math.nan

    @property
    def drain(self) -> float:
        return float(np.median(self.drains)) if self.drains else math.nan


@dataclass(frozen=True)
class ArmSample:
    """One arm: one entry per install. `histogram` sums each install's frame-time *shares*, so the
    arm's merged histogram weighs installs equally (a heavy player is still one install)."""

    on_target: np.ndarray
    slow_share: np.ndarray
    drain: np.ndarray
    histogram: np.ndarray

    @property
    def n(self) -> int:
        return len(self.on_target)

    @classmethod
    def of(cls, installs: Iterable[InstallEvidence]) -> ArmSample:
        rows = [i for i in installs if i.sessions > 0]
        hist = np.zeros(BUCKETS)
        for i in rows:
            if i.frames:
                hist += np.asarray(i.histogram, dtype=float) / i.frames
        return cls(np.array([i.on_target for i in rows], dtype=bool),
                   np.array([i.slow_share for i in rows], dtype=float),
                   np.array([i.drain for i in rows], dtype=float), hist)

    def p90_ms(self) -> float | None:
        return quantile(FRAME_TIME_EDGES_MS, [float(x) for x in self.histogram], 0.9)  # type: ignore[list-item]
