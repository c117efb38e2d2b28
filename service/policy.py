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

from sqlalchemy import select, text
from sqlalchemy.orm import Session

from contracts.workload import Workload
from service import store
from service.config import ServiceSettings
from service.tables import GpuSettings, SessionReport, SettingsChange
from simulator.run import nominal_tier_costs
from simulator.workload import game_workload

_LOCK_KEY = 0x66696465  # advisory lock id of the policy run ("fide")


@dataclass(frozen=True)
class Decision:
    profile_id: str
    to_tier: str
    reason: str


def decide(row: GpuSettings, reports: list[SessionReport], cfg: ServiceSettings,
           stepped_down_from: set[str], w: Workload, last_reason: str = "") -> Decision | None:
    names = [t.name for t in w.tiers]
    if row.tier not in names or len(reports) < cfg.policy_min_sessions:
        return None
    idx = names.index(row.tier)
    target = row.target_fps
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
        return Decision(row.profile_id, names[idx - 1], f"step down: {why} on {row.tier}")

    if idx + 1 >= len(names) or names[idx + 1] in stepped_down_from:
        return None
    if n < cfg.policy_min_sessions * cfg.policy_up_min_sessions_factor:
        return None
    costs = nominal_tier_costs()
    ratio = costs[idx] / costs[idx + 1]

    def room(r: SessionReport) -> bool:
        went_up = r.final_tier is not None and r.final_tier in names and names.index(r.final_tier) > idx
        probe_ok = r.probe_fps is not None and r.probe_fps * ratio >= margin * cfg.policy_up_slack
        # a short session ends before the device is hot: it proves nothing about sustained room
        return r.on_target and r.duration_s >= cfg.policy_up_min_session_s and (went_up or probe_ok)

    up = sum(1 for r in reports if room(r)) / n
    if up >= cfg.policy_up_fraction and drain < 0.8 * cfg.policy_max_drain_pct_per_h:
        return Decision(row.profile_id, names[idx + 1],
                        f"step up: {up:.0%} of {n} sessions had room for {names[idx + 1]} "
                        f"(drain {drain:.1f} %/h)")
    return None


def recompute(
    s: Session, cfg: ServiceSettings, now: datetime | None = None
) -> tuple[int, list[SettingsChange]]:
    """Run the policy over every GPU; returns (GPUs examined, changes made). Caller commits."""
    w = game_workload()
    now = now or datetime.now().astimezone()
    if s.get_bind().dialect.name == "postgresql":
        # several workers (or replicas) run the periodic recompute: one at a time, others skip
        got = s.execute(text("SELECT pg_try_advisory_xact_lock(:k)"), {"k": _LOCK_KEY}).scalar()
        if not got:
            return 0, []
    changes = []
    rows = list(s.scalars(select(GpuSettings).order_by(GpuSettings.profile_id)))
    for row in rows:
        if row.override_tier is not None:
            continue
        changed_at = row.changed_at if row.changed_at.tzinfo else row.changed_at.astimezone()
        if now - changed_at < timedelta(seconds=cfg.policy_cooldown_s):
            continue
        reports = list(s.scalars(select(SessionReport).where(
            SessionReport.profile_id == row.profile_id,
            SessionReport.settings_version == row.version)))
        history = s.scalars(select(SettingsChange).where(
            SettingsChange.profile_id == row.profile_id).order_by(SettingsChange.id)).all()
        down_from = {c.from_tier for c in history
                     if c.from_tier and c.reason.startswith("step down")}
        d = decide(row, reports, cfg, down_from, w, history[-1].reason if history else "")
        if d is not None:
            changes.append(store.change(s, row.profile_id, d.to_tier, row.target_fps, "policy", d.reason))
    return len(rows), changes
