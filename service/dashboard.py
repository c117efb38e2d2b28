"""The analytics dashboard: totals, per GPU and per tier, from the stored session reports."""

from __future__ import annotations

from collections import defaultdict
from datetime import datetime

import numpy as np
from sqlalchemy.orm import Session

from service import store
from service.schemas import (
    ChangeOut,
    DashboardOut,
    DrainStats,
    FpsStats,
    GpuDashboard,
    GroupStats,
    TierDashboard,
    Totals,
)


def _r(x: float | None) -> float | None:
    return None if x is None else round(float(x), 2)


def _stats(rows: list[tuple]) -> GroupStats:
    fps = np.array([r[3] for r in rows], dtype=float)
    drains = np.array([r[5] for r in rows if r[5] is not None], dtype=float)
    on = [r[4] for r in rows]
    return GroupStats(
        sessions=len(rows),
        devices=len({r[2] for r in rows}),
        fps=FpsStats(
            mean=_r(fps.mean()) if fps.size else None,
            median=_r(np.median(fps)) if fps.size else None,
            p10=_r(np.percentile(fps, 10)) if fps.size else None,
        ),
        on_target_pct=_r(100.0 * sum(on) / len(on)) if on else None,
        battery_drain_pct_per_h=DrainStats(
            mean=_r(drains.mean()) if drains.size else None,
            p90=_r(np.percentile(drains, 90)) if drains.size else None,
        ),
    )


def build(s: Session, since: datetime | None) -> DashboardOut:
    rows = store.dashboard_rows(s, since)
    settings = store.all_current(s)
    history: dict[str, list[ChangeOut]] = defaultdict(list)
    for c in store.history(s):
        history[c.profile_id].append(ChangeOut(version=c.version, from_tier=c.from_tier,
                                               to_tier=c.to_tier, target_fps=c.target_fps,
                                               reason=c.reason, at=c.at))
    by_gpu: dict[str, list[tuple]] = defaultdict(list)
    by_tier: dict[str, list[tuple]] = defaultdict(list)
    for r in rows:
        by_gpu[r[0]].append(r)
        by_tier[r[1]].append(r)
    gpus = []
    for pid in sorted(set(by_gpu) | set(settings)):
        cur = settings.get(pid)
        gpus.append(GpuDashboard(
            profile=pid,
            tier=cur.tier if cur else None,
            target_fps=cur.target_fps if cur else None,
            settings_version=cur.version if cur else None,
            changes=history.get(pid, []),
            **_stats(by_gpu.get(pid, [])).model_dump(),
        ))
    tiers = [TierDashboard(tier=t, **_stats(v).model_dump()) for t, v in sorted(by_tier.items())]
    on = [r[4] for r in rows]
    totals = Totals(sessions=len(rows), devices=len({r[2] for r in rows}), gpus=len(by_gpu),
                    on_target_pct=_r(100.0 * sum(on) / len(on)) if on else None)
    return DashboardOut(since=since, totals=totals, gpus=gpus, tiers=tiers)
