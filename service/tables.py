"""The schema: settings per GPU (and per release), their history, session reports, and the rollups
and evidence derived from the reports at ingest.

Raw reports (`session_reports`, partitioned by day on PostgreSQL) are kept for
`FIDELITY_RAW_RETENTION_DAYS`; everything read by the dashboard and the policy is derived from them
in the same transaction as their insert, and kept:
- `rollup_daily`: per UTC day x GPU x settings version x tier x release, sums and fixed-bin
  histograms (`service.bins`, `contracts.frame_histogram`), and the distinct installs of the day;
- `install_evidence`: per GPU x release x settings version x install, that install's sums (one vote
  per install, whatever its number of sessions) and the last two days it played (an install is new
  to a day's row when its previous day is older: no table of who played when is needed);
  `version_evidence`: per GPU x release x settings version, the votes of its installs, maintained
  as installs change their vote (the policy reads only this: one row per settings version in force).
"""

from __future__ import annotations

from datetime import date, datetime

from sqlalchemy import (
    JSON,
    BigInteger,
    Boolean,
    Column,
    Date,
    DateTime,
    Float,
    Index,
    Integer,
    String,
    Text,
    UniqueConstraint,
    func,
    text,
)
from sqlalchemy.orm import DeclarativeBase, Mapped, mapped_column

from service.bins import DRAIN_COLUMNS, FPS_COLUMNS, FRAME_COLUMNS

ALL_RELEASES = "*"  # app_version of settings that apply to every release without its own


class Base(DeclarativeBase):
    pass


class GpuSettings(Base):
    """A GPU's settings for one release (`app_version`), or for every release (`*`)."""

    __tablename__ = "gpu_settings"

    profile_id: Mapped[str] = mapped_column(String(64), primary_key=True)
    app_version: Mapped[str] = mapped_column(String(64), primary_key=True, default=ALL_RELEASES)
    tier: Mapped[str] = mapped_column(String(32))
    target_fps: Mapped[int] = mapped_column(Integer)
    version: Mapped[int] = mapped_column(Integer, default=1)
    source: Mapped[str] = mapped_column(String(16))  # seed | policy | override | default
    override_tier: Mapped[str | None] = mapped_column(String(32), nullable=True)
    override_target_fps: Mapped[int | None] = mapped_column(Integer, nullable=True)
    changed_at: Mapped[datetime] = mapped_column(DateTime(timezone=True), server_default=func.now())


class SettingsChange(Base):
    """Every settings version ever served: (profile, version) is unique across releases."""

    __tablename__ = "settings_changes"
    __table_args__ = (UniqueConstraint("profile_id", "version", name="uq_settings_changes_version"),)

    id: Mapped[int] = mapped_column(Integer, primary_key=True, autoincrement=True)
    profile_id: Mapped[str] = mapped_column(String(64), index=True)
    app_version: Mapped[str] = mapped_column(String(64), default=ALL_RELEASES)
    version: Mapped[int] = mapped_column(Integer)
    from_tier: Mapped[str | None] = mapped_column(String(32), nullable=True)
    to_tier: Mapped[str] = mapped_column(String(32))
    target_fps: Mapped[int] = mapped_column(Integer)
    reason: Mapped[str] = mapped_column(Text)  # whole: the pages shorten, never the store
    at: Mapped[datetime] = mapped_column(DateTime(timezone=True), server_default=func.now())


Index("ix_settings_changes_at", SettingsChange.__table__.c.at)  # the policy's and the dashboard's window


class Release(Base):
    """A release of the game the admin registered: only these have evidence, settings and rollups
    of their own; a report naming another counts toward every release's ('*')."""

    __tablename__ = "releases"

    app_version: Mapped[str] = mapped_column(String(64), primary_key=True)
    note: Mapped[str] = mapped_column(String(200), default="")
    registered_at: Mapped[datetime] = mapped_column(DateTime(timezone=True), server_default=func.now())


class SessionReport(Base):
    """One session as reported (checked for plausibility), keyed by install: session ids are the
    install's own. On PostgreSQL the table is partitioned by day of `received_at`."""

    __tablename__ = "session_reports"

    install_id: Mapped[str] = mapped_column(String(64), primary_key=True)
    session_id: Mapped[str] = mapped_column(String(64), primary_key=True)
    received_at: Mapped[datetime] = mapped_column(DateTime(timezone=True), primary_key=True, index=True)
    profile_id: Mapped[str] = mapped_column(String(64))
    gpu: Mapped[str] = mapped_column(String(256))
    device_model: Mapped[str] = mapped_column(String(128))
    os: Mapped[str] = mapped_column(String(64), default="")
    app_version: Mapped[str] = mapped_column(String(64), default="")
    tier: Mapped[str] = mapped_column(String(32))
    settings_version: Mapped[int] = mapped_column(Integer)
    target_fps: Mapped[int] = mapped_column(Integer)
    duration_s: Mapped[float] = mapped_column(Float)
    avg_fps: Mapped[float] = mapped_column(Float)
    frames: Mapped[int] = mapped_column(BigInteger)
    frame_counts: Mapped[list] = mapped_column(JSON)  # in contracts.frame_histogram's layout
    # the first minute's part of frame_counts (null: not reported; contracts.session_metrics)
    first_minute_counts: Mapped[list | None] = mapped_column(JSON, nullable=True)
    battery_start_pct: Mapped[float | None] = mapped_column(Float, nullable=True)  # null: unknown
    battery_end_pct: Mapped[float | None] = mapped_column(Float, nullable=True)
    charging: Mapped[bool] = mapped_column(Boolean)
    drain_pct_per_h: Mapped[float | None] = mapped_column(Float, nullable=True)
    on_target: Mapped[bool] = mapped_column(Boolean)
    final_tier: Mapped[str | None] = mapped_column(String(32), nullable=True)
    probe_fps: Mapped[float | None] = mapped_column(Float, nullable=True)
    thermal: Mapped[list] = mapped_column(JSON)


class SessionKey(Base):
    """Idempotency: one row per (install, session) ever stored, with a hash of its content, so a
    retry is a duplicate and a different report under the same id a conflict (409). Unpartitioned
    (PostgreSQL cannot enforce uniqueness across partitions); deleted with the raw rows."""

    __tablename__ = "session_keys"

    install_id: Mapped[str] = mapped_column(String(64), primary_key=True)
    session_id: Mapped[str] = mapped_column(String(64), primary_key=True)
    content_hash: Mapped[str] = mapped_column(String(64))
    day: Mapped[date] = mapped_column(Date, index=True)


ROLLUP_KEY = ("day", "profile_id", "settings_version", "tier", "app_version")


_ZERO = text("0")  # sums start at zero: an upsert names only the columns a batch adds to


class RollupDaily(Base):
    __tablename__ = "rollup_daily"

    day: Mapped[date] = mapped_column(Date, primary_key=True)
    profile_id: Mapped[str] = mapped_column(String(64), primary_key=True)
    settings_version: Mapped[int] = mapped_column(Integer, primary_key=True)
    tier: Mapped[str] = mapped_column(String(32), primary_key=True)
    app_version: Mapped[str] = mapped_column(String(64), primary_key=True)
    sessions: Mapped[int] = mapped_column(Integer, server_default=_ZERO)
    installs: Mapped[int] = mapped_column(Integer, server_default=_ZERO)  # distinct on this day and key
    on_target: Mapped[int] = mapped_column(Integer, server_default=_ZERO)  # sessions on target
    counted: Mapped[int] = mapped_column(Integer, server_default=_ZERO)  # long enough for the policy
    duration_s: Mapped[float] = mapped_column(Float, server_default=_ZERO)
    frames: Mapped[int] = mapped_column(BigInteger, server_default=_ZERO)
    slow_frames: Mapped[int] = mapped_column(BigInteger, server_default=_ZERO)  # over the target's time
    # the named session metrics (contracts.session_metrics); each with the sessions it was known of
    # (rows from before migration 0009 know neither until `analytics rebuild`)
    held_tier: Mapped[int] = mapped_column(Integer, server_default=_ZERO)  # held the tier served
    held_known: Mapped[int] = mapped_column(Integer, server_default=_ZERO)
    slow_sessions: Mapped[int] = mapped_column(Integer, server_default=_ZERO)  # Android vitals
    vitals_sessions: Mapped[int] = mapped_column(Integer, server_default=_ZERO)  # judged for it
    fps_sum: Mapped[float] = mapped_column(Float, server_default=_ZERO)
    drain_sum: Mapped[float] = mapped_column(Float, server_default=_ZERO)
    drain_n: Mapped[int] = mapped_column(Integer, server_default=_ZERO)


for _name in FRAME_COLUMNS:
    RollupDaily.__table__.append_column(Column(_name, BigInteger, nullable=False, server_default=_ZERO))
for _name in (*FPS_COLUMNS, *DRAIN_COLUMNS):
    RollupDaily.__table__.append_column(Column(_name, Integer, nullable=False, server_default=_ZERO))
Index("ix_rollup_daily_profile_day", RollupDaily.__table__.c.profile_id, RollupDaily.__table__.c.day)


EVIDENCE_KEY = ("profile_id", "app_version", "settings_version")


class InstallVote(Base):
    """One install's vote for a GPU x release x settings version (its median session; the policy's
    evidence); a rollout's per-install evidence is `service.rollouts.evidence.InstallEvidence`."""

    __tablename__ = "install_evidence"

    profile_id: Mapped[str] = mapped_column(String(64), primary_key=True)
    app_version: Mapped[str] = mapped_column(String(64), primary_key=True)
    settings_version: Mapped[int] = mapped_column(Integer, primary_key=True)
    install_id: Mapped[str] = mapped_column(String(64), primary_key=True)
    sessions: Mapped[int] = mapped_column(Integer, default=0)
    counted: Mapped[int] = mapped_column(Integer, default=0)  # long enough to say anything
    missed: Mapped[int] = mapped_column(Integer, default=0)  # counted, and missed the margin
    long: Mapped[int] = mapped_column(Integer, default=0)  # long enough to prove sustained room
    room: Mapped[int] = mapped_column(Integer, default=0)  # long, and had room for the next tier
    drain_sum: Mapped[float] = mapped_column(Float, default=0.0)
    drain_n: Mapped[int] = mapped_column(Integer, default=0)
    last_day: Mapped[date] = mapped_column(Date, index=True)
    prev_day: Mapped[date | None] = mapped_column(Date, nullable=True)  # last_day before the last update


class VersionEvidence(Base):
    __tablename__ = "version_evidence"

    profile_id: Mapped[str] = mapped_column(String(64), primary_key=True)
    app_version: Mapped[str] = mapped_column(String(64), primary_key=True)
    settings_version: Mapped[int] = mapped_column(Integer, primary_key=True)
    installs: Mapped[int] = mapped_column(Integer, default=0)  # installs with a counted session
    missed: Mapped[int] = mapped_column(Integer, default=0)  # ... whose median session missed
    long_installs: Mapped[int] = mapped_column(Integer, default=0)  # installs with a long session
    room: Mapped[int] = mapped_column(Integer, default=0)  # ... whose median long session had room
    drain_installs: Mapped[int] = mapped_column(Integer, default=0)  # installs with a drain figure
    drain_over: Mapped[int] = mapped_column(Integer, default=0)  # ... mean drain over the limit
    drain_high: Mapped[int] = mapped_column(Integer, default=0)  # ... over 0.8 x the limit
    sessions: Mapped[int] = mapped_column(Integer, default=0)  # counted sessions
    long_sessions: Mapped[int] = mapped_column(Integer, default=0)


class PolicyLock(Base):
    """One row; a policy run holds it for its transaction (SQLite: the write lock it takes)."""

    __tablename__ = "policy_lock"

    id: Mapped[int] = mapped_column(Integer, primary_key=True)
    at: Mapped[datetime | None] = mapped_column(DateTime(timezone=True), nullable=True)


class AuthEpoch(Base):
    """A principal's login epoch (`service.web.auth`): cookies carry it; a logout raises it."""

    __tablename__ = "auth_epochs"

    principal: Mapped[str] = mapped_column(String(16), primary_key=True)  # dashboard | admin
    epoch: Mapped[int] = mapped_column(Integer)


class RateBucket(Base):
    """A token bucket every replica shares (`service.fleet_limits`, PostgreSQL only): an install's
    reports (`install`), a source address's failed credentials (`auth`)."""

    __tablename__ = "rate_buckets"

    scope: Mapped[str] = mapped_column(String(8), primary_key=True)  # install | auth
    name: Mapped[str] = mapped_column(String(128), primary_key=True)  # the install id, the address
    tokens: Mapped[float] = mapped_column(Float)
    at: Mapped[datetime] = mapped_column(DateTime(timezone=True))  # when `tokens` was true
