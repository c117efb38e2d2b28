"""A rollout's life in the service: started (by the policy or an admin), fed at ingest, judged at
every policy run, promoted stage by stage, reverted or aborted; and what the settings answer needs
to know of the running ones (`RolloutCache`). All reads and writes go through `service.store`.

- Every change the policy wants becomes a rollout (unless `FIDELITY_ROLLOUTS=false`: then it is
  applied at once and the history says so). An admin pin is a forced change: it skips rollouts,
  aborts the one running for its GPU and release, and the history says so.
- The canary's settings get their own settings version (recorded in the change history when the
  rollout starts), so reports say which arm they played and ingest accepts them as served.
- One rollout per GPU at a time, for one release (the one whose evidence asked for it) or for every
  release that plays the GPU's settings for every release (`*`, an admin's default); while it runs
  the policy leaves the GPU alone.
- A reverted (or aborted) change is not proposed again from the same settings version within
  `rollout_retry_s`: the evidence that sank it would only sink it again. Each further revert of
  the same step (GPU, release, tier) doubles that wait (`retry_after`).
- A stage ends no earlier than `RolloutPlan.min_days` after the canary got its share (the latest
  promotion in the rollout's decisions).
- Promotion to 100 % is a settings change like any other (a new version for everyone); its reason
  begins with the policy's own, so the policy's hysteresis still sees a step down as a step down.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, field
from datetime import UTC, datetime, timedelta

from sqlalchemy.exc import IntegrityError
from sqlalchemy.orm import Session

from device_profiles import get_profile
from service import store
from service.config import ServiceSettings
from service.ladder import TierLadder
from service.rollouts import assign
from service.rollouts.evaluate import RolloutDecision, evaluate
from service.rollouts.evidence import ArmSample, session_outcome, tenure_weight
from service.rollouts.plan import RolloutPlan
from service.rollouts.schemas import ArmOut, DecisionOut, RolloutOut
from service.rollouts.tables import RUNNING, Rollout
from service.store import rollouts as rstore
from service.tables import SettingsChange


class RolloutError(Exception):
    """A rollout that cannot be started or changed (the API answers 409 or 422 with the reason)."""

    def __init__(self, status: int, reason: str) -> None:
        super().__init__(reason)
        self.status = status
        self.reason = reason


@dataclass(frozen=True)
class Running:
    """What the settings answer needs of a running rollout."""

    id: int
    profile_id: str
    app_version: str
    control_version: int
    canary_tier: str
    canary_target_fps: int
    canary_version: int
    share: float
    arm_key: str | None  # the arm hash's secret (`assign`): never served


class RolloutCache:
    """The running rollouts, loaded with the settings cache (same session, same staleness)."""

    def __init__(self) -> None:
        self._by_gpu: dict[str, Running] = {}
        # per running rollout, the installs it may serve its canary to: fixed at its start, so read
        # once per rollout (bounded by one GPU's installs within the raw retention); None: a
        # rollout from before 0010, every install as before
        self._known: dict[int, frozenset[str] | None] = {}

    def load(self, s: Session) -> None:
        rows = rstore.running(s)
        self._by_gpu = {r.profile_id: Running(
            r.id, r.profile_id, r.app_version, r.control_version, r.canary_tier, r.canary_target_fps,
            r.canary_version, r.share, r.arm_key) for r in rows}
        ids = {r.id for r in rows}
        legacy = rstore.without_tenure(s, ids - set(self._known))
        known = {i: (None if i in legacy else rstore.known_installs(s, i)) for i in ids - set(self._known)}
        self._known = {i: v for i, v in {**self._known, **known}.items() if i in ids}

    def known(self, ro: Running, install_id: str | None) -> bool:
        """Whether `install_id` was known to the service when `ro` started (only those are served
        its canary; an install first seen during the rollout plays control and is not counted)."""
        if not install_id:
            return False
        ids = self._known.get(ro.id, frozenset())
        return ids is None or install_id in ids

    def lookup(self, cur: store.Current | None, app_version: str) -> Running | None:
        """The rollout that release `app_version` takes part in when it is served `cur` (None when
        pinned, or when the rollout no longer compares against the settings in force)."""
        if cur is None or cur.override:
            return None
        ro = self._by_gpu.get(cur.profile_id)
        if ro is None or ro.control_version != cur.version:
            return None
        return ro if ro.app_version in ("*", app_version) else None


def canary_settings(cur: store.Current, ro: Running) -> store.Current:
    return store.Current(cur.profile_id, cur.app_version, ro.canary_tier, ro.canary_target_fps,
                         ro.canary_version, "rollout", False, cur.changed_at)


def default_plan(cfg: ServiceSettings) -> RolloutPlan:
    return RolloutPlan.model_validate_json(cfg.rollout_plan) if cfg.rollout_plan else RolloutPlan()


def _now(now: datetime | None) -> datetime:
    return now or datetime.now(UTC)


def start(s: Session, cur: store.Current, release: str, tier: str, target_fps: int, ladder: TierLadder, *,
          source: str, reason: str, plan: RolloutPlan, now: datetime | None = None, arm_secret: str = ""
          ) -> tuple[Rollout, SettingsChange]:
    """A rollout of `tier` at `target_fps` against `cur`, the settings release `release` (or every
    release: `*`) is served now. Its arm key is drawn at random, or derived from `arm_secret`
    (`FIDELITY_ARM_SECRET`) when one is set."""
    now = _now(now)
    if tier not in ladder.names:
        raise RolloutError(422, f"unknown tier {tier!r}")
    if cur.override:
        raise RolloutError(409, f"{cur.profile_id} is pinned by an admin: unpin it before a rollout")
    if tier == cur.tier and target_fps == cur.target_fps:
        raise RolloutError(422, f"{cur.profile_id} already plays {tier} at {target_fps} FPS")
    if release == "*" and cur.app_version != "*":
        raise RolloutError(409, f"{cur.profile_id} has settings of its own for release {cur.app_version}")
    busy = rstore.running(s, [cur.profile_id], lock=True)
    if busy:
        raise RolloutError(409, f"rollout {busy[0].id} is already running for {cur.profile_id} "
                                "(one at a time per GPU)")
    up = (ladder.index(tier), target_fps) > (ladder.index(cur.tier), cur.target_fps)
    try:
        # a savepoint: a start that loses the race below leaves its caller's transaction usable
        # (the policy run goes on with the other GPUs)
        with s.begin_nested():
            ro, rec = rstore.create(s, profile_id=cur.profile_id, app_version=release,
                                    direction="up" if up else "down", share=plan.canary_share,
                                    control=(cur.tier, cur.target_fps, cur.version), canary=(tier, target_fps),
                                    plan=plan.model_dump(mode="json"), source=source, reason=reason, now=now,
                                    arm_secret=arm_secret)
            rstore.add_decision(s, ro, by=source, action="start", share_from=0.0, share_to=ro.share,
                                reason=f"{cur.tier} -> {tier} at {target_fps} FPS: {reason}",
                                statistics=None, now=now)
    except IntegrityError:
        # the database's one running rollout per GPU (migration 0008): another start committed
        # between the check above and this insert (PostgreSQL; SQLite's BEGIN IMMEDIATE serialises)
        raise RolloutError(409, f"another rollout was started for {cur.profile_id} at the same time "
                                "(one at a time per GPU)") from None
    return ro, rec


RETRY_DOUBLINGS = 6  # the back-off stops growing at 2^6 x rollout_retry_s (about a year at 7 days)
RETRY_LOOKBACK = 32  # reverted rollouts of one GPU read to count a change's reverts (bounded)


def retry_after(s: Session, profile_id: str, release: str, to_tier: str, retry_s: float) -> datetime | None:
    """When the policy may propose `to_tier` for (GPU, release) again: `retry_s` after its latest
    revert, doubled for each earlier revert of the same change (whatever the settings version).
    The policy and the rollout judge a step by different evidence (the policy by the share of
    installs that missed 1.3x the target, the rollout by a control group), so a step the rollout
    keeps reverting would otherwise come back every `retry_s`, forever."""
    reverted = [r for r in rstore.listing(s, "reverted", profile_id, None, RETRY_LOOKBACK)
                if r.app_version == release and r.canary_tier == to_tier and r.ended_at is not None]
    if not reverted:
        return None
    latest = max(rstore.aware(r.ended_at) for r in reverted)  # type: ignore[type-var]
    # a revert decided by installs without tenure (new, perhaps invented) does not double the wait
    doubling = sum(1 for r in reverted if _tenured(r)) - 1
    return latest + timedelta(seconds=retry_s * 2 ** min(max(doubling, 0), RETRY_DOUBLINGS))  # type: ignore[operator]


def _tenured(ro: Rollout) -> bool:
    """Whether the look that reverted `ro` judged installs of the plan's tenure (a revert without a
    look, or from before tenure weights: yes)."""
    look = (ro.last or {}).get("look") or {}
    need = RolloutPlan.model_validate(ro.plan).retry_tenure if ro.plan else 0.0
    return float(look.get("tenure", 1.0)) >= need


def propose(s: Session, cur: store.Current, release: str, to_tier: str, reason: str,
            cfg: ServiceSettings, ladder: TierLadder, now: datetime | None = None) -> SettingsChange | None:
    """The policy's step for release `release` of a GPU, served `cur`: a rollout of it (the
    canary version's history row is returned), at once when rollouts are off, or nothing when that
    very change was reverted recently."""
    now = _now(now)
    if not cfg.rollouts:
        return store.change(s, cur.profile_id, to_tier, cur.target_fps, "policy",
                            f"{reason} (applied at once: rollouts are off)", app_version=release)
    if rstore.ended_since(s, cur.profile_id, release, cur.version, to_tier,
                          now - timedelta(seconds=cfg.rollout_retry_s)):
        return None
    if (until := retry_after(s, cur.profile_id, release, to_tier, cfg.rollout_retry_s)) and now < until:
        return None
    try:
        _, rec = start(s, cur, release, to_tier, cur.target_fps, ladder, source="policy", reason=reason,
                       plan=default_plan(cfg), now=now, arm_secret=cfg.arm_secret)
    except RolloutError:
        return None  # an admin started (or pinned) this GPU meanwhile: theirs stands, the run goes on
    return rec


def record_sessions(s: Session, rows: list[dict], ladder: TierLadder, cfg: ServiceSettings,
                    any_running: Callable[[], bool] | None = None) -> int:
    """Ingest: add stored reports to the evidence of the running rollouts they belong to (same
    transaction). A report counts for an arm when it played that arm's settings version, the
    install's hash puts it in that arm's evidence, and it is long enough for the policy.
    `any_running` (`rstore.running_later`, asked beside the insert): False, none runs on the GPUs
    of the batch, and nothing is asked again."""
    if not rows or (any_running is not None and not any_running()):
        return 0
    ros = rstore.running(s, {r["profile_id"] for r in rows})
    if not ros:
        return 0
    by_version: dict[tuple[str, int], tuple[Rollout, str, RolloutPlan]] = {}
    for ro in ros:
        plan = RolloutPlan.model_validate(ro.plan)
        by_version[(ro.profile_id, ro.control_version)] = (ro, "control", plan)
        by_version[(ro.profile_id, ro.canary_version)] = (ro, "canary", plan)
    sessions: rstore.Sessions = {}
    caps: dict[int, tuple[int, int]] = {}
    hits = []
    for r in rows:
        hit = by_version.get((r["profile_id"], r["settings_version"]))
        if hit is None or r["duration_s"] < cfg.policy_min_session_s:
            continue
        if hit[0].app_version not in ("*", r["app_version"]):
            continue  # another release on the same settings: not this rollout's evidence
        hits.append((r, hit))
    # only installs the service knew before the rollout started count (a rollout from before 0010
    # recorded none: every install counts, as it did)
    known = rstore.tenure(s, {(hit[0].id, r["install_id"]) for r, hit in hits})
    legacy = rstore.without_tenure(s, {hit[0].id for _, hit in hits})
    for r, (ro, arm, plan) in hits:
        if (ro.id, r["install_id"]) not in known and ro.id not in legacy:
            continue
        u = assign.position(r["install_id"], ro.profile_id, ro.id, ro.arm_key)
        if assign.evidence_arm_at(u, ro.share, plan.control_evidence_share) != arm:
            continue
        o = session_outcome(r["avg_fps"], r["target_fps"], r["tier"], r.get("final_tier"), ladder.names,
                            r["frame_counts"], r.get("drain_pct_per_h"), r.get("first_minute_counts"))
        # the sample's order: a second keyed point, independent of the arm's, so that installs that
        # join the canary at a later stage (points above the first share) are sampled as those of
        # the first stage were (`rstore.add_sessions` keeps the lowest)
        rank = assign.position(r["install_id"], ro.profile_id, f"{ro.id}/sample", ro.arm_key)
        sessions.setdefault((ro.id, r["install_id"]), (arm, rank, []))[2].append(o)
        caps[ro.id] = (plan.max_sessions_per_install, plan.evidence_cap)
    counted = rstore.add_sessions(s, sessions, caps)
    return sum(len(sessions[k][2]) for k in counted)


@dataclass
class RolloutRun:
    """What one policy run did to the rollouts."""

    busy: set[str] = field(default_factory=set)  # GPUs the policy must leave alone
    changes: list[SettingsChange] = field(default_factory=list)  # promotions to 100 %
    decisions: list[tuple[Rollout, RolloutDecision]] = field(default_factory=list)


def _apply(s: Session, ro: Rollout, action: str, share_to: float, reason: str, now: datetime
           ) -> SettingsChange | None:
    if action == "promote" and share_to >= 1.0:
        ro.status, ro.share, ro.ended_at = "promoted", 1.0, now
        return store.change(s, ro.profile_id, ro.canary_tier, ro.canary_target_fps, "rollout",
                            f"{ro.reason} — rollout {ro.id} promoted: {reason}", app_version=ro.app_version)
    if action == "promote":
        ro.share = share_to
    elif action in ("revert", "abort"):
        # `share` is what the canary has now: nobody, once it is back on control (the shares it
        # had are in the decisions)
        ro.status, ro.share, ro.ended_at = ("reverted" if action == "revert" else "aborted"), 0.0, now
    return None


def evaluate_running(s: Session, cfg: ServiceSettings, ladder: TierLadder,
                     now: datetime | None = None) -> RolloutRun:
    """Judge every running rollout by its plan (the policy run's lock held)."""
    now = _now(now)
    out = RolloutRun()
    running = rstore.running(s, lock=True)  # the rollouts first, then the settings (the lock order)
    rows = store.all_rows(s)  # read after the locks: a pin that committed meanwhile is seen
    for ro in running:
        cur = store.pick(rows, ro.profile_id, ro.app_version)
        if cur is None or cur.override or cur.version != ro.control_version:
            why = ("an admin pinned the settings" if cur is not None and cur.override else
                   f"the settings in force changed (version {cur.version if cur else 'none'}); "
                   "the rollout no longer compares against them")
            rstore.add_decision(s, ro, by="policy", action="abort", share_from=ro.share, share_to=0.0,
                                reason=why, statistics=None, now=now)
            _apply(s, ro, "abort", 0.0, why, now)
            continue
        plan = RolloutPlan.model_validate(ro.plan)
        ev = rstore.arm_evidence(s, ro.id, plan.evidence_cap)
        started = rstore.aware(ro.started_at) or now
        arms = {arm: ArmSample.of([e for e, _, _ in rows], [
            tenure_weight(d, n, plan.tenure_days, plan.tenure_sessions) for _, d, n in rows])
            for arm, rows in ev.items()}
        d = evaluate(plan, ro.direction, ro.share, arms["control"],  # type: ignore[arg-type]
                     arms["canary"], ro.looks, (now - started).total_seconds() / 86400.0,
                     (now - _stage_started(s, ro)).total_seconds() / 86400.0,
                     drain_gain_max=drain_gain_bound(ladder, ro.profile_id, ro.control_tier, ro.canary_tier))
        stats = d.to_json()
        ro.last = {**stats, "at": now.isoformat()}
        if d.look is not None:
            ro.looks = [*ro.looks, d.look.info_fraction]
        if d.look is not None or d.action != "collect":
            rstore.add_decision(s, ro, by="policy", action=d.action, share_from=d.share_from,
                                share_to=d.share_to, reason=d.reason, statistics=stats, now=now)
        out.decisions.append((ro, d))
        ch = _apply(s, ro, d.action, d.share_to, d.reason, now)
        if ch is not None:
            out.changes.append(ch)
        if ro.status == RUNNING:
            out.busy.add(ro.profile_id)
    return out


def drain_gain_bound(ladder: TierLadder, profile_id: str, from_tier: str, to_tier: str) -> float:
    """The most battery (%/h) stepping `profile_id` from `from_tier` down to `to_tier` can save by
    its power model: the GPU's peak power times the share of GPU time the lower tier saves (its own
    tier costs), over the smallest battery among its devices. A GPU without a profile: 0 (a drain
    saving alone cannot promote its step down). Not a step down: unbounded."""
    if to_tier not in ladder.names or from_tier not in ladder.names:
        return 0.0
    i, j = ladder.index(from_tier), ladder.index(to_tier)
    if j >= i:
        return math.inf
    try:
        prof = get_profile(profile_id)
    except KeyError:
        return 0.0
    costs = ladder.gpu_costs(profile_id)
    battery = min((d.battery_wh.value for d in prof.devices), default=0.0)
    if battery <= 0 or costs[i] <= 0:
        return 0.0
    return 100.0 * prof.power.gpu_peak_w.value * max(0.0, 1.0 - costs[j] / costs[i]) / battery


def _stage_started(s: Session, ro: Rollout) -> datetime:
    """When the canary got its current share: the latest promotion (the policy's or an admin's),
    else the start. A rollout's decisions are a handful (its looks and stages), never history."""
    ramps = rstore.decisions(s, [ro.id], actions=("promote",))
    return rstore.aware(ramps[-1].at if ramps else ro.started_at)  # type: ignore[return-value]


def by_hand(s: Session, rollout_id: int, action: str, reason: str, share: float | None = None,
            now: datetime | None = None) -> tuple[Rollout, SettingsChange | None]:
    """An admin's promote (to `share`, default the plan's next stage) or abort."""
    now = _now(now)
    ro = rstore.get(s, rollout_id, lock=True)
    if ro is None:
        raise RolloutError(404, f"no rollout {rollout_id}")
    if ro.status != RUNNING:
        raise RolloutError(409, f"rollout {rollout_id} has ended ({ro.status})")
    if action == "promote":
        to = share if share is not None else RolloutPlan.model_validate(ro.plan).next_share(ro.share)
        if to <= ro.share:
            raise RolloutError(422, f"the canary already has {ro.share:.0%} of installs")
    else:
        to = 0.0
    why = f"by hand: {reason}"
    rstore.add_decision(s, ro, by="admin", action=action, share_from=ro.share, share_to=to, reason=why,
                        statistics=ro.last, now=now)
    return ro, _apply(s, ro, action, to, why, now)


def abort_pair(s: Session, profile_id: str, app_version: str, reason: str,
               now: datetime | None = None) -> None:
    """A forced change (an admin pin) ends the rollout it touches: one of that release, or any
    when every release is pinned."""
    now = _now(now)
    for ro in rstore.running(s, [profile_id], lock=True):
        if app_version == "*" or ro.app_version in ("*", app_version):
            rstore.add_decision(s, ro, by="admin", action="abort", share_from=ro.share, share_to=0.0,
                                reason=reason, statistics=ro.last, now=now)
            _apply(s, ro, "abort", 0.0, reason, now)


def out(ro: Rollout, decisions: list | None = None) -> RolloutOut:
    return RolloutOut(
        id=ro.id, profile=ro.profile_id, app_version=ro.app_version, direction=ro.direction,  # type: ignore[arg-type]
        status=ro.status,  # type: ignore[arg-type]
        # rows that ended before `_apply` zeroed the share still hold the last stage's
        share=0.0 if ro.status in ("reverted", "aborted") else ro.share,
        control=ArmOut(tier=ro.control_tier, target_fps=ro.control_target_fps,
                       settings_version=ro.control_version),
        canary=ArmOut(tier=ro.canary_tier, target_fps=ro.canary_target_fps,
                      settings_version=ro.canary_version),
        plan=ro.plan, source=ro.source, reason=ro.reason, started_at=rstore.aware(ro.started_at),  # type: ignore[arg-type]
        ended_at=rstore.aware(ro.ended_at), latest=ro.last,
        decisions=[DecisionOut(at=rstore.aware(d.at), by=d.by, action=d.action,  # type: ignore[arg-type]
                               share_from=d.share_from, share_to=d.share_to, reason=d.reason,
                               statistics=d.statistics) for d in (decisions or [])])


def listing(s: Session, status: str | None = None, profile_id: str | None = None,
            since: datetime | None = None, limit: int = 100) -> list[RolloutOut]:
    ros = rstore.listing(s, status, profile_id, since, limit)
    by: dict[int, list] = {}
    for d in rstore.decisions(s, [r.id for r in ros]):
        by.setdefault(d.rollout_id, []).append(d)
    return [out(r, by.get(r.id, [])) for r in ros]


@dataclass(frozen=True)
class HistoryEntry:
    """A rollout decision as a line of a GPU's change history (ramps, reverts, aborts; the start
    and the promotion to 100 % are settings versions, already in the history)."""

    profile_id: str
    version: int
    app_version: str
    from_tier: str
    to_tier: str
    target_fps: int
    reason: str
    at: datetime


def history_entries(rollouts: list[RolloutOut]) -> list[HistoryEntry]:
    outl = []
    for r in rollouts:
        for d in r.decisions:
            if d.action in ("revert", "abort"):
                outl.append(HistoryEntry(r.profile, r.control.settings_version, r.app_version,
                                         r.canary.tier, r.control.tier, r.control.target_fps,
                                         f"rollout {r.id} {d.action}ed ({d.by}): canary back on "
                                         f"{r.control.tier}: {d.reason}", d.at))
            elif d.action == "promote" and d.share_to < 1.0:
                why = f"rollout {r.id} ramped to {d.share_to:.0%} ({d.by}): {d.reason}"
                outl.append(HistoryEntry(r.profile, r.canary.settings_version, r.app_version,
                                         r.control.tier, r.canary.tier, r.canary.target_fps, why, d.at))
    return outl
