"""Settings per release; per-install session ids with idempotency keys; the rollups and evidence;
`session_reports` partitioned by day on PostgreSQL; the policy lock.

The reports stored before this revision were accepted without plausibility checks, so they must
not become evidence: they are kept, as they were, in `session_reports_legacy` (not read by the
service; drop it when it is no longer wanted), and the new `session_reports` starts empty.

Revision ID: 0002
Revises: 0001
"""

import sqlalchemy as sa
from alembic import op

revision = "0002"
down_revision = "0001"
branch_labels = None
depends_on = None

# frozen here (service/bins.py and contracts/frame_histogram.py may change only with a migration)
FRAME_BUCKETS, FPS_BINS, DRAIN_BINS = 36, 73, 30
_NAMING = {"fk": "fk_%(table_name)s_%(column_0_name)s", "pk": "pk_%(table_name)s"}


def _settings_per_release(pg: bool) -> None:
    if pg:
        op.drop_constraint("settings_changes_profile_id_fkey", "settings_changes", type_="foreignkey")
        op.add_column("gpu_settings", sa.Column("app_version", sa.String(64), nullable=False,
                                                server_default="*"))
        op.drop_constraint("gpu_settings_pkey", "gpu_settings", type_="primary")
        op.create_primary_key("gpu_settings_pkey", "gpu_settings", ["profile_id", "app_version"])
        op.add_column("settings_changes", sa.Column("app_version", sa.String(64), nullable=False,
                                                    server_default="*"))
        op.create_unique_constraint("uq_settings_changes_version", "settings_changes",
                                    ["profile_id", "version"])
        return
    with op.batch_alter_table("settings_changes", naming_convention=_NAMING) as b:
        b.drop_constraint("fk_settings_changes_profile_id", type_="foreignkey")
        b.add_column(sa.Column("app_version", sa.String(64), nullable=False, server_default="*"))
        b.create_unique_constraint("uq_settings_changes_version", ["profile_id", "version"])
    with op.batch_alter_table("gpu_settings", naming_convention=_NAMING, recreate="always") as b:
        b.add_column(sa.Column("app_version", sa.String(64), nullable=False, server_default="*"))
        b.drop_constraint("pk_gpu_settings", type_="primary")
        b.create_primary_key("pk_gpu_settings", ["profile_id", "app_version"])


def _reports(pg: bool) -> None:
    for ix in ("ix_session_reports_install_id", "ix_session_reports_profile_id",
               "ix_session_reports_received_at"):
        op.drop_index(ix, table_name="session_reports")
    op.rename_table("session_reports", "session_reports_legacy")
    if pg:
        op.execute("ALTER TABLE session_reports_legacy RENAME CONSTRAINT session_reports_pkey "
                   "TO session_reports_legacy_pkey")
    op.create_table(
        "session_reports",
        sa.Column("install_id", sa.String(64), nullable=False),
        sa.Column("session_id", sa.String(64), nullable=False),
        sa.Column("received_at", sa.DateTime(timezone=True), nullable=False),
        sa.Column("profile_id", sa.String(64), nullable=False),
        sa.Column("gpu", sa.String(256), nullable=False),
        sa.Column("device_model", sa.String(128), nullable=False),
        sa.Column("os", sa.String(64), nullable=False),
        sa.Column("app_version", sa.String(64), nullable=False),
        sa.Column("tier", sa.String(32), nullable=False),
        sa.Column("settings_version", sa.Integer, nullable=False),
        sa.Column("target_fps", sa.Integer, nullable=False),
        sa.Column("duration_s", sa.Float, nullable=False),
        sa.Column("avg_fps", sa.Float, nullable=False),
        sa.Column("frames", sa.BigInteger, nullable=False),
        sa.Column("frame_counts", sa.JSON, nullable=False),
        sa.Column("battery_start_pct", sa.Float, nullable=False),
        sa.Column("battery_end_pct", sa.Float, nullable=False),
        sa.Column("charging", sa.Boolean, nullable=False),
        sa.Column("drain_pct_per_h", sa.Float, nullable=True),
        sa.Column("on_target", sa.Boolean, nullable=False),
        sa.Column("final_tier", sa.String(32), nullable=True),
        sa.Column("probe_fps", sa.Float, nullable=True),
        sa.Column("thermal", sa.JSON, nullable=False),
        sa.PrimaryKeyConstraint("install_id", "session_id", "received_at", name="session_reports_pkey"),
        # daily partitions are made by the service (service.store.partitions), ahead of time
        postgresql_partition_by="RANGE (received_at)",
    )
    op.create_index("ix_session_reports_received_at", "session_reports", ["received_at"])
    op.create_table(
        "session_keys",
        sa.Column("install_id", sa.String(64), primary_key=True),
        sa.Column("session_id", sa.String(64), primary_key=True),
        sa.Column("content_hash", sa.String(64), nullable=False),
        sa.Column("day", sa.Date, nullable=False),
    )
    op.create_index("ix_session_keys_day", "session_keys", ["day"])


def _rollup_key() -> list[sa.Column]:
    return [sa.Column("day", sa.Date, primary_key=True),
            sa.Column("profile_id", sa.String(64), primary_key=True),
            sa.Column("settings_version", sa.Integer, primary_key=True),
            sa.Column("tier", sa.String(32), primary_key=True),
            sa.Column("app_version", sa.String(64), primary_key=True)]


def _evidence_key() -> list[sa.Column]:
    return [sa.Column("profile_id", sa.String(64), primary_key=True),
            sa.Column("app_version", sa.String(64), primary_key=True),
            sa.Column("settings_version", sa.Integer, primary_key=True)]


def _rollups() -> None:
    ints = ("sessions", "installs", "on_target", "counted", "drain_n")
    op.create_table(
        "rollup_daily", *_rollup_key(),
        *(sa.Column(c, sa.Integer, nullable=False) for c in ints),
        sa.Column("duration_s", sa.Float, nullable=False),
        sa.Column("frames", sa.BigInteger, nullable=False),
        sa.Column("slow_frames", sa.BigInteger, nullable=False),
        sa.Column("fps_sum", sa.Float, nullable=False),
        sa.Column("drain_sum", sa.Float, nullable=False),
        *(sa.Column(f"ft_{i:02d}", sa.BigInteger, nullable=False) for i in range(FRAME_BUCKETS)),
        *(sa.Column(f"fps_{i:02d}", sa.Integer, nullable=False) for i in range(FPS_BINS)),
        *(sa.Column(f"dr_{i:02d}", sa.Integer, nullable=False) for i in range(DRAIN_BINS)),
    )
    op.create_index("ix_rollup_daily_profile_day", "rollup_daily", ["profile_id", "day"])
    op.create_table("rollup_installs", *_rollup_key(),
                    sa.Column("install_id", sa.String(64), primary_key=True))
    op.create_table(
        "install_evidence", *_evidence_key(),
        sa.Column("install_id", sa.String(64), primary_key=True),
        *(sa.Column(c, sa.Integer, nullable=False) for c in ("sessions", "counted", "missed", "long", "room")),
        sa.Column("drain_sum", sa.Float, nullable=False),
        sa.Column("drain_n", sa.Integer, nullable=False),
        sa.Column("last_day", sa.Date, nullable=False),
    )
    op.create_index("ix_install_evidence_last_day", "install_evidence", ["last_day"])
    op.create_table(
        "version_evidence", *_evidence_key(),
        *(sa.Column(c, sa.Integer, nullable=False) for c in (
            "installs", "missed", "long_installs", "room", "drain_installs", "drain_over", "drain_high",
            "sessions", "long_sessions")),
    )
    lock = op.create_table("policy_lock", sa.Column("id", sa.Integer, primary_key=True),
                           sa.Column("at", sa.DateTime(timezone=True), nullable=True))
    op.bulk_insert(lock, [{"id": 1, "at": None}])


def upgrade() -> None:
    pg = op.get_bind().dialect.name == "postgresql"
    _settings_per_release(pg)
    _reports(pg)
    _rollups()


def downgrade() -> None:
    pg = op.get_bind().dialect.name == "postgresql"
    for t in ("policy_lock", "version_evidence", "install_evidence", "rollup_installs", "rollup_daily",
              "session_keys", "session_reports"):
        op.drop_table(t)
    op.rename_table("session_reports_legacy", "session_reports")
    if pg:
        op.execute("ALTER TABLE session_reports RENAME CONSTRAINT session_reports_legacy_pkey "
                   "TO session_reports_pkey")
    op.create_index("ix_session_reports_install_id", "session_reports", ["install_id"])
    op.create_index("ix_session_reports_profile_id", "session_reports", ["profile_id"])
    op.create_index("ix_session_reports_received_at", "session_reports", ["received_at"])
    # settings of single releases cannot be expressed before 0002: keep every GPU's '*' row
    op.execute("DELETE FROM gpu_settings WHERE app_version <> '*'")
    if pg:
        op.drop_constraint("uq_settings_changes_version", "settings_changes", type_="unique")
        op.drop_column("settings_changes", "app_version")
        op.drop_constraint("gpu_settings_pkey", "gpu_settings", type_="primary")
        op.drop_column("gpu_settings", "app_version")
        op.create_primary_key("gpu_settings_pkey", "gpu_settings", ["profile_id"])
    else:
        with op.batch_alter_table("gpu_settings", naming_convention=_NAMING, recreate="always") as b:
            b.drop_constraint("pk_gpu_settings", type_="primary")
            b.drop_column("app_version")
            b.create_primary_key("pk_gpu_settings", ["profile_id"])
    op.execute("DELETE FROM settings_changes WHERE profile_id NOT IN (SELECT profile_id FROM gpu_settings)")
    if pg:
        op.create_foreign_key("settings_changes_profile_id_fkey", "settings_changes", "gpu_settings",
                              ["profile_id"], ["profile_id"])
    else:
        with op.batch_alter_table("settings_changes", naming_convention=_NAMING) as b:
            b.drop_constraint("uq_settings_changes_version", type_="unique")
            b.drop_column("app_version")
            b.create_foreign_key("fk_settings_changes_profile_id", "gpu_settings", ["profile_id"],
                                 ["profile_id"])
