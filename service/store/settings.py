"""Per-GPU settings: the rows in force (per release, or for every release), every version ever
served, the change history, and the cache every worker serves and checks reports from.

What a release R of the game gets on GPU P, first match wins: an admin pin for (P, R); an admin
pin for P and every release; what the policy learned for (P, R) from R's own evidence; P's settings
for every release (the seed). Versions are numbered per GPU across releases (and across the GPU's
per-SoC rows, `service.soc_settings`), so a report's (GPU, settings_version) names exactly what it
was served.

Releases are registered by an admin (`PUT /v1/admin/releases/{app_version}`, or by pinning settings
for one): a release name is any string a client sends, and 20 invented installs per invented
release made a settings version per GPU and release in one policy run. A report naming an
unregistered release counts toward every release's settings ('*'), so invented names create no
settings versions and no rows of their own anywhere.

Nothing here reads the whole history: what a version served is found by primary key, the
history by GPU and time window (both indexed).
"""

from __future__ import annotations

import logging
import threading
import time
from collections import OrderedDict
from collections.abc import Callable, Iterable
from dataclasses import dataclass
from datetime import UTC, datetime

from sqlalchemy import func, or_, select, tuple_
from sqlalchemy.orm import Session, sessionmaker

from service.soc_settings import SEP, gpu_of
from service.store.batch import chunks
from service.tables import ALL_RELEASES, GpuSettings, Release, SettingsChange

log = logging.getLogger("fidelity.service")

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


def served_at(s: Session, keys: Iterable[tuple[str, int]]) -> dict[tuple[str, int], Served]:
    """What each (GPU, version) of `keys` served, by primary key (the unique (profile, version)
    index); keys never served are absent."""
    t = SettingsChange
    out: dict[tuple[str, int], Served] = {}
    for part in chunks(sorted(set(keys)), 500):
        q = select(t.profile_id, t.version, t.to_tier, t.target_fps, t.app_version).where(
            tuple_(t.profile_id, t.version).in_(list(part)))
        for pid, v, tier, target, rel in s.execute(q):
            out[(pid, v)] = Served(tier, target, rel)
    return out


def history(s: Session, profile_id: str | None = None, since: datetime | None = None) -> list[SettingsChange]:
    """Changes oldest first, of one GPU or all, from `since` (indexed: bounded by the window)."""
    q = select(SettingsChange).order_by(SettingsChange.id)
    if profile_id is not None:
        q = q.where(SettingsChange.profile_id == profile_id)
    if since is not None:
        q = q.where(SettingsChange.at >= since)
    return list(s.scalars(q))


def changes_of(s: Session, profile_ids: Iterable[str], since: datetime,
               versions: Iterable[tuple[str, int]] = ()) -> list[SettingsChange]:
    """The changes of these GPUs from `since`, and those that made the given (GPU, version)s
    whenever they were made; oldest first. The policy's read: a window, never the whole history."""
    pids = sorted(set(profile_ids))
    found: dict[int, SettingsChange] = {}
    for part in chunks(pids, 500):
        q = select(SettingsChange).where(SettingsChange.at >= since, SettingsChange.profile_id.in_(list(part)))
        found.update((c.id, c) for c in s.scalars(q))
    for part in chunks(sorted(set(versions)), 500):
        key = tuple_(SettingsChange.profile_id, SettingsChange.version)
        q = select(SettingsChange).where(key.in_(list(part)))
        found.update((c.id, c) for c in s.scalars(q))
    return [found[i] for i in sorted(found)]


def releases(s: Session) -> list[Release]:
    return list(s.scalars(select(Release).order_by(Release.app_version)))


def register_release(s: Session, app_version: str, note: str = "") -> tuple[Release, bool]:
    """Register a release (idempotent); returns it and whether it is new."""
    r = s.get(Release, app_version)
    if r is not None:
        return r, False
    r = Release(app_version=app_version, note=note[:200], registered_at=datetime.now(UTC))
    s.add(r)
    s.flush()
    return r, True


def unregister_release(s: Session, app_version: str) -> bool:
    """Forget a release (False: it was not registered). Its own settings rows must be gone."""
    r = s.get(Release, app_version)
    if r is None:
        return False
    s.delete(r)
    s.flush()
    return True


def release_rows(s: Session, app_version: str) -> int:
    return int(s.scalar(select(func.count()).select_from(GpuSettings).where(
        GpuSettings.app_version == app_version)) or 0)


class SettingsCache:
    """Every GPU's settings rows and the registered releases, reloaded at most every `ttl_s` (one
    bounded read: a row per GPU and release with settings of its own), and what settings versions
    served, by primary key on demand. A version is looked up once per reload period at most,
    found or not (a bounded LRU, negative entries included), so reports naming versions that were
    never served cost one indexed lookup each and never a reload; one created by another worker a
    moment ago is found by its first lookup (a miss is kept for `miss_reload_s` only).

    Requests never wait for a reload but the first (stale-while-revalidate): one that finds the
    snapshot older than `ttl_s` starts a reload in a thread of its own, unless one is running, and
    is answered from the snapshot loaded; the reload swaps the new one in when done. One reload
    runs at a time (`refresh` waits for a running one, then reads anew). At thousands of requests a
    second, every request that found the cache stale had run its own reload: each expiry started
    dozens at once and the requests queued behind them (p99 200-300 ms at 2,400-4,700 req/s).
    A write through this worker (`invalidate`) reloads before its answer goes out, so what it
    changed is served from the next request on; `ttl_s` 0 (the tests: every request sees the
    database as it is) makes each request wait for a reload that began after it came."""

    def __init__(self, factory: sessionmaker[Session], ttl_s: float, miss_reload_s: float = 1.0,
                 max_versions: int = 65536) -> None:
        self.factory = factory
        self.ttl_s = ttl_s
        self.miss_reload_s = miss_reload_s
        self.max_versions = max_versions
        self._loaded = -1e18
        self._ever_loaded = False
        self._rows: dict[tuple[str, str], Current] = {}
        self._releases: frozenset[str] = frozenset()
        # (GPU, version) -> (what it served or None, monotonic time looked up)
        self._versions: OrderedDict[tuple[str, int], tuple[Served | None, float]] = OrderedDict()
        self._lock = threading.Lock()
        self._reloading = threading.Lock()  # held by the one reload running (single flight)
        self.also: list[Callable[[Session], None]] = []  # loaded with the rows (running rollouts)
        self.lookups = 0  # versions looked up by primary key (the bench and the tests read it)
        self.reloads = 0
        self.background_reloads = 0  # of those, started by a request that was not kept waiting

    def invalidate(self) -> None:
        """After a write through this worker: reload now, in the writer's thread (waiting for a
        reload already running, which may have read before the write), so that every request after
        the write's answer sees it. The requests meanwhile are served the snapshot."""
        self.refresh()

    def stale(self) -> bool:
        return time.monotonic() - self._loaded > self.ttl_s

    def serves_stale(self) -> bool:
        """Whether a request that finds the cache stale is answered from the snapshot (and
        `revalidate`s): there is one, and a stale one is allowed (`ttl_s` > 0)."""
        return self._ever_loaded and self.ttl_s > 0

    def ensure(self) -> None:
        """The request path's one call, for a caller in a worker thread: nothing when fresh; when
        stale, a background reload (`revalidate`) or, with nothing to serve meanwhile, the wait for
        one (`refresh_if_stale`). The event loop uses `serves_stale` and `revalidate` itself, and
        waits in the thread pool."""
        if not self.stale():
            return
        if self.serves_stale():
            self.revalidate()
        else:
            self.refresh_if_stale()

    def revalidate(self) -> bool:
        """Start a reload in a thread of its own unless one is running (never waits); True if it
        started one."""
        if not self._reloading.acquire(blocking=False):
            return False
        try:
            threading.Thread(target=self._reload_in_background, name="settings-reload", daemon=True).start()
        except BaseException:
            self._reloading.release()
            raise
        return True

    def _reload_in_background(self) -> None:
        try:
            if self.stale():  # an `invalidate` may have reloaded since the request looked
                self._load()
                self.background_reloads += 1
        except Exception:  # the snapshot stays; the next request that finds it stale tries again
            log.exception("settings reload failed; serving the settings loaded before")
        finally:
            self._reloading.release()

    def refresh(self) -> None:
        """Reload now, in this thread: after any reload running, so what was committed before
        the call is in what it loads."""
        with self._reloading:
            self._load()

    def refresh_if_stale(self) -> None:
        """Wait for a reload, and run one unless another made the cache fresh meanwhile (the first
        load: the requests that came before it share one)."""
        with self._reloading:
            if self.stale():
                self._load()

    def _load(self) -> None:
        now = time.monotonic()
        with self.factory() as s:
            rows, rels = all_rows(s), frozenset(r.app_version for r in releases(s))
            in_force = served_at(s, {(c.profile_id, c.version) for c in rows.values()})
            for load in self.also:
                load(s)
        with self._lock:
            self._rows, self._releases = rows, rels
            self._loaded = now  # what was looked up before counts as stale (a test resets the database)
            self._ever_loaded = True
            for key, got in in_force.items():  # the versions most reports name: no lookup at all
                self._remember(key, got, now)
            self.reloads += 1

    def _remember(self, key: tuple[str, int], got: Served | None, now: float) -> None:
        self._versions[key] = (got, now)
        self._versions.move_to_end(key)
        while len(self._versions) > self.max_versions:
            self._versions.popitem(last=False)

    def _cached(self, key: tuple[str, int], now: float) -> tuple[bool, Served | None]:
        hit = self._versions.get(key)
        if hit is None or hit[1] < self._loaded or (hit[0] is None and now - hit[1] >= self.miss_reload_s):
            return False, None
        self._versions.move_to_end(key)
        return True, hit[0]

    def prefetch(self, keys: Iterable[tuple[str, int]]) -> dict[tuple[str, int], Served]:
        """Look up, in one query, the versions of `keys` not cached (a batch of reports); returns
        those of them that were served."""
        now = time.monotonic()
        with self._lock:
            todo = {k for k in keys if not self._cached(k, now)[0]}
        if not todo:
            return {}
        with self.factory() as s:
            found = served_at(s, todo)
        with self._lock:
            self.lookups += len(todo)
            for k in todo:
                self._remember(k, found.get(k), now)
        return found

    def peek(self, profile_id: str, app_version: str = ALL_RELEASES) -> Current | None:
        """What is loaded, stale or not (never queries)."""
        return pick(self._rows, profile_id, app_version)

    def known_release(self, app_version: str) -> bool:
        """A registered release, or '' (reports that name none)."""
        return app_version == "" or app_version in self._releases

    def served(self, profile_id: str, version: int) -> Served | None:
        """What (GPU, version) served, None if never: cached, else one primary-key lookup."""
        key = (profile_id, version)
        now = time.monotonic()
        with self._lock:
            known, got = self._cached(key, now)
        if not known:
            got = self.prefetch([key]).get(key)
        return got


def _next_version(s: Session, profile_id: str) -> int:
    # the GPU's row for every release is locked first (FOR UPDATE): version numbers of one GPU are
    # handed out one at a time, whichever release, and whichever of its SoCs' rows
    # (`service.soc_settings`: `<gpu>@<soc>`), they are for, so that a (GPU, version) names one
    # thing served to any phone with that GPU
    gpu = gpu_of(profile_id)
    s.get(GpuSettings, (gpu, ALL_RELEASES), with_for_update=True)
    t = SettingsChange
    top = s.scalar(select(func.max(t.version)).where(
        or_(t.profile_id == gpu, t.profile_id.startswith(gpu + SEP, autoescape=True))))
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
                         from_tier=from_tier, to_tier=tier, target_fps=target_fps, reason=reason,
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
                         target_fps=now.target_fps, reason=reason, at=r.changed_at)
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
                         target_fps=now.target_fps if now else FALLBACK_TARGET, reason=reason,
                         at=datetime.now(UTC))
    s.add(rec)
    s.flush()
    return rec
