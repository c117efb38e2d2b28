"""Storage: every read and write of the database, and the only package of the service that speaks
SQL (routers, policy, dashboard, seeding and the CLI call these functions).

- `settings`: per-GPU settings in force, their history, the settings cache of each worker;
- `reports`: the idempotent insert of session reports and the reads of them;
- `locks`: one policy run at a time; `health`: the readiness ping.
"""

from service.store.health import ping
from service.store.locks import try_policy_lock
from service.store.reports import dashboard_rows, for_version, ingest
from service.store.settings import (
    Current,
    SettingsCache,
    all_current,
    change,
    current,
    effective,
    history,
    learned,
    set_override,
)

__all__ = [
    "Current", "SettingsCache", "all_current", "change", "current", "dashboard_rows", "effective",
    "for_version", "history", "ingest", "learned", "ping", "set_override", "try_policy_lock",
]
