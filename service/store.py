"""Reads and writes of settings and reports (the only module that speaks SQL)."""

from __future__ import annotations

import time
from collections.abc import Iterable
from dataclasses import dataclass
from datetime import datetime

from sqlalchemy import select
from sqlalchemy.dialects.postgresql import insert as pg_insert
from sqlalchemy.dialects.sqlite import insert as sqlite_insert
from sqlalchemy.orm import Session, sessionmaker

from service.schemas import SessionReportIn
from service.tables import GpuSettings, SessionReport, SettingsChange


@dataclass(frozen=True)
class Current:
    profile_id: str
    tier: str
    target_fps: int
    version: int
    source: str
    override: bool


def effective(row: GpuSettings) -> Current:
    if row.override_tier is not None:
        return Current(row.profile_id, row.override_tier, row.override_target_fps or row.target_fps,
                       row.version, "override", True)
    return Current(row.profile_id, row.tier, row.target_fps, row.version, row.source, False)


class SettingsCache:
    """Every GPU's current settings, reloaded at most every `ttl_s` (one query for all)."""

    def __init__(self, factory: sessionmaker[Session], ttl_s: float) -> None:
        self.factory = factory
        self.ttl_s = ttl_s
        self._loaded = -1e18
        self._rows: dict[str, Current] = {}

    def invalidate(self) -> None:
        self._loaded = -1e18

    def stale(self) -> bool:
        return time.monotonic() - self._loaded > self.ttl_s

    def refresh(self) -> None:
        now = time.monotonic()
        with self.factory() as s:
            self._rows = {r.profile_id: effective(r) for r in s.scalars(select(GpuSettings))}
        self._loaded = now

    def peek(self, profile_id: str) -> Current | None:
        """What is loaded, stale or not (never queries)."""
        return self._rows.get(profile_id)


def change(
    s: Session, profile_id: str, tier: str, target_fps: int, source: str, reason: str
) -> SettingsChange:
    """Set a GPU's (non-override) settings, bump its version and record why."""
    row = s.get(GpuSettings, profile_id, with_for_update=True)
    if row is None:
        row = GpuSettings(profile_id=profile_id, tier=tier, target_fps=target_fps, version=0,
                          source=source)
        s.add(row)
        from_tier = None
    else:
        from_tier = row.tier
    row.version = (row.version or 0) + 1
    row.tier, row.target_fps, row.source = tier, target_fps, source
    row.changed_at = datetime.now().astimezone()
    rec = SettingsChange(profile_id=profile_id, version=row.version, from_tier=from_tier,
                         to_tier=tier, target_fps=target_fps, reason=reason[:500])
    s.add(rec)
    s.flush()
    return rec


def set_override(s: Session, profile_id: str, tier: str | None, target_fps: int | None,
                 reason: str) -> SettingsChange:
    row = s.get(GpuSettings, profile_id, with_for_update=True)
    if row is None:
        raise KeyError(profile_id)
    before = effective(row).tier
    row.override_tier, row.override_target_fps = tier, target_fps
    row.version += 1
    row.changed_at = datetime.now().astimezone()
    now = effective(row)
    rec = SettingsChange(profile_id=profile_id, version=row.version, from_tier=before,
                         to_tier=now.tier, target_fps=now.target_fps, reason=reason[:500])
    s.add(rec)
    s.flush()
    return rec


def _drain(r: SessionReportIn) -> float | None:
    if r.charging or not r.battery_known:  # no drain to learn from: the policy skips None
        return None
    return max(r.battery_start_pct - r.battery_end_pct, 0.0) * 3600.0 / r.duration_s  # type: ignore[operator]


def ingest(
    s: Session, reports: Iterable[tuple[SessionReportIn, str]], on_target_slack: float
) -> tuple[int, list[str]]:
    """Insert reports, ignoring session ids already stored; returns (accepted, duplicates)."""
    rows = []
    seen: set[str] = set()
    dup_in_batch: list[str] = []
    for r, profile_id in reports:
        if r.session_id in seen:
            dup_in_batch.append(r.session_id)
            continue
        seen.add(r.session_id)
        rows.append({
            "session_id": r.session_id, "install_id": r.install_id, "gpu": r.gpu,
            "profile_id": profile_id, "device_model": r.device_model, "tier": r.tier,
            "settings_version": r.settings_version, "duration_s": r.duration_s,
            "avg_fps": r.avg_fps, "target_fps": r.target_fps,
            "histogram": r.frame_time_histogram.model_dump(),
            "battery_start_pct": r.battery_start_pct, "battery_end_pct": r.battery_end_pct,
            "charging": r.charging, "thermal": [t.model_dump() for t in r.thermal],
            "final_tier": r.final_tier, "probe_fps": r.probe_fps, "drain_pct_per_h": _drain(r),
            "on_target": r.avg_fps >= on_target_slack * r.target_fps,
        })
    if not rows:
        return 0, dup_in_batch
    dialect = s.get_bind().dialect.name
    ins = pg_insert if dialect == "postgresql" else sqlite_insert
    # one statement for every batch, executed over the rows ("insertmanyvalues"): compiling a
    # fresh multi-row VALUES per batch cost two thirds of ingest CPU
    stmt = (ins(SessionReport).on_conflict_do_nothing(index_elements=["session_id"])
            .returning(SessionReport.session_id))
    stored = set(s.scalars(stmt, rows).all())
    dups = dup_in_batch + [r["session_id"] for r in rows if r["session_id"] not in stored]
    return len(stored), dups
