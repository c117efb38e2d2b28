"""Per-GPU settings: the rows in force (per release, or for every release), every version ever
served, the change history, and the cache every worker serves and checks reports from.

What a release R of the game gets on GPU P, first match wins: an admin pin for (P, R); an admin
pin for P and every release; what the policy learned for (P, R) from R's own evidence; P's settings
for every release (the seed). Versions are numbered per GPU across releases, so a report's
(GPU, settings_version) names exactly what it was served.
"""

from __future__ import annotations

import threading
import time
from collections.abc import Callable
from dataclasses import dataclass
from datetime import UTC, datetime

from sqlalchemy import func, select
from sqlalchemy.orm import Session, sessionmaker

from service.tables import ALL_RELEASES, GpuSettings, SettingsChange

# what a GPU nobody has seeded yet is served, as settings_version 0: conservative until it is
FALLBACK_TIER = "low"
FALLBACK_TARGET = 30


@dataclass(frozen=True)
class Current:
    """The settings one row gives: its learned tier, or its override when pinned."""

    profile_id: str
    app_version: str  # the row's release, or ALL_RELEASES
    tier: str
    target_fps: int
    version: int
    source: str
    override: bool
    changed_at: datetime | None = None


@dataclass(frozen=True)
class Served:
    """What one settings version of a GPU served (for checking reports against it)."""

    tier: str
    target_fps: int
    app_version: str  # the release it was served to, or ALL_RELEASES


def effective(row: GpuSettings) -> Current:
    at = row.changed_at
    if at is not None and at.tzinfo is None:  # SQLite hands back naive UTC
        at = at.replace(tzinfo=UTC)
    if row.override_tier is not None:
        return Current(row.profile_id, row.app_version, row.override_tier,
                       row.override_target_fps or row.target_fps, row.version, "override", True, at)
    return Current(row.profile_id, row.app_version, row.tier, row.target_fps, row.version, row.source,
                   False, at)


def pick(rows: dict[tuple[str, str], Current], profile_id: str, app_version: str) -> Current | None:
    """The settings release `app_version` gets on `profile_id` (see the module docstring)."""
    own = rows.get((profile_id, app_version)) if app_version != ALL_RELEASES else None
    wide = rows.get((profile_id, ALL_RELEASES))
    if own is not None and own.override:
        return own
    if wide is not None and wide.override:
        return wide
    return own or wide


def all_rows(s: Session) -> dict[tuple[str, str], Current]:
    return {(r.profile_id, r.app_version): effective(r) for r in s.scalars(
        select(GpuSettings).order_by(GpuSettings.profile_id, GpuSettings.app_version))}


def current(s: Session, profile_id: str, app_version: str = ALL_RELEASES) -> Current | None:
    rows = {(r.profile_id, r.app_version): effective(r) for r in s.scalars(
        select(GpuSettings).where(GpuSettings.profile_id == profile_id))}
    return pick(rows, profile_id, app_version)


def row(s: Session, profile_id: str, app_version: str = ALL_RELEASES) -> Current | None:
    """One row as stored (no fallback to the GPU's settings for every release)."""
    r = s.get(GpuSettings, (profile_id, app_version))
    return None if r is None else effective(r)


def learned(s: Session, profile_id: str) -> tuple[str, int] | None:
    """(tier, target FPS) of the GPU's settings for every release, apart from any override."""
    r = s.get(GpuSettings, (profile_id, ALL_RELEASES))
    return None if r is None else (r.tier, r.target_fps)


def all_current(s: Session) -> dict[str, Current]:
    """Every GPU's settings for every release (what a release without its own gets)."""
    return {pid: c for (pid, rel), c in all_rows(s).items() if rel == ALL_RELEASES}


def served_versions(s: Session) -> dict[tuple[str, int], Served]:
    return {(c.profile_id, c.version): Served(c.to_tier, c.target_fps, c.app_version)
            for c in s.scalars(select(SettingsChange))}


def history(s: Session, profile_id: str | None = None, since: datetime | None = None) -> list[SettingsChange]:
    q = select(SettingsChange).order_by(SettingsChange.id)
    if profile_id is not None:
        q = q.where(SettingsChange.profile_id == profile_id)
    if since is not None:
        q = q.where(SettingsChange.at >= since)
    return list(s.scalars(q))


class SettingsCache:
    """Every GPU's settings rows and served versions, reloaded at most every `ttl_s` (two queries
    for all); a report naming a version this worker has not seen yet triggers a reload, at most
    once per `miss_reload_s` (a version created by another worker a moment ago is then known)."""

    def __init__(self, factory: sessionmaker[Session], ttl_s: float, miss_reload_s: float = 1.0) -> None:
        self.factory = factory
        self.ttl_s = ttl_s
        self.miss_reload_s = miss_reload_s
        self._loaded = -1e18
        self._rows: dict[tuple[str, str], Current] = {}
        self._served: dict[tuple[str, int], Served] = {}
        self._lock = threading.Lock()
        self.also: list[Callable[[Session], None]] = []  # loaded with the rows (running rollouts)

    def invalidate(self) -> None:
        self._loaded = -1e18

    def stale(self) -> bool:
        return time.monotonic() - self._loaded > self.ttl_s

    def refresh(self) -> None:
        now = time.monotonic()
        with self.factory() as s:
            rows, served = all_rows(s), served_versions(s)
            for load in self.also:
                load(s)
        self._rows, self._served = rows, served
        self._loaded = now

    def peek(self, profile_id: str, app_version: str = ALL_RELEASES) -> Current | None:
        """What is loaded, stale or not (never queries)."""
        return pick(self._rows, profile_id, app_version)

    def served(self, profile_id: str, version: int) -> Served | None:
        """What (GPU, version) served; reloads once on a miss (rate-limited), never more."""
        got = self._served.get((profile_id, version))
        if got is None:
            with self._lock:
                if time.monotonic() - self._loaded > self.miss_reload_s:
                    self.refresh()
            got = self._served.get((profile_id, version))
        return got


def _next_version(s: Session, profile_id: str) -> int:
    # the row for every release is locked first (FOR UPDATE): version numbers of one GPU are
    # handed out one at a time, whichever release they are for
    s.get(GpuSettings, (profile_id, ALL_RELEASES), with_for_update=True)
    top = s.scalar(select(func.max(SettingsChange.version)).where(SettingsChange.profile_id == profile_id))
    return int(top or 0) + 1


def change(
    s: Session, profile_id: str, tier: str, target_fps: int, source: str, reason: str,
    app_version: str = ALL_RELEASES,
) -> SettingsChange:
    """Set the (non-override) settings of a GPU for one release (or every release), give them a
    new version and record why."""
    version = _next_version(s, profile_id)
    r = s.get(GpuSettings, (profile_id, app_version), with_for_update=True)
    if r is None:
        before = current(s, profile_id, app_version)
        r = GpuSettings(profile_id=profile_id, app_version=app_version, tier=tier,
                        target_fps=target_fps, version=version, source=source)
        s.add(r)
        from_tier = before.tier if before is not None else None
    else:
        from_tier = r.tier
    r.version = version
    r.tier, r.target_fps, r.source = tier, target_fps, source
    r.changed_at = datetime.now(UTC)
    rec = SettingsChange(profile_id=profile_id, app_version=app_version, version=version,
                         from_tier=from_tier, to_tier=tier, target_fps=target_fps, reason=reason[:500],
                         at=r.changed_at)
    s.add(rec)
    s.flush()
    return rec


def set_override(s: Session, profile_id: str, tier: str | None, target_fps: int | None, reason: str,
                 app_version: str = ALL_RELEASES) -> SettingsChange:
    """Pin (tier given) or unpin (None) a GPU's settings for one release or every release; the
    row must exist (`change` creates it)."""
    version = _next_version(s, profile_id)
    r = s.get(GpuSettings, (profile_id, app_version), with_for_update=True)
    if r is None:
        raise KeyError((profile_id, app_version))
    before = current(s, profile_id, app_version)
    r.override_tier, r.override_target_fps = tier, target_fps
    r.version = version
    r.changed_at = datetime.now(UTC)
    s.flush()
    now = effective(r)
    rec = SettingsChange(profile_id=profile_id, app_version=app_version, version=version,
                         from_tier=before.tier if before else None, to_tier=now.tier,
                         target_fps=now.target_fps, reason=reason[:500], at=r.changed_at)
    s.add(rec)
    s.flush()
    return rec


def delete_row(s: Session, profile_id: str, app_version: str, reason: str) -> SettingsChange:
    """Drop a release's own row (made only to hold a pin): the release falls back to the GPU's
    settings for every release again, which the history records."""
    r = s.get(GpuSettings, (profile_id, app_version), with_for_update=True)
    if r is None:
        raise KeyError((profile_id, app_version))
    before = effective(r)
    s.delete(r)
    s.flush()
    now = current(s, profile_id, app_version)
    version = _next_version(s, profile_id)
    rec = SettingsChange(profile_id=profile_id, app_version=app_version, version=version,
                         from_tier=before.tier, to_tier=now.tier if now else FALLBACK_TIER,
                         target_fps=now.target_fps if now else FALLBACK_TARGET, reason=reason[:500],
                         at=datetime.now(UTC))
    s.add(rec)
    s.flush()
    return rec
