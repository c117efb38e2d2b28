"""Per-GPU settings: the rows in force, their change history, the cache every worker serves from."""

from __future__ import annotations

import time
from dataclasses import dataclass
from datetime import datetime

from sqlalchemy import select
from sqlalchemy.orm import Session, sessionmaker

from service.tables import GpuSettings, SettingsChange


@dataclass(frozen=True)
class Current:
    profile_id: str
    tier: str
    target_fps: int
    version: int
    source: str
    override: bool
    changed_at: datetime | None = None


def effective(row: GpuSettings) -> Current:
    if row.override_tier is not None:
        return Current(row.profile_id, row.override_tier, row.override_target_fps or row.target_fps,
                       row.version, "override", True, row.changed_at)
    return Current(row.profile_id, row.tier, row.target_fps, row.version, row.source, False,
                   row.changed_at)


def current(s: Session, profile_id: str) -> Current | None:
    row = s.get(GpuSettings, profile_id)
    return None if row is None else effective(row)


def learned(s: Session, profile_id: str) -> tuple[str, int] | None:
    """(tier, target FPS) the GPU has apart from any override."""
    row = s.get(GpuSettings, profile_id)
    return None if row is None else (row.tier, row.target_fps)


def all_current(s: Session) -> dict[str, Current]:
    return {r.profile_id: effective(r) for r in s.scalars(
        select(GpuSettings).order_by(GpuSettings.profile_id))}


def history(s: Session, profile_id: str | None = None) -> list[SettingsChange]:
    q = select(SettingsChange).order_by(SettingsChange.id)
    if profile_id is not None:
        q = q.where(SettingsChange.profile_id == profile_id)
    return list(s.scalars(q))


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
            self._rows = all_current(s)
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
