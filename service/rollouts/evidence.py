"""Per-install evidence of a rollout arm: what one session says, what one install says (all its
counted sessions together), and an arm as arrays of installs for the statistics.

A session is judged by the named session metrics of the dashboard (`contracts.session_metrics`),
computed by the same functions: *on target* (its mean frame rate met the target,
`contracts.on_target`), *held the tier served* (the client did not end it below the tier served:
its governor restores the frame rate by leaving a tier it cannot hold, so frame rate alone would
call a tier that is too high a success; hence held-the-tier is the rollout's primary metric) and
Android vitals' *slow session* (only sessions that carried their first minute apart are judged).
An install's on-target (held-the-tier) value is the share of its counted sessions that were (did):
a share, not a majority vote, because a majority over one session is a coin with the session's
odds and over sixteen is nearly certain, so an arm of installs that joined at a later stage (one
session each) against a control of a week's players would look worse at equal per-session odds
(bench/rollouts_attack.py: a good step up reverted at its 50 % stage, without an attacker); the
share's mean is the per-session rate whatever the install played. Its slow-session share is over
its judged sessions; its slow-frame share is over all its frames; its drain is the median of its
sessions' (charging sessions say nothing).
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Sequence
from dataclasses import dataclass, field, replace

import numpy as np

from contracts.frame_histogram import BUCKETS, FRAME_TIME_EDGES_MS, slow_frames
from contracts.on_target import session_on_target
from contracts.session_metrics import held_tier, slow_session
from service.bins import quantile


@dataclass(frozen=True)
class SessionOutcome:
    on_target: bool
    slow_frames: int
    frames: int
    drain_pct_per_h: float | None
    histogram: tuple[int, ...]
    held_tier: bool = True
    slow_session: bool | None = None  # None: not judged (no first minute apart, or none after it)


def session_outcome(avg_fps: float, target_fps: float, tier: str, final_tier: str | None,
                    tiers: Sequence[str], counts: Sequence[int],
                    drain_pct_per_h: float | None, first_minute: Sequence[int] | None = None) -> SessionOutcome:
    """`counts` (and `first_minute`, the first minute's part of them) in the fixed layout of
    `contracts.frame_histogram`."""
    if len(counts) != BUCKETS:
        raise ValueError(f"histogram must have {BUCKETS} buckets (contracts.frame_histogram)")
    return SessionOutcome(session_on_target(avg_fps, target_fps),
                          slow_frames(counts, target_fps), int(sum(counts)), drain_pct_per_h,
                          tuple(int(c) for c in counts), held_tier(tier, final_tier, tiers),
                          slow_session(counts, first_minute, target_fps))


@dataclass(frozen=True)
class InstallEvidence:
    sessions: int = 0
    on_target_sessions: int = 0
    slow_frames: int = 0
    frames: int = 0
    drains: tuple[float, ...] = ()
    histogram: tuple[int, ...] = field(default=(0,) * BUCKETS)
    held_sessions: int = 0
    slow_sessions: int = 0
    judged_sessions: int = 0  # judged for slow sessions

    def add(self, s: SessionOutcome, max_sessions: int) -> InstallEvidence:
        """This install with one more session (unchanged once it has `max_sessions`)."""
        if self.sessions >= max_sessions:
            return self
        drains = self.drains if s.drain_pct_per_h is None else (*self.drains, float(s.drain_pct_per_h))
        return replace(self, sessions=self.sessions + 1,
                       on_target_sessions=self.on_target_sessions + int(s.on_target),
                       slow_frames=self.slow_frames + s.slow_frames, frames=self.frames + s.frames,
                       drains=drains,
                       histogram=tuple(a + b for a, b in zip(self.histogram, s.histogram, strict=True)),
                       held_sessions=self.held_sessions + int(s.held_tier),
                       slow_sessions=self.slow_sessions + int(bool(s.slow_session)),
                       judged_sessions=self.judged_sessions + int(s.slow_session is not None))

    @property
    def on_target(self) -> bool:
        return 2 * self.on_target_sessions >= self.sessions

    @property
    def held_tier(self) -> bool:
        return 2 * self.held_sessions >= self.sessions

    @property
    def on_target_share(self) -> float:
        """Its share of sessions on target: what the rollout compares (see the module's docstring)."""
        return self.on_target_sessions / self.sessions if self.sessions else math.nan

    @property
    def held_share(self) -> float:
        return self.held_sessions / self.sessions if self.sessions else math.nan

    @property
    def slow_session_share(self) -> float:
        return self.slow_sessions / self.judged_sessions if self.judged_sessions else math.nan

    @property
    def slow_share(self) -> float:
        return self.slow_frames / self.frames if self.frames else math.nan

    @property
    def drain(self) -> float:
        return float(np.median(self.drains)) if self.drains else math.nan


def tenure_weight(days: int, sessions: int, full_days: float, full_sessions: int) -> float:
    """What one install counts for in a rollout's evidence: its days seen before the start over
    `full_days`, times its sessions over `full_sessions`, each capped at 1 (an install of a
    rollout from before tenure was recorded, days < 0: 1)."""
    if days < 0:
        return 1.0
    return min(1.0, days / full_days) * min(1.0, sessions / full_sessions)


@dataclass(frozen=True)
class ArmSample:
    """One arm: one entry per install, with its tenure weight (`tenure_weight`; every statistic
    is weighted by it). `on_target` and `held_tier` hold each install's share of sessions (booleans
    are accepted: installs of one session each). `histogram` sums each install's frame-time
    *shares*, weighted, so the arm's merged histogram weighs installs by tenure, never by play (a
    heavy player is still one install)."""

    on_target: np.ndarray
    slow_share: np.ndarray
    drain: np.ndarray
    histogram: np.ndarray
    held_tier: np.ndarray | None = None  # None: as on_target (a sample made before it was counted)
    slow_session: np.ndarray | None = None  # per install, its share of slow sessions; None: none judged

    def __post_init__(self) -> None:
        if self.held_tier is None:
            object.__setattr__(self, "held_tier", np.asarray(self.on_target, dtype=float).copy())
        if self.slow_session is None:
            object.__setattr__(self, "slow_session", np.full(len(self.on_target), np.nan))
    weight: np.ndarray | None = None  # None: every install counts 1

    @property
    def n(self) -> int:
        return len(self.on_target)

    @property
    def weights(self) -> np.ndarray:
        return np.ones(self.n) if self.weight is None else self.weight

    @property
    def n_eff(self) -> float:
        """Kish's effective number of installs, (sum w)^2 / sum w^2: n when the weights are equal."""
        w = self.weights
        sq = float(np.square(w).sum())
        return float(w.sum()) ** 2 / sq if sq > 0 else 0.0

    @property
    def tenure(self) -> float:
        """The mean weight of its installs (1: every one seen long enough before the start)."""
        return float(self.weights.mean()) if self.n else 0.0

    @classmethod
    def of(cls, installs: Iterable[InstallEvidence], weights: Iterable[float] | None = None) -> ArmSample:
        pairs = (list(zip(installs, weights, strict=True)) if weights is not None
                 else [(i, 1.0) for i in installs])
        pairs = [(i, w) for i, w in pairs if i.sessions > 0 and w > 0]
        hist = np.zeros(BUCKETS)
        for i, w in pairs:
            if i.frames:
                hist += w * np.asarray(i.histogram, dtype=float) / i.frames
        rows = [i for i, _ in pairs]
        return cls(np.array([i.on_target_share for i in rows], dtype=float),
                   np.array([i.slow_share for i in rows], dtype=float),
                   np.array([i.drain for i in rows], dtype=float), hist,
                   np.array([i.held_share for i in rows], dtype=float),
                   np.array([i.slow_session_share for i in rows], dtype=float),
                   None if weights is None else np.array([w for _, w in pairs], dtype=float))

    def p90_ms(self) -> float | None:
        return quantile(FRAME_TIME_EDGES_MS, [float(x) for x in self.histogram], 0.9)  # type: ignore[list-item]
