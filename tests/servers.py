"""The service tests' fixtures around the real servers of `service.testing` (`fidelity serve` on
loopback, on a fresh SQLite file or PostgreSQL database): keys, seeded databases, a report body."""

from __future__ import annotations

from functools import lru_cache

# the runner and the PostgreSQL helpers are public (the benchmarks use them too); re-exported here
from service.testing import (  # noqa: F401
    FIDELITY,
    PG_ADMIN,
    Server,
    create_pg_database,
    drop_pg_database,
    free_port,
)

API_KEY = "test-key-0123456789"
ADMIN_TOKEN = "test-admin-token-0123456789"


def base_env(**extra: str) -> dict[str, str]:
    env = {
        "FIDELITY_API_KEYS": f"{API_KEY},second-key",
        "FIDELITY_ADMIN_TOKEN": ADMIN_TOKEN,
        "FIDELITY_POLICY_MIN_SESSIONS": "4",
        "FIDELITY_POLICY_COOLDOWN_S": "0",
        "FIDELITY_RECOMPUTE_INTERVAL_S": "0",
        "FIDELITY_SETTINGS_CACHE_S": "0",
    }
    env.update(extra)
    return env


@lru_cache(maxsize=1)
def simulated_seeds() -> tuple:
    from service.seed import simulate_seeds

    return tuple(simulate_seeds(minutes=20.0, seed=0))


def seed_database(url: str) -> None:
    from service.db import make_engine, session_factory, upgrade
    from service.seed import write_seeds

    upgrade(url)
    engine = make_engine(url)
    with session_factory(engine)() as s, s.begin():
        write_seeds(s, list(simulated_seeds()), force=True)
    engine.dispose()


def session_report(session_id: str, **over: object) -> dict[str, object]:
    body: dict[str, object] = {
        "session_id": session_id,
        "install_id": "install-1",
        "gpu": "Adreno (TM) 530",
        "device_model": "Samsung Galaxy S7 (Snapdragon 820)",
        "tier": "high",
        "settings_version": 1,
        "duration_s": 900.0,
        "avg_fps": 29.9,
        "target_fps": 30,
        "frame_time_histogram": {"edges_ms": [0.0, 16.67, 33.33, 50.0], "counts": [0, 10, 26000, 40]},
        "battery_start_pct": 90.0,
        "battery_end_pct": 84.0,
        "charging": False,
        "thermal": [{"t_s": 60.0, "headroom": 0.6, "status": 0}],
    }
    body.update(over)
    return body


def reset_database(url: str) -> None:
    from sqlalchemy import delete

    from service.db import make_engine, session_factory
    from service.seed import write_seeds
    from service.tables import GpuSettings, SessionReport, SettingsChange

    engine = make_engine(url)
    with session_factory(engine)() as s, s.begin():
        s.execute(delete(SessionReport))
        s.execute(delete(SettingsChange))
        s.execute(delete(GpuSettings))
        write_seeds(s, list(simulated_seeds()), force=True)
    engine.dispose()
