"""The decision at one policy run: promote (next ramp stage), revert, or keep collecting, with the
statistics behind it. The plan (`service.rollouts.plan`) says what each error costs; this module
only applies it. Every metric compares per-install values of the two arms (`evidence`):

- primary, share of sessions that held the tier served (`held_tier_share`), each install one unit
  (its own share of sessions: `evidence`): two-proportion z test on the installs' mean share
  (harm: the canary's share is lower);
- guardrail, share of installs on target (`on_target_share`): the same test;
- guardrail, slow-frame share: Yuen's trimmed-mean test against `slow_frames_tolerance` (and
  against a saving of as much for the improvement a step down may show);
- guardrail, Android vitals' slow sessions (each install's share of slow sessions): Yuen's test
  against `slow_sessions_tolerance`; clients that do not report their first minute apart give it
  no value in either arm, and it is then left out (said in the reason) rather than missing;
- guardrail, battery drain (%/h): Yuen's trimmed-mean test against `drain_tolerance_pct_per_h`
  (and against a saving of `drain_gain_pct_per_h` for the improvement a step down must show).
The names are the dashboard's (`contracts.session_metrics`): the same words for the same sessions.

Each statistic is compared with its group-sequential boundary at this look (`sequential`); the
interval reported is the repeated confidence interval at the same level (effect +- boundary x se),
which holds at every look at once; the p-values (of the harm test and of the promotion test) are
the nominal fixed-sample ones, for reference. A decision's reason quotes the statistic behind it:
the harm test for a revert, the promotion test for a ramp on shown margins or improvement, and
both for a stage that ends with no harm shown.

A look is due when a planned fraction (`RolloutPlan.look_fractions`) up to the stage's end has
passed; the stage's end itself (its closing look) waits until the stage has run `min_days` and
every guardrail has evidence, except at the deadline.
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
from service.rollouts.stats import Difference, kish, weighted_proportions, weighted_trimmed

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
    # the statistic that promotes: non-inferiority (step up), improvement (down); NaN where the
    # metric promotes nothing (slow sessions of a step down: a guardrail, never the gain it is for;
    # a drain saving beyond the GPU's power model)
    z_promote: float
    boundary_promote: float
    p_promote: float
    verdict: str

    @property
    def harmful(self) -> bool:
        return self.z_harm >= self.boundary_harm

    @property
    def promotes(self) -> bool:
        return self.z_promote >= self.boundary_promote

    def summary(self, side: Literal["harm", "promote", "both"] | None = None) -> str:
        """The metric with the statistic behind its verdict (`side`: which test to quote; by
        default the one its verdict came from, both when neither boundary was crossed)."""
        side = side or ("harm" if self.harmful else "promote" if self.promotes else "both")
        ci = ("" if self.ci_low is None or self.ci_high is None
              else f" [{self.ci_low:+.4g}, {self.ci_high:+.4g}]")
        tests = []
        if side in ("harm", "both"):
            tests.append(f"harm z {_z(self.z_harm)} vs {_z(self.boundary_harm, False)}, p {self.p_harm:.3g}")
        if side in ("promote", "both") and math.isnan(self.z_promote):
            tests.append("no promote test for this step")
        elif side in ("promote", "both"):
            tests.append(f"promote z {_z(self.z_promote)} vs {_z(self.boundary_promote, False)}, "
                         f"p {self.p_promote:.3g}")
        return (f"{self.name} {self.control:.4g} -> {self.canary:.4g} ({self.effect:+.4g}{ci}; "
                + "; ".join(tests) + ")")


def _z(x: float, sign: bool = True) -> str:
    if not math.isfinite(x):
        return ("+" if sign else "") + "inf" if x > 0 else "-inf"
    return f"{x:+.2f}" if sign else f"{x:.2f}"


@dataclass(frozen=True)
class Look:
    index: int  # 1-based
    info_fraction: float
    final: bool
    installs_control: int
    installs_canary: int
    stage: int = 1  # the ramp stage it judged (1-based)
    tenure: float = 1.0  # the mean tenure weight of the installs it judged (both arms)


@dataclass(frozen=True)
class RolloutDecision:
    action: Action
    share_from: float
    share_to: float
    reason: str
    look: Look | None = None
    metrics: tuple[MetricResult, ...] = ()
    frame_time_p90_ms: tuple[float | None, float | None] = (None, None)  # control, canary
    missing: tuple[str, ...] = ()  # guardrails without evidence at this look

    def to_json(self) -> dict:
        d = asdict(self)
        for m in d["metrics"]:
            for k, v in m.items():
                if isinstance(v, float) and not math.isfinite(v):
                    m[k] = None  # JSON has no infinity: an unbounded boundary or statistic
        return d


def information(n_control: float, n_canary: float, horizon: int) -> float:
    """Information fraction: balanced-equivalent installs per arm over the horizon, capped at 1 and
    recorded to 0.01 (install counts only approximate the information, and the boundaries of nearby
    fractions agree to the third decimal; rounding lets one computation serve many rollouts)."""
    if n_control <= 0 or n_canary <= 0:
        return 0.0
    t = 2.0 * n_control * n_canary / (n_control + n_canary) / horizon
    return min(max(round(t, 2), 0.01), 1.0)


def _metric(name: str, role: Literal["primary", "guardrail"], test: str, d: Difference, tol: float,
            worse: int, b_harm: float, promote_z: float, b_promote: float, null_se: bool,
            promote_label: str, feasible: tuple[float, float] | None = None) -> MetricResult:
    """`worse` = +1 when a larger value is worse (slow frames, drain), -1 when smaller (on target).
    `feasible`: the range the effect can take, which the interval is clamped to."""
    z_h = worse * d.z(shift=worse * tol, null_se=null_se) + 0.0  # no "-0"
    half = d.t_quantile(b_harm) * d.se
    lo, hi = (d.effect - half, d.effect + half) if math.isfinite(half) else (math.nan, math.nan)
    if feasible is not None and math.isfinite(half):
        lo, hi = max(lo, feasible[0]), min(hi, feasible[1])
    if z_h >= b_harm:
        verdict = "worse" + (f" than the tolerance {tol:g}" if tol else "")
    elif promote_z >= b_promote:
        verdict = promote_label
    else:
        verdict = "no decision yet"
    return MetricResult(name, role, test, d.control, d.canary, d.effect, _finite(lo), _finite(hi), tol,
                        z_h, b_harm, nominal_p(z_h), promote_z + 0.0, b_promote, nominal_p(promote_z), verdict)


GUARDRAILS = 4  # on target, slow frames, slow sessions, drain: they share half the harm budget evenly
IMPROVEMENTS = 4  # a step down's improvement: held the tier, on target, fewer slow frames, or a drain saving


def _with_values(x: np.ndarray) -> int:
    return int(np.count_nonzero(~np.isnan(x)))


DRAIN_MODEL_SLACK = 1.5  # a drain saving up to this x the power model's counts (model error, gauges)


def evaluate(plan: RolloutPlan, direction: Direction, share: float, control: ArmSample,
             canary: ArmSample, looks_taken: Sequence[float], days: float,
             stage_days: float | None = None, drain_gain_max: float = math.inf) -> RolloutDecision:
    """The decision now. `looks_taken`: information fractions of the looks already taken (the
    caller appends `decision.look.info_fraction` whenever a look is returned); `days` since the
    start; `stage_days` since the canary got `share` (default `days`: the first stage).
    `drain_gain_max`: the most battery (%/h) the step down can save by the GPU's power model; a
    step down promoted for its drain alone must show a saving consistent with it (at most
    `DRAIN_MODEL_SLACK` x): a larger one is a claim no GPU makes good (invented installs claiming
    8 %/h promoted a step down that saves nothing)."""
    n0, n1 = control.n, canary.n
    stage_days = days if stage_days is None else stage_days
    deadline = days >= plan.max_days
    stage = plan.stage(share)
    last_stage = stage == plan.stages
    end = plan.stage_end(stage)
    nxt = plan.next_share(share)
    need = plan.min_installs_per_arm
    if min(n0, n1) < need:
        if deadline:
            return RolloutDecision("revert", share, 0.0,
                                   f"inconclusive at the deadline ({plan.max_days:g} days): {n0} control "
                                   f"and {n1} canary installs, the plan needs {need} "
                                   "per arm; the change is not applied")
        return RolloutDecision("collect", share, share,
                               f"collecting: {n0} control and {n1} canary installs, the first look "
                               f"needs {need} per arm")
    # installs weighed by tenure: the information is that of Kish's effective numbers
    t_obs = information(kish(control.weights), kish(canary.weights), plan.horizon_installs)
    last = looks_taken[-1] if looks_taken else 0.0
    # guardrails need installs with a value: drain needs sessions long enough for a battery gauge,
    # off the charger, and may be missing
    counts = {"slow_frame_share": (_with_values(control.slow_share), _with_values(canary.slow_share)),
              "slow_session_share": (_with_values(control.slow_session), _with_values(canary.slow_session)),
              "drain_pct_per_h": (_with_values(control.drain), _with_values(canary.drain))}
    # slow sessions need clients that report their first minute apart: none in either arm is a
    # fleet of older clients, left out (not missing, which would hold every rollout to its deadline)
    unreported = counts["slow_session_share"] == (0, 0)
    missing = tuple(k for k, (a, b) in counts.items() if min(a, b) < need
                    and not (k == "slow_session_share" and unreported))
    matured = stage_days >= plan.min_days - 1e-9
    ending = t_obs >= end - 1e-12 or days >= plan.stage_deadline(stage)
    inside = [f for f in plan.look_fractions if last + 1e-12 < f < end - 1e-12 and f <= t_obs + 1e-12]
    if deadline:
        kind = "deadline"
        t = round(min(max(t_obs, last + 0.01), 1.0), 2)  # a deadline without new installs still gets a look
    elif ending and matured and not missing and end > last + 1e-12:
        kind = "end"  # the stage's closing look
        t = end if t_obs >= end - 1e-12 else round(min(max(t_obs, last + 0.01), end), 2)
    elif inside:
        kind = "inside"  # a look within the stage: may revert, or promote on shown margins
        t = t_obs if t_obs < end - 1e-12 else inside[-1]
    else:
        why = []
        if not matured:
            why.append(f"stage {stage} has run {stage_days:.2f} of its {plan.min_days:g} days")
        why += [f"{m}: no evidence ({counts[m][0]} control / {counts[m][1]} canary installs with a value, "
                f"the plan needs {need} per arm)" for m in missing]
        upcoming = next((f for f in plan.look_fractions if f > last + 1e-12), 1.0)
        return RolloutDecision("collect", share, share, f"collecting: information {t_obs:.2f}, next look at "
                               f"{min(upcoming, end):g}" + (f"; {'; '.join(why)}" if why and ending else ""),
                               missing=missing)
    if t <= last + 1e-12:  # every fraction spent (cannot happen by the rules above: a safe stop)
        return RolloutDecision("revert", share, 0.0, f"no information left to look at (last look at {last:g})")
    final = kind == "deadline" or (kind == "end" and last_stage)
    fr = [*looks_taken, t]
    a = plan.alpha

    def b(level: float) -> float:
        return boundaries(fr, level, plan.spending, final=final)[-1]

    up = direction == "up"
    held = weighted_proportions(control.held_tier, control.weight, canary.held_tier, canary.weight)
    on = weighted_proportions(control.on_target, control.weight, canary.on_target, canary.weight)
    b_p = b(a)
    b_guard = b(a / (2 * GUARDRAILS))
    b_better = b(a / IMPROVEMENTS)
    label = "shown within its margin" if up else "improved"

    def of_installs(name: str, role: Literal["primary", "guardrail"], d: Difference,
                    b_harm: float) -> MetricResult:
        return _metric(name, role, "two-proportion z (installs' session shares)", d, 0.0, -1, b_harm,
                       d.z(shift=-plan.on_target_margin) if up else d.z(null_se=True),
                       b_p if up else b_better, null_se=True, promote_label=label,
                       # a normal interval of a difference of shares can reach past what the canary's
                       # share (0 to 1) allows; the control's is observed: it lies in [-p0, 1 - p0]
                       feasible=(-d.control, 1.0 - d.control))

    metrics = [of_installs("held_tier_share", "primary", held, b(a / 2)),
               of_installs("on_target_share", "guardrail", on, b_guard)]
    if "slow_frame_share" not in missing:
        slow = weighted_trimmed(control.slow_share, canary.slow_share, plan.trim, control.weight, canary.weight)
        # a step down may promote for fewer slow frames, by more than the tolerance (a saving of
        # a few frames in a thousand is not worth the quality given up), as for on target
        metrics.append(_metric("slow_frame_share", "guardrail", f"Yuen {plan.trim:.0%} trimmed means", slow,
                               plan.slow_frames_tolerance, +1, b_guard,
                               -slow.z(shift=plan.slow_frames_tolerance) if up
                               else -slow.z(shift=-plan.slow_frames_tolerance),
                               b_p if up else b_better, null_se=False, promote_label=label))
    if "slow_session_share" not in missing and not unreported:
        assert control.slow_session is not None and canary.slow_session is not None
        vit = weighted_trimmed(control.slow_session, canary.slow_session, plan.trim, control.weight,
                               canary.weight)
        metrics.append(_metric("slow_session_share", "guardrail", f"Yuen {plan.trim:.0%} trimmed means", vit,
                               plan.slow_sessions_tolerance, +1, b_guard,
                               -vit.z(shift=plan.slow_sessions_tolerance) if up else math.nan, b_p,
                               null_se=False, promote_label=label))
    notes = ""
    if "drain_pct_per_h" not in missing:
        drain = weighted_trimmed(control.drain, canary.drain, plan.trim, control.weight, canary.weight)
        credible = up or -drain.effect <= DRAIN_MODEL_SLACK * drain_gain_max
        if not credible:
            notes = (f"; drain saving {-drain.effect:.3g} %/h is beyond what the GPU's power model allows "
                     f"this step ({drain_gain_max:.3g} %/h): it promotes nothing")
        metrics.append(_metric("drain_pct_per_h", "guardrail", f"Yuen {plan.trim:.0%} trimmed means", drain,
                               plan.drain_tolerance_pct_per_h, +1, b_guard,
                               -drain.z(shift=plan.drain_tolerance_pct_per_h) if up
                               else -drain.z(shift=-plan.drain_gain_pct_per_h) if credible else math.nan,
                               b_p if up else b_better, null_se=False, promote_label=label))
    tenure = float(np.concatenate([control.weights, canary.weights]).mean())
    look = Look(len(fr), t, final, n0, n1, stage, round(tenure, 3))
    p90 = (control.p90_ms(), canary.p90_ms())
    where = {"deadline": "the deadline", "end": f"the end of stage {stage}", "inside": f"stage {stage}"}[kind]
    at = (f"look {look.index} ({where}, information {t:.2f}{', final' if final else ''}, "
          f"{n0}/{n1} installs)")
    no_ev = "".join(f"; {m.split('_')[0]}: no evidence ({counts[m][0]}/{counts[m][1]} installs with a value, "
                    f"{need} needed)" for m in missing)
    if unreported:
        no_ev += "; slow sessions: not reported (no install's client carries its first minute apart)"

    def decision(action: Action, to: float, reason: str) -> RolloutDecision:
        return RolloutDecision(action, share, to, reason + no_ev + notes, look, tuple(metrics), p90, missing)

    harm = [m for m in metrics if m.harmful]
    if harm:
        return decision("revert", 0.0, f"revert at {at}: " + "; ".join(m.summary("harm") for m in harm))
    # at the deadline nothing more will come: a change is applied only from the last stage, with
    # evidence on every guardrail
    blocked = None if kind != "deadline" else (
        "guardrails without evidence cannot let it through" if missing
        else None if last_stage else f"the ramp had reached only stage {stage} of {plan.stages}")
    if up:
        if kind in ("end", "deadline"):
            if blocked:
                return decision("revert", 0.0, f"revert at {at}: no harm shown, but {blocked}; the "
                                "change is not applied: " + "; ".join(m.summary("both") for m in metrics))
            return decision("promote", nxt, f"promote to {nxt:.0%} at {at}: no harm shown: "
                            + "; ".join(m.summary("both") for m in metrics))
        if matured and not missing and all(m.promotes for m in metrics):
            return decision("promote", nxt, f"promote to {nxt:.0%} at {at}: every metric shown within its "
                            "margin: " + "; ".join(m.summary("promote") for m in metrics))
    else:
        better = [m for m in metrics if m.promotes]
        if better and matured and not missing and not blocked:
            return decision("promote", nxt, f"promote to {nxt:.0%} at {at}: improved "
                            + "; ".join(m.summary("promote") for m in better))
        if kind in ("end", "deadline"):
            why = (f"improved, but {blocked}" if better and blocked else
                   f"the step down showed no improvement by {where}, the higher quality stays")
            return decision("revert", 0.0, f"revert at {at}: {why}: "
                            + "; ".join(m.summary("promote") for m in metrics))
    wait = "" if matured else f"; stage {stage} has run {stage_days:.2f} of its {plan.min_days:g} days"
    return decision("collect", share, f"collecting after {at}: no boundary crossed{wait}")
