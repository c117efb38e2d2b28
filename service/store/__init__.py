"""Storage: every read and write of the database, and the only package of the service that speaks
SQL (routers, policy, rollups, dashboard, seeding and the CLI call these functions).

- `settings`: settings per GPU and release, registered releases, versions served (by key), the
  history (by window), each worker's cache;
- `reports`: the idempotent insert of session reports (per-install ids, conflicts), the rebuild's read;
- `rollups`: additive upserts of the rollups and evidence, the dashboard's and the policy's reads;
- `partitions`: PostgreSQL daily partitions, retention of raw reports on both backends;
- `locks`: one policy run and one maintenance run at a time, the rebuild's hold, the one lock order
  of every writer, lock failures (503); `health`: the readiness ping;
- `rate_buckets`: the token buckets every replica shares (PostgreSQL; `service.fleet_limits`).
"""

from service.store.batch import commit_in_pipeline, pipeline
from service.store.health import ping
from service.store.locks import (
    bound_waits,
    lock_failure,
    lock_rollups,
    maintenance_lock,
    take_policy_lock,
    write_lock,
)
from service.store.partitions import (
    delete_keys_before,
    delete_reports_before,
    drop_partition,
    ensure_partitions,
    ensure_today,
    partition_days,
    partitioned,
    partitions_before,
)
from service.store.reports import Conflict, days_with_reports, insert, rows_of_day
from service.store.rollups import (
    add_daily,
    add_install_sums,
    add_votes,
    clear_from,
    daily_sums,
    expire_installs,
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
    changes_of,
    current,
    delete_row,
    effective,
    history,
    learned,
    pick,
    register_release,
    release_rows,
    releases,
    row,
    served_at,
    set_override,
    unregister_release,
)

__all__ = [
    "FALLBACK_TARGET", "FALLBACK_TIER", "Conflict", "Current", "Served", "SettingsCache", "add_daily",
    "add_install_sums", "add_votes", "all_current", "all_rows", "bound_waits", "change", "changes_of",
    "clear_from", "commit_in_pipeline", "current", "daily_sums", "days_with_reports", "delete_keys_before",
    "delete_reports_before",
    "delete_row", "drop_partition", "effective", "ensure_partitions", "ensure_today", "expire_installs",
    "history", "insert", "learned", "lock_failure", "lock_rollups", "maintenance_lock", "partition_days",
    "partitioned", "partitions_before", "pick", "ping", "pipeline", "register_release", "release_rows",
    "releases", "row",
    "rows_of_day", "served_at", "set_override", "take_policy_lock", "unregister_release",
    "version_evidence", "write_lock",
]
