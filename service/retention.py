"""Maintenance: partitions made ahead, raw reports past the retention dropped, installs no longer
active withdrawn from the evidence. Run by each worker at start and
every `maintenance_interval_s`, and by `fidelity db maintain`; every step is idempotent, so
overlapping runs of several workers are harmless."""

from __future__ import annotations

from dataclasses import dataclass
from datetime import UTC, date, datetime, timedelta

from sqlalchemy.engine import Engine
from sqlalchemy.orm import Session, sessionmaker

from service import rollups, store
from service.config import ServiceSettings


@dataclass(frozen=True)
class MaintenanceResult:
    created: list[date]
    dropped: list[date]
    deleted_rows: int
    expired_installs: int
    cutoff: date


def maintain(engine: Engine, factory: sessionmaker[Session], cfg: ServiceSettings,
             today: date | None = None) -> MaintenanceResult:
    today = today or datetime.now(UTC).date()
    created = store.ensure_today(engine, today, cfg.partitions_ahead_days)
    cutoff = today - timedelta(days=cfg.raw_retention_days)
    with factory() as s, s.begin():
        if not store.take_maintenance_lock(s):  # another worker is at it (PostgreSQL)
            return MaintenanceResult(created, [], 0, 0, cutoff)
        dropped, rows = store.drop_before(s.connection(), cutoff)
        expired = rollups.expire_evidence(s, cutoff, cfg)
    return MaintenanceResult(created, dropped, rows, expired, cutoff)
