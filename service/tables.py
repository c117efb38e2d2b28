"""The schema: current settings per GPU profile, their change history, and session reports."""

from __future__ import annotations

from datetime import datetime

from sqlalchemy import JSON, Boolean, DateTime, Float, ForeignKey, Integer, String, func
from sqlalchemy.orm import DeclarativeBase, Mapped, mapped_column


class Base(DeclarativeBase):
    pass


class GpuSettings(Base):
    __tablename__ = "gpu_settings"

    profile_id: Mapped[str] = mapped_column(String(64), primary_key=True)
    tier: Mapped[str] = mapped_column(String(32))
    target_fps: Mapped[int] = mapped_column(Integer)
    version: Mapped[int] = mapped_column(Integer, default=1)
    source: Mapped[str] = mapped_column(String(16))  # seed | policy | override
    override_tier: Mapped[str | None] = mapped_column(String(32), nullable=True)
    override_target_fps: Mapped[int | None] = mapped_column(Integer, nullable=True)
    changed_at: Mapped[datetime] = mapped_column(DateTime(timezone=True), server_default=func.now())


class SettingsChange(Base):
    __tablename__ = "settings_changes"

    id: Mapped[int] = mapped_column(Integer, primary_key=True, autoincrement=True)
    profile_id: Mapped[str] = mapped_column(String(64), ForeignKey("gpu_settings.profile_id"), index=True)
    version: Mapped[int] = mapped_column(Integer)
    from_tier: Mapped[str | None] = mapped_column(String(32), nullable=True)
    to_tier: Mapped[str] = mapped_column(String(32))
    target_fps: Mapped[int] = mapped_column(Integer)
    reason: Mapped[str] = mapped_column(String(500))
    at: Mapped[datetime] = mapped_column(DateTime(timezone=True), server_default=func.now())


class SessionReport(Base):
    __tablename__ = "session_reports"

    session_id: Mapped[str] = mapped_column(String(64), primary_key=True)
    install_id: Mapped[str] = mapped_column(String(64), index=True)
    gpu: Mapped[str] = mapped_column(String(256))
    profile_id: Mapped[str] = mapped_column(String(64), index=True)
    device_model: Mapped[str] = mapped_column(String(128))
    tier: Mapped[str] = mapped_column(String(32))
    settings_version: Mapped[int] = mapped_column(Integer)
    duration_s: Mapped[float] = mapped_column(Float)
    avg_fps: Mapped[float] = mapped_column(Float)
    target_fps: Mapped[int] = mapped_column(Integer)
    histogram: Mapped[dict] = mapped_column(JSON)
    battery_start_pct: Mapped[float | None] = mapped_column(Float, nullable=True)  # null: unknown
    battery_end_pct: Mapped[float | None] = mapped_column(Float, nullable=True)
    charging: Mapped[bool] = mapped_column(Boolean)
    thermal: Mapped[list] = mapped_column(JSON)
    final_tier: Mapped[str | None] = mapped_column(String(32), nullable=True)
    probe_fps: Mapped[float | None] = mapped_column(Float, nullable=True)
    drain_pct_per_h: Mapped[float | None] = mapped_column(Float, nullable=True)
    on_target: Mapped[bool] = mapped_column(Boolean)
    received_at: Mapped[datetime] = mapped_column(
        DateTime(timezone=True), server_default=func.now(), index=True
    )
