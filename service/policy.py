"""The settings policy: learn each GPU's tier from the sessions played on its current settings.

Per GPU, only the reports of the settings version in force count (what was played on it). With
at least `min_sessions` of them:
- step DOWN one tier when a share >= `miss_fraction` of sessions missed the margin (delivered FPS
  under the target, a client governor that had to leave the served tier, or an uncapped probe
  under 1.3 x target), or when mean battery drain is over `max_drain_pct_per_h` (battery alone:
  once in a row, since drain a lower tier did not cure is not the GPU's);
- step UP one tier, slowly, only with `up_min_sessions_factor` times as many sessions, when a
  share >= `up_fraction` of them showed room for the next tier (a probe predicting >= 1.3 x target
  x `up_slack` there, by the tier cost table, or a client governor that stepped up) in sessions
  of at least `up_min_session_s` (shorter ones end before the device is hot) and drain is well under the
  limit, and never back into a tier this GPU was stepped down from;
- never more often than once per `cooldown_s` per GPU. Overrides are left alone.
"""

from __future__ import annotations

from dataclasses import dataclass
from datetime import datetime, timedelta

from sqlalchemy.orm import Session, sessionmaker

from service import store
from service.config import ServiceSettings
from service.ladder import TierLadder
from service.schemas import PolicyChangeOut, RecomputeOut
from service.tables import SessionReport, SettingsChange


@dataclass(frozen=True)
class PolicyDecision:
    """A step the policy takes for one GPU (not a governor's per-tick `Decision`)."""

    profile_id: str
    to_tier: str
    reason: str


def decide(cur: store.Current, reports: list[SessionReport], cfg: ServiceSettings,
           stepped_down_from: set[str], ladder: TierLadder,
           last_reason: str = "") -> PolicyDecision | None:
    names = list(ladder.names)
    if cur.tier not in names or len(reports) < cfg.policy_min_sessions:
        return None
    idx = names.index(cur.tier)
    target = cur.target_fps
    margin = cfg.policy_margin * target
    n = len(reports)

    def missed(r: SessionReport) -> bool:
        left = r.final_tier is not None and r.final_tier in names and names.index(r.final_tier) < idx
        return (not r.on_target) or left or (r.probe_fps is not None and r.probe_fps < margin)

    miss = sum(1 for r in reports if missed(r)) / n
    drains = [r.drain_pct_per_h for r in reports if r.drain_pct_per_h is not None]
    drain = sum(drains) / len(drains) if drains else 0.0
    # battery alone steps down once in a row: drain that a lower tier did not fix is the display's
    # and the CPU's, and chasing it would strip the GPU of quality for nothing
    battery_ok = not last_reason.startswith("step down: mean battery drain")
    over_drain = drain > cfg.policy_max_drain_pct_per_h and battery_ok
    if idx > 0 and (miss >= cfg.policy_miss_fraction or over_drain):
        why = (f"{miss:.0%} of {n} sessions missed {cfg.policy_margin:.1f}x{target} FPS"
               if miss >= cfg.policy_miss_fraction else
               f"mean battery drain {drain:.1f} %/h over {cfg.policy_max_drain_pct_per_h:.0f} %/h")
        return PolicyDecision(cur.profile_id, names[idx - 1], f"step down: {why} on {cur.tier}")

    if idx + 1 >= len(names) or names[idx + 1] in stepped_down_from:
        return None
    if n < cfg.policy_min_sessions * cfg.policy_up_min_sessions_factor:
        return None
    ratio = ladder.up_ratio(idx)  # the cost table of the workload the service was given

    def room(r: SessionReport) -> bool:
        went_up = r.final_tier is not None and r.final_tier in names and names.index(r.final_tier) > idx
        probe_ok = r.probe_fps is not None and r.probe_fps * ratio >= margin * cfg.policy_up_slack
        # a short session ends before the device is hot: it proves nothing about sustained room
        return r.on_target and r.duration_s >= cfg.policy_up_min_session_s and (went_up or probe_ok)

    up = sum(1 for r in reports if room(r)) / n
    if up >= cfg.policy_up_fraction and drain < 0.8 * cfg.policy_max_drain_pct_per_h:
        return PolicyDecision(cur.profile_id, names[idx + 1],
                        f"step up: {up:.0%} of {n} sessions had room for {names[idx + 1]} "
                        f"(drain {drain:.1f} %/h)")
    return None


def recompute(
    s: Session, cfg: ServiceSettings, ladder: TierLadder, now: datetime | None = None
) -> tuple[int, list[SettingsChange]]:
    """Run the policy over every GPU; returns (GPUs examined, changes made). Caller commits."""
    now = now or datetime.now().astimezone()
    if not store.try_policy_lock(s):  # several workers (or replicas): one at a time, others skip
        return 0, []
    changes = []
    rows = store.all_current(s)
    for cur in rows.values():
        if cur.override or cur.changed_at is None:
            continue
        changed_at = cur.changed_at if cur.changed_at.tzinfo else cur.changed_at.astimezone()
        if now - changed_at < timedelta(seconds=cfg.policy_cooldown_s):
            continue
        reports = store.for_version(s, cur.profile_id, cur.version)
        hist = store.history(s, cur.profile_id)
        down_from = {c.from_tier for c in hist if c.from_tier and c.reason.startswith("step down")}
        d = decide(cur, reports, cfg, down_from, ladder, hist[-1].reason if hist else "")
        if d is not None:
            changes.append(store.change(s, cur.profile_id, d.to_tier, cur.target_fps, "policy", d.reason))
    return len(rows), changes


def run_recompute(factory: sessionmaker[Session], cfg: ServiceSettings, ladder: TierLadder,
                  cache: store.SettingsCache | None = None) -> RecomputeOut:
    """One policy run in its own transaction, as the admin endpoint and the periodic task do it."""
    with factory() as s, s.begin():
        examined, changes = recompute(s, cfg, ladder)
        out = RecomputeOut(examined=examined, changed=[PolicyChangeOut(
            profile=c.profile_id, version=c.version, from_tier=c.from_tier, to_tier=c.to_tier,
            target_fps=c.target_fps, reason=c.reason, at=c.at or datetime.now().astimezone())
            for c in changes])
    if cache is not None:
        cache.invalidate()
    return out
