"""The settings policy: learn each GPU's tier, per release of the game, from the installs that
played its settings in force. No single install, and no single report, can move it.

Evidence is `version_evidence` (`service.rollups`): for the settings version a (GPU, release) is
served, how many distinct installs played it and how each voted (its median session missed the
margin or not, had room for the next tier or not, its mean drain). Evidence of one release never
decides for another; evidence of an older settings version never decides for the current one.
With at least `min_installs` distinct installs:
- step DOWN one tier when a share >= `miss_fraction` of the installs missed, or when the median
  install drains over `max_drain_pct_per_h` (battery alone: once in a row, since drain that a lower
  tier did not cure is the display's and the CPU's, not the GPU's);
- step UP one tier, slowly: at least `min_installs` installs with long sessions
  (`up_min_session_s`, shorter ones end before the device is hot), at least `up_min_long_share` of
  all counted installs, and `up_min_sessions_factor` x `min_installs` long sessions in all, a share
  >= `up_fraction` of *all* counted installs with room for the next tier,
  and the median install's drain well under the limit (0.8 x). Into a tier this GPU and release
  was stepped down from within `hysteresis_s`, the step needs stronger evidence
  (`hysteresis_up_fraction`, `hysteresis_installs_factor` x the installs); after that, the ordinary
  thresholds: a wrong step down is undone by honest data, it is not a ban;
- never step up the fallback profile that serves unknown GPUs: whoever reported under it says
  nothing about the next unknown GPU;
- never more often than once per `cooldown_s` per (GPU, release). Overrides are left alone.
"""

from __future__ import annotations

import logging
from collections import defaultdict
from dataclasses import dataclass
from datetime import UTC, datetime, timedelta

from sqlalchemy.exc import IntegrityError, OperationalError
from sqlalchemy.orm import Session, sessionmaker

from device_profiles.store import DEFAULT_ID
from service import store
from service.config import ServiceSettings
from service.ladder import TierLadder
from service.rollouts import lifecycle
from service.schemas import PolicyChangeOut, RecomputeOut
from service.store import rollouts as rollout_store
from service.tables import ALL_RELEASES, SettingsChange

BATTERY_REASON = "step down: median install drain"
log = logging.getLogger("fidelity.policy")


@dataclass(frozen=True)
class PolicyDecision:
    """A step the policy takes for one GPU and release (not a governor's per-tick `Decision`)."""

    profile_id: str
    app_version: str
    to_tier: str
    reason: str


@dataclass(frozen=True)
class Evidence:
    installs: int = 0
    missed: int = 0
    long_installs: int = 0
    room: int = 0
    drain_installs: int = 0
    drain_over: int = 0
    drain_high: int = 0
    sessions: int = 0
    long_sessions: int = 0


def decide(cur: store.Current, app_version: str, ev: Evidence, cfg: ServiceSettings, ladder: TierLadder,
           history: list[SettingsChange], now: datetime) -> PolicyDecision | None:
    """What to do with (GPU, release) on its current settings `cur`; `history` is the changes of
    that GPU for that release and for every release, oldest first."""
    names = ladder.names
    if cur.tier not in names or ev.installs < cfg.policy_min_installs:
        return None
    idx = names.index(cur.tier)
    target = cur.target_fps
    miss = ev.missed / ev.installs
    battery_ok = not (history and history[-1].reason.startswith(BATTERY_REASON))
    over_drain = (ev.drain_installs >= cfg.policy_min_installs and 2 * ev.drain_over > ev.drain_installs
                  and battery_ok)
    if idx > 0 and (miss >= cfg.policy_miss_fraction or over_drain):
        if miss >= cfg.policy_miss_fraction:
            why = f"step down: {miss:.0%} of {ev.installs} installs missed {cfg.policy_margin:.1f}x{target} FPS"
        else:
            why = (f"{BATTERY_REASON} over {cfg.policy_max_drain_pct_per_h:.0f} %/h "
                   f"({ev.drain_over} of {ev.drain_installs} installs)")
        return PolicyDecision(cur.profile_id, app_version, names[idx - 1], f"{why} on {cur.tier}")

    if idx + 1 >= len(names) or cur.profile_id == DEFAULT_ID:
        return None
    up_to = names[idx + 1]
    since = now - timedelta(seconds=cfg.policy_hysteresis_s)
    recent_down = any(c.reason.startswith("step down") and c.from_tier == up_to and _aware(c.at) >= since
                      for c in history)
    need_installs = cfg.policy_min_installs * (cfg.policy_hysteresis_installs_factor if recent_down else 1)
    need_share = cfg.policy_hysteresis_up_fraction if recent_down else cfg.policy_up_fraction
    if (ev.long_installs < need_installs
            or ev.long_sessions < cfg.policy_min_installs * cfg.policy_up_min_sessions_factor
            or ev.long_installs < cfg.policy_up_min_long_share * ev.installs):
        return None
    # every counted install is in the denominator: 20 installs with long sessions cannot speak for
    # 300 whose sessions were too short to show room (they stepped such a GPU up)
    up = ev.room / ev.installs
    drain_ok = ev.drain_installs == 0 or 2 * ev.drain_high < ev.drain_installs
    if up >= need_share and drain_ok:
        after = f", stronger evidence: stepped down from {up_to} within the hysteresis" if recent_down else ""
        return PolicyDecision(cur.profile_id, app_version, up_to,
                              f"step up: {up:.0%} of {ev.installs} installs had room for {up_to}{after}")
    return None


def _aware(t: datetime) -> datetime:
    return t if t.tzinfo is not None else t.replace(tzinfo=UTC)


def recompute(
    s: Session, cfg: ServiceSettings, ladder: TierLadder, now: datetime | None = None,
    rollout_run: lifecycle.RolloutRun | None = None,
) -> tuple[int, list[SettingsChange]] | None:
    """Run the policy over every (GPU, release) with evidence on its settings in force; returns
    (pairs examined, changes made), or None when another run held the lock (PostgreSQL: this one
    is skipped). Caller commits. Reads one evidence row per settings version, and of the history
    only the window the rules look at: the changes of the GPUs judged within `hysteresis_s`, and
    the change that made each one's settings in force (the battery rule's "in a row"), however old.
    Running rollouts are judged first (`rollout_run` collects what they did); a pair with one
    running is left alone, and a step the policy takes starts a rollout (`service.rollouts`)."""
    now = now or datetime.now(UTC)
    if not store.take_policy_lock(s):  # another run holds it (PostgreSQL: skip; SQLite: waited)
        return None
    ro = lifecycle.evaluate_running(s, cfg, ladder, now)
    if rollout_run is not None:
        rollout_run.busy, rollout_run.changes, rollout_run.decisions = ro.busy, ro.changes, ro.decisions
    rows = store.all_rows(s)
    evidence = store.version_evidence(s, {c.version for c in rows.values()})
    examined, changes = 0, list(ro.changes)
    judged: list[tuple[str, str, store.Current, Evidence]] = []
    for (pid, rel, version), votes in sorted(evidence.items()):
        cur = store.pick(rows, pid, rel)
        if cur is None or cur.version != version:
            continue  # evidence of a version no longer (or never) served to this release
        examined += 1
        if cur.override or cur.changed_at is None or pid in ro.busy:
            continue
        if now - cur.changed_at < timedelta(seconds=cfg.policy_cooldown_s):
            continue
        judged.append((pid, rel, cur, Evidence(**votes)))
    since = now - timedelta(seconds=cfg.policy_hysteresis_s)
    history: dict[tuple[str, str], list[SettingsChange]] = defaultdict(list)
    for c in store.changes_of(s, {pid for pid, *_ in judged}, since,
                              {(cur.profile_id, cur.version) for _, _, cur, _ in judged}):
        history[(c.profile_id, c.app_version)].append(c)  # oldest first
    for pid, rel, cur, ev in judged:
        if pid in ro.busy:
            continue  # a step this run took for another release of the GPU
        # a release's own changes and those made for every release
        hist = sorted({c.id: c for c in history[(pid, rel)] + history[(pid, ALL_RELEASES)]}.values(),
                      key=lambda c: c.id)
        d = decide(cur, rel, ev, cfg, ladder, hist, now)
        if d is not None:
            try:  # one GPU's conflict (an admin's start, a lock it could not get) costs that GPU only
                with s.begin_nested():
                    ch = lifecycle.propose(s, cur, rel, d.to_tier, d.reason, cfg, ladder, now)
            except (OperationalError, IntegrityError) as exc:
                if isinstance(exc, OperationalError) and not store.lock_failure(exc):
                    raise
                log.warning("policy: %s (%s) left for the next run: %s", pid, rel, exc.__class__.__name__)
                continue
            if ch is not None:
                changes.append(ch)
                ro.busy.add(pid)  # one rollout per GPU: its other releases wait
    return examined, changes


def run_recompute(factory: sessionmaker[Session], cfg: ServiceSettings, ladder: TierLadder,
                  cache: store.SettingsCache | None = None) -> RecomputeOut:
    """One policy run in its own transaction, as the admin endpoint and the periodic task do it."""
    with factory() as s, s.begin():
        ro = lifecycle.RolloutRun()
        done = recompute(s, cfg, ladder, rollout_run=ro)
        if done is None:
            return RecomputeOut(examined=0, changed=[], skipped=True)
        examined, changes = done
        # a change whose version is a running rollout's canary started that rollout
        starts = {(r.profile_id, r.canary_version): r.id
                  for r in (rollout_store.running(s, {c.profile_id for c in changes}) if changes else [])}
        out = RecomputeOut(examined=examined, changed=[PolicyChangeOut(
            profile=c.profile_id, app_version=c.app_version, version=c.version, from_tier=c.from_tier,
            to_tier=c.to_tier, target_fps=c.target_fps, reason=c.reason, at=c.at or datetime.now(UTC),
            rollout=starts.get((c.profile_id, c.version))) for c in changes],
            rollouts=[{"rollout": r.id, "profile": r.profile_id, "status": r.status, **d.to_json()}
                      for r, d in ro.decisions])
    if cache is not None:
        cache.invalidate()
    return out
