"""The pre-registered plan of a rollout: fixed when the rollout starts, stored with it, and the only
thing its decisions are judged by (no one tunes a threshold after seeing the data).

Errors it bounds (one-sided, each at most `alpha`):
- a false revert of a harmless change: the harm family is Bonferroni-split, the primary metric
  (share of installs that held the tier served) gets alpha/2 and each of the four guardrails
  (on-target share of installs, slow-frame share, slow-session share, battery drain) alpha/8, every
  one a group-sequential test with the plan's alpha spending over the looks;
- a false promotion of a step *down* (quality given up for nothing): it needs an improvement in
  held-the-tier or on-target share, fewer slow frames by more than `slow_frames_tolerance`, or a
  drain saving of more than `drain_gain_pct_per_h` that the GPU's power model allows (the drain
  is the server's, from the session's battery levels and duration, never a client's figure),
  alpha/4 each;
- an early promotion of a step *up* that is worse than the margins: every metric must be shown
  within its margin (an intersection-union test: each at alpha).
A step up that shows no harm by the end of its stage is ramped to the next one, and to everyone
from the last: that is the change the policy asked for, and the evidence had its chance to object.
A guardrail without evidence (too few installs report a drain: short or charging sessions) cannot
object, so it cannot let a change through either: a stage does not end until every guardrail has
`min_installs_per_arm` installs per arm, and at the deadline such a rollout is reverted, its
decision saying "drain: no evidence" (reverted rather than held for an admin: a held canary keeps
playing a setting nobody judged, and the GPU stays locked to the policy).

Stages: the ramp's S stages short of 100 % share the horizon and the deadline. Stage i (1..S) ends
at information i/S (its closing look; the last one, at 1, is the final look that spends the rest of
alpha) or, with fewer installs, at day i x max_days / S; it never ends before it has run `min_days`
(heat and battery effects take more than a first short session to show), and so every stage has at
least one look of its own. Each stage's range of information also gets a look strictly inside it
(the planned `looks` there, else its midpoint), so that a harmful change is seen before the stage's
`min_days` are up. Information beyond the stage's end is recorded as the end: a look then claims
less information than it has, which only makes it conservative (the looks are more correlated than
the boundaries assume; by Slepian's inequality the chance of crossing any of them can only fall).

Spending: Pocock type by default. A rollout is a safety watch more than an efficacy trial: a
harmful change should be reverted at the first look that can see it. O'Brien-Fleming keeps its
power for the horizon, and a small fleet that never reaches the horizon then waits for a stage's
end or the deadline (with the stages' own looks, bench/rollouts.py reverts a tier too high for
adreno-330 on 400 installs after a median of 2 days with either, 17 of 17 each).

Information: a two-sample comparison with n_control and n_canary installs carries as much as a
balanced one with n = 2 n_control n_canary / (n_control + n_canary) installs per arm; the fraction
is n / `horizon_installs` (1 at the horizon). Looks are taken when the fraction passes each of
`looks` and the stage ends (`look_fractions`; a fixed-horizon test with one stage is `looks = (1.0,)`
and `ramp = (x, 1.0)`) and once more at the deadline.
"""

from __future__ import annotations

import itertools
from typing import Literal, Self

from pydantic import BaseModel, ConfigDict, Field, model_validator

from service.rollouts.sequential import Spending


class RolloutPlan(BaseModel):
    model_config = ConfigDict(frozen=True, extra="forbid", allow_inf_nan=False)

    ramp: tuple[float, ...] = Field(
        (0.10, 0.50, 1.0), max_length=10,
        description="canary share of each stage: the first is the canary, the last 1")
    control_evidence_share: float = Field(
        0.5, gt=0.0, le=0.9,
        description="share of installs (by hash, never canary before 100 %) whose sessions are the control")
    alpha: float = Field(0.05, gt=0.0, lt=0.5, description="error budget of each decision (one-sided)")
    spending: Spending = Field("pocock", description="alpha spending function over the looks")
    looks: tuple[float, ...] = Field((0.25, 0.5, 0.75, 1.0), max_length=20,
                                     description="information fractions of the planned looks")
    horizon_installs: int = Field(200, ge=2, le=10**8,
                                  description="balanced-equivalent installs per arm at t = 1")
    min_installs_per_arm: int = Field(20, ge=2, le=10**6, description="no look before each arm has this many")
    max_days: float = Field(14.0, gt=0.0, le=3650.0,
                            description="the deadline: a final look, whatever the installs")
    min_days: float = Field(
        1.0, ge=0.0, le=365.0,
        description="days each stage runs at least before it is promoted (a revert needs no wait): "
                    "heat and battery effects take longer than a first short session to show")
    on_target_margin: float = Field(
        0.05, gt=0.0, lt=1.0, description="share of installs (that held the tier served, or on target) a step "
        "up may lose and still promote early")
    slow_frames_tolerance: float = Field(
        0.01, gt=0.0, lt=1.0, description="slow-frame share (of frames) a change may add")
    slow_sessions_tolerance: float = Field(
        0.02, gt=0.0, lt=1.0,
        description="share of an install's sessions slow (Android vitals) a change may add")
    drain_tolerance_pct_per_h: float = Field(
        3.0, gt=0.0, le=1000.0, description="battery drain (%/h) a change may add")
    drain_gain_pct_per_h: float = Field(
        1.0, ge=0.0, le=1000.0,
        description="battery drain (%/h) a step down must save for the saving to count as an improvement: "
                    "a smaller one (a fleet of thousands shows 0.1 %/h) is not worth the quality given up")
    trim: float = Field(0.2, ge=0.0, lt=0.5, description="trimmed share at each end (Yuen's test)")
    max_sessions_per_install: int = Field(
        16, ge=1, le=1000, description="sessions of one install that count (each install is one unit)")
    tenure_days: float = Field(
        7.0, gt=0.0, le=365.0,
        description="days an install must have been seen before the start to count in full: one seen for "
                    "fewer counts that share of an install (times the sessions' share), so invented "
                    "installs cost their inventor the days")
    tenure_sessions: int = Field(
        7, ge=1, le=10**4, description="sessions seen before the start to count in full (as tenure_days)")
    retry_tenure: float = Field(
        0.5, ge=0.0, le=1.0,
        description="a revert doubles the wait before its change is proposed again only when its look's "
                    "installs had at least this mean tenure weight (else a few new installs could block "
                    "a GPU's step for months)")
    max_installs_per_arm: int | None = Field(
        None, ge=2, le=10**7,
        description="installs whose evidence counts per arm, those with the lowest points of the keyed "
                    "sample hash (default 5 x horizon_installs): the decision needs no more than the horizon, "
                    "and every policy run reads them")

    @model_validator(mode="after")
    def _check(self) -> Self:
        r = self.ramp
        if not r or any(not 0.0 < x <= 1.0 for x in r) or any(b <= a for a, b in itertools.pairwise(r)):
            raise ValueError("ramp must be increasing shares in (0, 1]")
        if r[-1] != 1.0 or len(r) < 2:
            raise ValueError("ramp must start at the canary share and end at 1.0")
        if self.control_evidence_share > 1.0 - r[-2] + 1e-12:
            raise ValueError("control_evidence_share must not overlap the last stage before 100 % "
                             f"(at most {1.0 - r[-2]:g})")
        lk = self.looks
        if not lk or any(not 0.0 < x <= 1.0 for x in lk) or any(b <= a for a, b in itertools.pairwise(lk)):
            raise ValueError("looks must be increasing information fractions in (0, 1]")
        if lk[-1] != 1.0:
            raise ValueError("the last look must be at the horizon (1.0)")
        if self.horizon_installs < self.min_installs_per_arm:
            raise ValueError("horizon_installs must be at least min_installs_per_arm")
        if self.max_installs_per_arm is not None and self.max_installs_per_arm < self.horizon_installs:
            raise ValueError("max_installs_per_arm must be at least horizon_installs")
        if self.min_days * self.stages > self.max_days + 1e-9:
            raise ValueError(f"min_days x {self.stages} stages must fit in max_days ({self.max_days:g})")
        return self

    @property
    def stages(self) -> int:
        """Stages short of 100 % (each judged by its own looks)."""
        return len(self.ramp) - 1

    def stage(self, share: float) -> int:
        """The 1-based stage of canary share `share` (an admin may set a share between stages: it
        belongs to the stage it has reached)."""
        return max(1, min(sum(1 for x in self.ramp[:-1] if x <= share + 1e-12), self.stages))

    def stage_end(self, stage: int) -> float:
        """The information fraction at which `stage` ends (1 for the last)."""
        return round(stage / self.stages, 2)

    def stage_deadline(self, stage: int) -> float:
        """The day (since the start) by which `stage` ends with whatever installs it has."""
        return self.max_days * stage / self.stages

    @property
    def look_fractions(self) -> tuple[float, ...]:
        """The planned looks: `looks`, every stage's end, and a look inside each stage's range
        where `looks` has none there (its midpoint)."""
        out = set(self.looks)
        for i in range(1, self.stages + 1):
            lo, hi = self.stage_end(i - 1), self.stage_end(i)
            out.add(hi)
            if not any(lo < f < hi for f in out):
                out.add(round((lo + hi) / 2, 2))
        return tuple(sorted(out))

    @property
    def evidence_cap(self) -> int:
        """Installs per arm whose sessions count: a GPU with a million players fills an arm in
        minutes, and the evaluation reads every install of the rollout. First come is unbiased
        between the arms (both fill from the same players over the same hours, the hash deciding
        the arm); installs already in keep adding sessions up to max_sessions_per_install."""
        return self.max_installs_per_arm or 5 * self.horizon_installs

    @property
    def canary_share(self) -> float:
        return self.ramp[0]

    def next_share(self, share: float) -> float:
        return next((x for x in self.ramp if x > share + 1e-12), 1.0)


Direction = Literal["up", "down"]  # more quality (must not hurt) / less quality (must help)
