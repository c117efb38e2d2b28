"""Session reports: the idempotent insert of ingest, and the reads of the policy and dashboard."""

from __future__ import annotations

from collections.abc import Iterable
from datetime import datetime

from sqlalchemy import select
from sqlalchemy.dialects.postgresql import insert as pg_insert
from sqlalchemy.dialects.sqlite import insert as sqlite_insert
from sqlalchemy.orm import Session

from contracts.on_target import session_on_target
from service.schemas import SessionReportIn
from service.tables import SessionReport


def _drain(r: SessionReportIn) -> float | None:
    if r.charging:
        return None
    return max(r.battery_start_pct - r.battery_end_pct, 0.0) * 3600.0 / r.duration_s


def ingest(s: Session, reports: Iterable[tuple[SessionReportIn, str]]) -> tuple[int, list[str]]:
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
            "on_target": session_on_target(r.avg_fps, r.target_fps),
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


def for_version(s: Session, profile_id: str, version: int) -> list[SessionReport]:
    """The reports played on one settings version of one GPU (the policy's evidence)."""
    return list(s.scalars(select(SessionReport).where(
        SessionReport.profile_id == profile_id, SessionReport.settings_version == version)))


def dashboard_rows(s: Session, since: datetime | None) -> list[tuple]:
    """(profile, tier, install, avg_fps, on_target, drain) of every report since `since`."""
    q = select(SessionReport.profile_id, SessionReport.tier, SessionReport.install_id,
               SessionReport.avg_fps, SessionReport.on_target, SessionReport.drain_pct_per_h)
    if since is not None:
        q = q.where(SessionReport.received_at >= since)
    return [tuple(r) for r in s.execute(q)]
