"""The decision at one policy run: promote (next ramp stage), revert, or keep collecting, with the
statistics behind it. The plan (`service.rollouts.plan`) says what each error costs; this module
only applies it. Every metric compares per-install values of the two arms (`evidence`):

- primary, on-target share of installs: two-proportion z test (harm: the canary's share is lower);
- guardrail, slow-frame share: Yuen's trimmed-mean test against `slow_frames_tolerance`;
- guardrail, battery drain (%/h): Yuen's trimmed-mean test against `drain_tolerance_pct_per_h`
  (and against 0 for the improvement a step down must show).

Each statistic is compared with its group-sequential boundary at this look (`sequential`); the
interval reported is the repeated confidence interval at the same level (effect +- boundary x se),
which holds at every look at once; the p-value is the nominal fixed-sample one, for reference.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import asdict, dataclass
from typing import Literal

import numpy as np

from service.rollouts.evidence import ArmSample
from service.rollouts.plan import Direction, RolloutPlan
from service.rollouts.sequential import boundaries, nominal_p
from service.rollouts.stats import Difference, proportions, trimmed

Action = Literal["promote", "revert", "collect"]


def _finite(x: float) -> float | None:
    return float(x) if math.isfinite(x) else None


@dataclass(frozen=True)
class MetricResult:
    name: str
    role: Literal["primary", "guardrail"]
    test: str
    control: float
    canary: float
    effect: float  # canary - control
    ci_low: float | None  # repeated confidence interval of the effect (None: unbounded at this look)
    ci_high: float | None
    tolerance: float  # harm beyond this counts (0 for the primary metric)
    z_harm: float  # > 0: the canary is worse (beyond the tolerance)
    boundary_harm: float
    p_harm: float
    z_promote: float  # the statistic that promotes: non-inferiority (step up), improvement (down)
    boundary_promote: float
    verdict: str

    @property
    def harmful(self) -> bool:
        return self.z_harm >= self.boundary_harm

    @property
    def promotes(self) -> bool:
        return self.z_promote >= self.boundary_promote

    def summary(self) -> str:
        ci = ("" if self.ci_low is None or self.ci_high is None
              else f" [{self.ci_low:+.4g}, {self.ci_high:+.4g}]")
        return (f"{self.name} {self.control:.4g} -> {self.canary:.4g} ({self.effect:+.4g}{ci}, "
                f"z {self.z_harm:+.2f} vs {self.boundary_harm:.2f}, p {self.p_harm:.3g})")


@dataclass(frozen=True)
class Look:
    index: int  # 1-based
    info_fraction: float
    final: bool
    installs_control: int
    installs_canary: int


@dataclass(frozen=True)
class RolloutDecision:
    action: Action
    share_from: float
    share_to: float
    reason: str
    look: Look | None = None
    metrics: tuple[MetricResult, ...] = ()
    frame_time_p90_ms: tuple[float | None, float | None] = (None, None)  # control, canary

    def to_json(self) -> dict:
        d = asdict(self)
        for m in d["metrics"]:
            for k, v in m.items():
                if isinstance(v, float) and not math.isfinite(v):
                    m[k] = None  # JSON has no infinity: an unbounded boundary or statistic
        return d


def information(n_control: int, n_canary: int, horizon: int) -> float:
    """Information fraction: balanced-equivalent installs per arm over the horizon, capped at 1 and
    recorded to 0.01 (install counts only approximate the information, and the boundaries of nearby
    fractions agree to the third decimal; rounding lets one computation serve many rollouts)."""
    if n_control <= 0 or n_canary <= 0:
        return 0.0
    t = 2.0 * n_control * n_canary / (n_control + n_canary) / horizon
    return min(max(round(t, 2), 0.01), 1.0)


def _due(plan: RolloutPlan, t: float, looks_taken: Sequence[float]) -> bool:
    last = looks_taken[-1] if looks_taken else 0.0
    return any(last < f <= t + 1e-12 for f in plan.looks)


def _metric(name: str, role: Literal["primary", "guardrail"], test: str, d: Difference, tol: float,
            worse: int, b_harm: float, promote_z: float, b_promote: float, null_se: bool,
            promote_label: str) -> MetricResult:
    """`worse` = +1 when a larger value is worse (slow frames, drain), -1 when smaller (on target)."""
    z_h = worse * d.z(shift=worse * tol, null_se=null_se) + 0.0  # no "-0"
    half = d.t_quantile(b_harm) * d.se
    lo, hi = (d.effect - half, d.effect + half) if math.isfinite(half) else (math.nan, math.nan)
    if z_h >= b_harm:
        verdict = "worse" + (f" than the tolerance {tol:g}" if tol else "")
    elif promote_z >= b_promote:
        verdict = promote_label
    else:
        verdict = "no decision yet"
    return MetricResult(name, role, test, d.control, d.canary, d.effect, _finite(lo), _finite(hi), tol,
                        z_h, b_harm, nominal_p(z_h), promote_z, b_promote, verdict)


def evaluate(plan: RolloutPlan, direction: Direction, share: float, control: ArmSample,
             canary: ArmSample, looks_taken: Sequence[float], days: float) -> RolloutDecision:
    """The decision now. `looks_taken`: information fractions of the looks already taken (the
    caller appends `decision.look.info_fraction` whenever a look is returned); `days` since start."""
    n0, n1 = control.n, canary.n
    deadline = days >= plan.max_days
    nxt = plan.next_share(share)
    if min(n0, n1) < plan.min_installs_per_arm:
        if deadline:
            return RolloutDecision("revert", share, 0.0,
                                   f"inconclusive at the deadline ({plan.max_days:g} days): {n0} control "
                                   f"and {n1} canary installs, the plan needs {plan.min_installs_per_arm} "
                                   "per arm; the change is not applied")
        return RolloutDecision("collect", share, share,
                               f"collecting: {n0} control and {n1} canary installs, the first look "
                               f"needs {plan.min_installs_per_arm} per arm")
    t = information(n0, n1, plan.horizon_installs)
    last = looks_taken[-1] if looks_taken else 0.0
    if not (deadline or t >= 1.0 or _due(plan, t, looks_taken)):
        upcoming = next(f for f in plan.looks if f > last)
        return RolloutDecision("collect", share, share,
                               f"collecting: information {t:.2f}, next look at {upcoming:g}")
    final = deadline or t >= 1.0
    t = round(min(max(t, last + 0.01), 1.0), 2)  # a deadline without new installs still gets a look
    fr = [*looks_taken, t]
    a = plan.alpha

    def b(level: float) -> float:
        return boundaries(fr, level, plan.spending, final=final)[-1]

    up = direction == "up"
    on = proportions(int(control.on_target.sum()), n0, int(canary.on_target.sum()), n1)
    slow = trimmed(control.slow_share, canary.slow_share, plan.trim)
    # drain needs sessions long enough for a battery gauge, off the charger: it may be missing
    with_drain = min(int(np.count_nonzero(~np.isnan(x.drain))) for x in (control, canary))
    drain = trimmed(control.drain, canary.drain, plan.trim) if with_drain >= plan.min_installs_per_arm else None
    b_p = b(a)
    label = "shown within its margin" if up else "improved"
    metrics = (
        _metric("on_target_share", "primary", "two-proportion z (installs)", on, 0.0, -1, b(a / 2),
                on.z(shift=-plan.on_target_margin) if up else on.z(null_se=True),
                b_p if up else b(a / 2), null_se=True, promote_label=label),
        _metric("slow_frame_share", "guardrail", f"Yuen {plan.trim:.0%} trimmed means", slow,
                plan.slow_frames_tolerance, +1, b(a / 4),
                -slow.z(shift=plan.slow_frames_tolerance) if up else -math.inf, b_p, null_se=False,
                promote_label=label),
    ) + (() if drain is None else (
        _metric("drain_pct_per_h", "guardrail", f"Yuen {plan.trim:.0%} trimmed means", drain,
                plan.drain_tolerance_pct_per_h, +1, b(a / 4),
                -drain.z(shift=plan.drain_tolerance_pct_per_h) if up else -drain.z(),
                b_p if up else b(a / 2), null_se=False, promote_label=label),))
    look = Look(len(fr), t, final, n0, n1)
    p90 = (control.p90_ms(), canary.p90_ms())
    harm = [m for m in metrics if m.harmful]
    at = f"look {look.index} (information {t:.2f}{', final' if final else ''}, {n0}/{n1} installs)"
    if harm:
        return RolloutDecision("revert", share, 0.0, f"revert at {at}: "
                               + "; ".join(m.summary() for m in harm), look, metrics, p90)
    if up:
        if final:
            return RolloutDecision("promote", share, 1.0, f"promote at {at}: no harm shown by the "
                                   + ("horizon" if t >= 1.0 else "deadline"), look, metrics, p90)
        if drain is not None and all(m.promotes for m in metrics):
            return RolloutDecision("promote", share, nxt, f"promote to {nxt:.0%} at {at}: every metric "
                                   "shown within its margin", look, metrics, p90)
    else:
        better = [m for m in metrics if m.promotes]
        if better:
            return RolloutDecision("promote", share, 1.0 if final else nxt,
                                   f"promote to {1.0 if final else nxt:.0%} at {at}: improved "
                                   + "; ".join(m.summary() for m in better), look, metrics, p90)
        if final:
            return RolloutDecision("revert", share, 0.0, f"revert at {at}: the step down showed no "
                                   "improvement, the higher quality stays", look, metrics, p90)
    return RolloutDecision("collect", share, share, f"collecting after {at}: no boundary crossed",
                           look, metrics, p90)
