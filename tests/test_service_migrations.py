"""The Alembic migrations build exactly the schema the models declare, on both backends, and
0001 -> 0002 keeps what was stored (settings, history; old reports aside) and goes back."""

from __future__ import annotations

from alembic import command
from alembic.autogenerate import compare_metadata
from alembic.migration import MigrationContext
from sqlalchemy import create_engine, inspect, text

import service.rollouts.tables  # noqa: F401  (the rollouts' tables join Base's metadata on import)
from service.db import alembic_config
from service.tables import Base

from .servers import create_pg_database, drop_pg_database


def _fresh(backend: str, tmp_path) -> tuple[str, str | None]:  # type: ignore[no-untyped-def]
    if backend == "sqlite":
        return f"sqlite:///{tmp_path / 'm.sqlite3'}", None
    name, url = create_pg_database("fidelity_mig")
    return url, name


def _diff(url: str) -> list:
    engine = create_engine(url)
    with engine.connect() as c:
        diff = compare_metadata(MigrationContext.configure(c), Base.metadata)
    engine.dispose()
    # the reports from before 0002 are kept aside on purpose (not a model any more)
    return [d for d in diff if not (d[0] in ("remove_table", "remove_index")
                                    and "session_reports_legacy" in str(d[1]))]


def test_migrations_match_the_models_and_keep_old_data(tmp_path) -> None:  # type: ignore[no-untyped-def]
    for backend in ("sqlite", "postgresql"):
        url, name = _fresh(backend, tmp_path)
        try:
            cfg = alembic_config(url)
            command.upgrade(cfg, "0001")
            engine = create_engine(url)
            with engine.begin() as c:
                c.execute(text("INSERT INTO gpu_settings (profile_id, tier, target_fps, version, source) "
                               "VALUES ('adreno-530', 'high', 30, 2, 'policy')"))
                c.execute(text("INSERT INTO settings_changes (profile_id, version, to_tier, target_fps, "
                               "reason) VALUES ('adreno-530', 2, 'high', 30, 'step down: old')"))
                c.execute(text(
                    "INSERT INTO session_reports (session_id, install_id, gpu, profile_id, device_model, tier, "
                    "settings_version, duration_s, avg_fps, target_fps, histogram, battery_start_pct, "
                    "battery_end_pct, charging, thermal, on_target) VALUES ('s1', 'i1', 'g', 'adreno-530', "
                    "'d', 'high', 2, 900, 30, 30, '{}', 90, 84, false, '[]', true)"))
            command.upgrade(cfg, "head")
            assert _diff(url) == [], backend
            with engine.connect() as c:
                assert c.execute(text("SELECT app_version, tier, version FROM gpu_settings")).all() == [
                    ("*", "high", 2)]
                assert c.execute(text("SELECT app_version, reason FROM settings_changes")).all() == [
                    ("*", "step down: old")]
                assert c.execute(text("SELECT session_id FROM session_reports_legacy")).all() == [("s1",)]
                assert c.execute(text("SELECT count(*) FROM session_reports")).scalar_one() == 0
                assert c.execute(text("SELECT id FROM policy_lock")).all() == [(1,)]
            command.downgrade(cfg, "0001")
            with engine.connect() as c:
                assert c.execute(text("SELECT session_id FROM session_reports")).all() == [("s1",)]
                assert c.execute(text("SELECT profile_id, tier FROM gpu_settings")).all() == [
                    ("adreno-530", "high")]
            assert "rollup_daily" not in inspect(engine).get_table_names()
            engine.dispose()
            command.upgrade(cfg, "head")  # and up again
            assert _diff(url) == [], backend
        finally:
            if name:
                drop_pg_database(name)
