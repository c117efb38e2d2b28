"""Maintenance: partitions made ahead, raw reports past the retention dropped, installs no longer
active withdrawn from the evidence, shared rate buckets full again deleted (PostgreSQL). Run by
each worker at start and every `maintenance_interval_s`, and by `fidelity db maintain`; one run at
a time (PostgreSQL: an advisory lock; SQLite: each step takes the write lock), and every step is
idempotent.

Ingest never waits for a whole run: each step is a short transaction of its own (a partition
detached, then dropped; at most `maintenance_batch` idempotency keys, raw rows or expired installs)
and commits before the next starts. A run that stops half-way leaves a consistent database, and
the next one carries on."""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from datetime import UTC, date, datetime, timedelta

from sqlalchemy.engine import Engine
from sqlalchemy.orm import Session, sessionmaker

from service import fleet_limits, rollups, store
from service.config import ServiceSettings

Step = Callable[[str, int], None]  # (what: "partition" | "reports" | "keys" | "installs" | "buckets", how many)


@dataclass(frozen=True)
class MaintenanceResult:
    created: list[date]
    dropped: list[date]
    deleted_rows: int
    expired_installs: int
    cutoff: date
    deleted_keys: int = 0
    deleted_buckets: int = 0  # shared rate buckets full again (PostgreSQL: service.fleet_limits)
    skipped: bool = False  # another worker held the maintenance lock (PostgreSQL)


def _batches(factory: sessionmaker[Session], work: Callable[[Session], int], limit: int, what: str,
             on_step: Step | None) -> int:
    """Run `work` (at most `limit` rows) in transactions of its own until a batch comes up short."""
    total = 0
    while True:
        with factory() as s, s.begin():
            store.write_lock(s)
            n = work(s)
        total += n
        if on_step is not None:
            on_step(what, n)
        if n < limit:
            return total


def maintain(engine: Engine, factory: sessionmaker[Session], cfg: ServiceSettings,
             today: date | None = None, on_step: Step | None = None) -> MaintenanceResult:
    """`on_step` is called after each step has committed (progress; the tests probe ingest there)."""
    today = today or datetime.now(UTC).date()
    cutoff = today - timedelta(days=cfg.raw_retention_days)
    n = cfg.maintenance_batch
    with store.maintenance_lock(engine) as held:
        if not held:  # another worker (or replica) is at it, partitions first
            return MaintenanceResult([], [], 0, 0, cutoff, skipped=True)
        # under the lock: N workers starting on a fresh database made the same partitions at once
        created = store.ensure_today(engine, today, cfg.partitions_ahead_days)
        dropped = []
        for day in store.partitions_before(engine, cutoff):
            store.drop_partition(engine, day)
            dropped.append(day)
            if on_step is not None:
                on_step("partition", 1)
        rows = 0  # partitioned (PostgreSQL): the drops did it
        if not store.partitioned(engine):
            rows = _batches(factory, lambda s: store.delete_reports_before(s, cutoff, n), n, "reports",
                            on_step)
        keys = _batches(factory, lambda s: store.delete_keys_before(s, cutoff, n), n, "keys", on_step)
        expired = _batches(factory, lambda s: rollups.expire_evidence(s, cutoff, cfg, n), n, "installs",
                           on_step)
        buckets = 0
        if engine.dialect.name == "postgresql":
            buckets = _batches(factory, lambda s: fleet_limits.prune(s, cfg, n), n, "buckets", on_step)
    return MaintenanceResult(created, dropped, rows, expired, cutoff, keys, buckets)
