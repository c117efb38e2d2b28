"""The analytics dashboard, from the daily rollups only (never the raw reports): totals, per GPU,
per GPU and tier, per tier, per day; with the settings, the evidence the policy sees, and the
history of every GPU, within a window of UTC days (the last 30 by default, at most 90). Two
grouped reads of `rollup_daily`, whatever the number of reports or of days kept.

`build` is the one place the numbers come from: the JSON endpoint serves it, and any page that
shows the analytics must render its output rather than aggregate again.
"""

from __future__ import annotations

import math
from collections import defaultdict
from dataclasses import dataclass
from datetime import UTC, date, datetime, timedelta

import numpy as np
from sqlalchemy.orm import Session

from contracts.frame_histogram import FRAME_TIME_EDGES_MS
from contracts.workload import Workload
from service import store
from service.bins import DRAIN_COLUMNS, DRAIN_EDGES, FPS_COLUMNS, FPS_EDGES, FRAME_COLUMNS, quantile
from service.rollouts import lifecycle
from service.rollups import DAILY_COLUMNS
from service.schemas import (
    CanaryOut,
    ChangeOut,
    DashboardOut,
    DayPoint,
    DrainStats,
    EvidenceOut,
    FpsStats,
    FrameTimeStats,
    GpuDashboard,
    PredictedOut,
    ReleaseSettingsOut,
    ServedOut,
    TierDashboard,
    TierStats,
    Totals,
)
from service.tables import ALL_RELEASES
from simulator.tier_rule import TierChoice, game_tiers

SUMS = (*DAILY_COLUMNS, "installs")
_I = {c: i for i, c in enumerate(SUMS)}
_FT = slice(_I[FRAME_COLUMNS[0]], _I[FRAME_COLUMNS[-1]] + 1)
_FPS = slice(_I[FPS_COLUMNS[0]], _I[FPS_COLUMNS[-1]] + 1)
_DR = slice(_I[DRAIN_COLUMNS[0]], _I[DRAIN_COLUMNS[-1]] + 1)
TREND = ("sessions", "installs", "on_target", "fps_sum", "drain_sum", "drain_n", "frames", "slow_frames",
         "held_tier", "held_known", "slow_sessions", "vitals_sessions")


DEFAULT_DAYS = 30  # the window when none is asked for
MAX_DAYS = 90  # the longest window served: rollups are kept for ever, a year of them took 2.5 s


class WindowTooLong(ValueError):
    pass


@dataclass(frozen=True)
class Query:
    """What the dashboard shows: UTC days `since`..`until` (at most `MAX_DAYS`; None: the last
    `DEFAULT_DAYS`), one release or all, one GPU or all."""

    since: date | None = None
    until: date | None = None
    app_version: str | None = None
    profile: str | None = None

    @classmethod
    def make(cls, since: datetime | None = None, days: int | None = None, app_version: str | None = None,
             profile: str | None = None, today: date | None = None) -> Query:
        """`since` (any offset; naive = UTC) is normalised to UTC and taken from the start of its
        day, as the rollups are per UTC day; `days` = the last N days, today included; neither:
        the last `DEFAULT_DAYS`. A window over `MAX_DAYS` is `WindowTooLong`."""
        today = today or datetime.now(UTC).date()
        first = None
        if since is not None:
            first = (since if since.tzinfo else since.replace(tzinfo=UTC)).astimezone(UTC).date()
        if days is not None or first is None:
            d = today - timedelta(days=(days or DEFAULT_DAYS) - 1)
            first = d if first is None else max(first, d)
        if (today - first).days + 1 > MAX_DAYS:
            raise WindowTooLong(f"the dashboard covers at most {MAX_DAYS} days (since {first} is "
                                f"{(today - first).days + 1}); ask for a later since= or days=")
        return cls(first, today, app_version, profile)


def _utc(t: datetime) -> datetime:
    return t if t.tzinfo is not None else t.replace(tzinfo=UTC)


def _r(x: float | None) -> float | None:
    return None if x is None or not np.isfinite(x) else round(float(x), 2)


def _pct(a: float, b: float) -> float | None:
    return _r(100.0 * a / b) if b else None


def _stats(v: np.ndarray) -> dict:
    sessions, frames = v[_I["sessions"]], v[_I["frames"]]
    drain_n = v[_I["drain_n"]]
    ft = v[_FT].astype(np.int64).tolist()
    fps = v[_FPS].astype(np.int64).tolist()
    drain = v[_DR].astype(np.int64).tolist()
    return dict(
        sessions=int(sessions),
        install_days=int(v[_I["installs"]]),
        hours=round(float(v[_I["duration_s"]]) / 3600.0, 2),
        fps=FpsStats(mean=_r(v[_I["fps_sum"]] / sessions) if sessions else None,
                     median=_r(quantile(FPS_EDGES, fps, 0.5)), p10=_r(quantile(FPS_EDGES, fps, 0.1))),
        on_target_pct=_pct(v[_I["on_target"]], sessions),
        held_tier_pct=_pct(v[_I["held_tier"]], v[_I["held_known"]]),
        slow_session_pct=_pct(v[_I["slow_sessions"]], v[_I["vitals_sessions"]]),
        vitals_sessions=int(v[_I["vitals_sessions"]]),
        battery_drain_pct_per_h=DrainStats(mean=_r(v[_I["drain_sum"]] / drain_n) if drain_n else None,
                                           p90=_r(quantile(DRAIN_EDGES, drain, 0.9))),
        frame_time_ms=FrameTimeStats(
            p50=_r(quantile(FRAME_TIME_EDGES_MS, ft, 0.5)), p90=_r(quantile(FRAME_TIME_EDGES_MS, ft, 0.9)),
            p99=_r(quantile(FRAME_TIME_EDGES_MS, ft, 0.99)),
            slow_frame_pct=_pct(v[_I["slow_frames"]], frames)),
        frame_time_histogram=ft,
    )


def _rounded(x: np.ndarray) -> list[float | None]:
    """`_r` of every element (Python's round on each double, as `_r` gives)."""
    return [round(v, 2) if math.isfinite(v) else None for v in x.tolist()]


def _days(days: list[date], t: np.ndarray) -> list[DayPoint]:
    """One point per row of `t` (the `TREND` sums of a day), computed for all rows at once: the
    trend is the dashboard's largest part (a point per GPU and day). A zero denominator gives a
    non-finite quotient, hence None, as `_pct` and `_r` give."""
    s, installs, on, fps, drain, drain_n, frames, slow, held, held_n, slow_s, judged = t.T
    with np.errstate(divide="ignore", invalid="ignore"):
        cols = (_rounded(100.0 * on / s), _rounded(fps / s), _rounded(drain / drain_n),
                _rounded(100.0 * slow / frames), _rounded(100.0 * held / held_n),
                _rounded(100.0 * slow_s / judged))
    return [DayPoint(day=d, sessions=n, installs=i, on_target_pct=a, fps_mean=b, drain_mean=c, slow_frame_pct=e,
                     held_tier_pct=h, slow_session_pct=v)
            for d, n, i, a, b, c, e, h, v in zip(days, s.astype(np.int64).tolist(),
                                                 installs.astype(np.int64).tolist(), *cols, strict=True)]


def _evidence(rel: str, version: int, e: dict[str, int]) -> EvidenceOut:
    return EvidenceOut(app_version=rel, settings_version=version, installs=e["installs"],
                       missed_pct=_pct(e["missed"], e["installs"]), long_installs=e["long_installs"],
                       room_pct=_pct(e["room"], e["long_installs"]),
                       drain_over_pct=_pct(e["drain_over"], e["drain_installs"]))


def _served(rows: dict[tuple[str, str], store.Current], running: lifecycle.RolloutCache, pid: str,
            rel: str) -> ServedOut:
    cur = store.pick(rows, pid, rel)
    if cur is None:
        return ServedOut(app_version=rel, tier=None, target_fps=None, settings_version=None, source=None,
                         own=False, override=False)
    ro = running.lookup(cur, rel)
    canary = None if ro is None else CanaryOut(rollout=ro.id, tier=ro.canary_tier,
                                               target_fps=ro.canary_target_fps,
                                               settings_version=ro.canary_version, share=ro.share)
    return ServedOut(app_version=rel, tier=cur.tier, target_fps=cur.target_fps, settings_version=cur.version,
                     source=cur.source, own=cur.app_version == rel, override=cur.override, canary=canary)


def predicted_tiers(workload: Workload | None) -> dict[str, TierChoice]:
    """The tier rule's answer for every GPU on the service's game (`tier_rule.game_tiers`: kept in
    the process and the user cache), for the dashboard's `predicted`; none without a workload (a
    ladder of names alone)."""
    return {} if workload is None else game_tiers(workload)


def _predicted(c: TierChoice | None) -> PredictedOut | None:
    return None if c is None else PredictedOut(tier=c.tier, target_fps=c.target_fps, holds_margin=c.holds,
                                               settled_fps=c.settled_fps)


def build(s: Session, q: Query | None = None, predicted: dict[str, TierChoice] | None = None) -> DashboardOut:
    """The dashboard; `predicted` (`predicted_tiers`) gives each GPU the tier rule's answer."""
    q = q or Query.make()
    predicted = predicted or {}
    until = q.until or datetime.now(UTC).date()
    first = q.since or until - timedelta(days=DEFAULT_DAYS - 1)
    tier_keys, tier_sums = store.daily_sums(s, ("profile_id", "tier"), SUMS, first, until, q.app_version,
                                            q.profile)
    day_keys, day_sums = store.daily_sums(s, ("profile_id", "day"), TREND, first, until, q.app_version,
                                          q.profile)
    rows = store.all_rows(s)
    evidence = store.version_evidence(s, {c.version for c in rows.values()})
    # the changes within the window (indexed by time: the whole history grew with every change)
    window = datetime.combine(first, datetime.min.time(), UTC)
    history: dict[str, list[ChangeOut]] = defaultdict(list)
    for c in store.history(s, q.profile, since=window):
        if q.app_version is None or c.app_version in (q.app_version, ALL_RELEASES):
            history[c.profile_id].append(ChangeOut(version=c.version, app_version=c.app_version,
                                                   from_tier=c.from_tier, to_tier=c.to_tier,
                                                   target_fps=c.target_fps, reason=c.reason, at=c.at))

    per_tier: dict[str, dict[str, np.ndarray]] = defaultdict(dict)
    for (pid, tier), v in zip(tier_keys, tier_sums, strict=True):
        per_tier[pid][tier] = v
    per_day: dict[str, list[DayPoint]] = defaultdict(list)  # in key order: each GPU's days in order
    for (pid, _), point in zip(day_keys, _days([d for _, d in day_keys], day_sums), strict=True):
        per_day[pid].append(point)

    # staged rollouts: running and recent ones with their evidence; their ramps, reverts and aborts
    # join the change history (starts and promotions are settings versions, already in it)
    rollouts: dict[str, list] = defaultdict(list)
    for r in lifecycle.listing(s, None, q.profile, window, limit=1000):
        if q.app_version is None or r.app_version in (q.app_version, ALL_RELEASES):
            rollouts[r.profile].append(r)
    for pid, ros in rollouts.items():
        # a canary's start is a settings version of its own (its canary's): rollout history too
        starts = {r.canary.settings_version: r.id for r in ros}
        history[pid] = sorted([*(c.model_copy(update={"rollout": starts.get(c.version)}) for c in history[pid]),
                               *(ChangeOut(version=h.version, app_version=h.app_version, from_tier=h.from_tier,
                                           to_tier=h.to_tier, target_fps=h.target_fps, reason=h.reason,
                                           at=h.at, rollout=r.id)
                                 for r in ros for h in lifecycle.history_entries([r]))],
                              key=lambda c: _utc(c.at))
    # what each release gets now: the settings answer's own choice (`store.pick`, and the running
    # rollout it would take part in: `RolloutCache.lookup`)
    running = lifecycle.RolloutCache()
    running.load(s)
    shown = [q.app_version] if q.app_version else [*(r.app_version for r in store.releases(s)), ALL_RELEASES]

    releases: dict[str, list[store.Current]] = defaultdict(list)
    for (pid, _), c in rows.items():
        releases[pid].append(c)
    in_force: dict[str, list[EvidenceOut]] = defaultdict(list)  # evidence on the settings in force
    for (pid, rel, v), e in sorted(evidence.items()):
        c = store.pick(rows, pid, rel)
        if c is not None and c.version == v and (q.app_version is None or rel == q.app_version):
            in_force[pid].append(_evidence(rel, v, e))
    pids = sorted(set(per_tier) | ({q.profile} if q.profile else set(releases)))
    zero = np.zeros(len(SUMS))
    gpus = []
    for pid in pids:
        tiers = per_tier.get(pid, {})
        tier_stats = {t: _stats(v) for t, v in sorted(tiers.items())}
        # a GPU played on one tier: its totals are that tier's (the common case: computed once)
        total = next(iter(tier_stats.values())) if len(tiers) == 1 else _stats(sum(tiers.values(), zero))
        cur = store.pick(rows, pid, q.app_version or ALL_RELEASES)
        gpus.append(GpuDashboard(
            profile=pid,
            tier=cur.tier if cur else None, target_fps=cur.target_fps if cur else None,
            settings_version=cur.version if cur else None, source=cur.source if cur else None,
            override=bool(cur and cur.override),
            served=[_served(rows, running, pid, rel) for rel in shown],
            releases=[ReleaseSettingsOut(profile=c.profile_id, app_version=c.app_version, tier=c.tier,
                                         target_fps=c.target_fps, settings_version=c.version,
                                         source=c.source, override=c.override) for c in releases.get(pid, [])],
            evidence=in_force.get(pid, []),
            tiers=[TierStats(tier=t, **st) for t, st in tier_stats.items()],
            trend=per_day.get(pid, []),
            changes=history.get(pid, []),
            rollouts=rollouts.get(pid, []),
            predicted=_predicted(predicted.get(pid)),
            **total,
        ))
    fleet_tiers: dict[str, np.ndarray] = defaultdict(lambda: zero.copy())
    for tiers in per_tier.values():
        for t, v in tiers.items():
            fleet_tiers[t] = fleet_tiers[t] + v
    # the fleet's days: every GPU's rows of a day added, in key order (as the rows came)
    ordinals, at = np.unique(np.array([d.toordinal() for _, d in day_keys], dtype=np.int64),
                             return_inverse=True)
    fleet_days = np.zeros((len(ordinals), len(TREND)))
    np.add.at(fleet_days, at, day_sums)
    total = sum(fleet_tiers.values(), zero)
    totals = Totals(sessions=int(total[_I["sessions"]]), install_days=int(total[_I["installs"]]),
                    gpus=len(per_tier), hours=round(float(total[_I["duration_s"]]) / 3600.0, 2),
                    on_target_pct=_pct(total[_I["on_target"]], total[_I["sessions"]]),
                    slow_frame_pct=_pct(total[_I["slow_frames"]], total[_I["frames"]]),
                    held_tier_pct=_pct(total[_I["held_tier"]], total[_I["held_known"]]),
                    slow_session_pct=_pct(total[_I["slow_sessions"]], total[_I["vitals_sessions"]]))
    return DashboardOut(
        since=first, until=until, app_version=q.app_version, frame_time_edges_ms=list(FRAME_TIME_EDGES_MS),
        totals=totals, days=_days([date.fromordinal(o) for o in ordinals.tolist()], fleet_days),
        gpus=gpus, tiers=[TierDashboard(tier=t, **_stats(v)) for t, v in sorted(fleet_tiers.items())],
    )
