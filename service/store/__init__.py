"""Storage: every read and write of the database, and the only package of the service that speaks
SQL (routers, policy, rollups, dashboard, seeding and the CLI call these functions).

- `settings`: settings per GPU and release, every version served, history, each worker's cache;
- `reports`: the idempotent insert of session reports (per-install ids, conflicts), the rebuild's read;
- `rollups`: additive upserts of the rollups and evidence, the dashboard's and the policy's reads;
- `partitions`: PostgreSQL daily partitions, retention of raw reports on both backends;
- `locks`: one policy run at a time, the rebuild's hold; `health`: the readiness ping.
"""

from service.store.health import ping
from service.store.locks import lock_rollups, take_maintenance_lock, take_policy_lock
from service.store.partitions import drop_before, ensure_partitions, ensure_today, partition_days
from service.store.reports import Conflict, days_with_reports, insert, rows_of_day
from service.store.rollups import (
    add_daily,
    add_install_sums,
    add_votes,
    clear_from,
    daily_sums,
    delete_installs,
    expired_installs,
    version_evidence,
)
from service.store.settings import (
    FALLBACK_TARGET,
    FALLBACK_TIER,
    Current,
    Served,
    SettingsCache,
    all_current,
    all_rows,
    change,
    current,
    delete_row,
    effective,
    history,
    learned,
    pick,
    row,
    served_versions,
    set_override,
)

__all__ = [
    "FALLBACK_TARGET", "FALLBACK_TIER", "Conflict", "Current", "Served", "SettingsCache", "add_daily",
    "add_install_sums", "add_votes", "all_current", "all_rows", "change", "clear_from",
    "current", "daily_sums", "days_with_reports", "delete_installs", "delete_row", "drop_before",
    "effective", "ensure_partitions", "ensure_today", "expired_installs", "history", "insert",
    "learned", "lock_rollups", "partition_days", "pick", "ping", "row", "rows_of_day",
    "served_versions", "set_override", "take_maintenance_lock", "take_policy_lock", "version_evidence",
]
