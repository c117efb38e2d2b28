"""Initial schema: gpu_settings, settings_changes, session_reports.

Revision ID: 0001
Revises:
"""

import sqlalchemy as sa
from alembic import op

revision = "0001"
down_revision = None
branch_labels = None
depends_on = None


def upgrade() -> None:
    op.create_table(
        "gpu_settings",
        sa.Column("profile_id", sa.String(64), primary_key=True),
        sa.Column("tier", sa.String(32), nullable=False),
        sa.Column("target_fps", sa.Integer, nullable=False),
        sa.Column("version", sa.Integer, nullable=False),
        sa.Column("source", sa.String(16), nullable=False),
        sa.Column("override_tier", sa.String(32), nullable=True),
        sa.Column("override_target_fps", sa.Integer, nullable=True),
        sa.Column("changed_at", sa.DateTime(timezone=True), server_default=sa.func.now(), nullable=False),
    )
    op.create_table(
        "settings_changes",
        sa.Column("id", sa.Integer, primary_key=True, autoincrement=True),
        sa.Column("profile_id", sa.String(64), sa.ForeignKey("gpu_settings.profile_id"), nullable=False),
        sa.Column("version", sa.Integer, nullable=False),
        sa.Column("from_tier", sa.String(32), nullable=True),
        sa.Column("to_tier", sa.String(32), nullable=False),
        sa.Column("target_fps", sa.Integer, nullable=False),
        sa.Column("reason", sa.String(500), nullable=False),
        sa.Column("at", sa.DateTime(timezone=True), server_default=sa.func.now(), nullable=False),
    )
    op.create_index("ix_settings_changes_profile_id", "settings_changes", ["profile_id"])
    op.create_table(
        "session_reports",
        sa.Column("session_id", sa.String(64), primary_key=True),
        sa.Column("install_id", sa.String(64), nullable=False),
        sa.Column("gpu", sa.String(256), nullable=False),
        sa.Column("profile_id", sa.String(64), nullable=False),
        sa.Column("device_model", sa.String(128), nullable=False),
        sa.Column("tier", sa.String(32), nullable=False),
        sa.Column("settings_version", sa.Integer, nullable=False),
        sa.Column("duration_s", sa.Float, nullable=False),
        sa.Column("avg_fps", sa.Float, nullable=False),
        sa.Column("target_fps", sa.Integer, nullable=False),
        sa.Column("histogram", sa.JSON, nullable=False),
        sa.Column("battery_start_pct", sa.Float, nullable=False),
        sa.Column("battery_end_pct", sa.Float, nullable=False),
        sa.Column("charging", sa.Boolean, nullable=False),
        sa.Column("thermal", sa.JSON, nullable=False),
        sa.Column("final_tier", sa.String(32), nullable=True),
        sa.Column("probe_fps", sa.Float, nullable=True),
        sa.Column("drain_pct_per_h", sa.Float, nullable=True),
        sa.Column("on_target", sa.Boolean, nullable=False),
        sa.Column("received_at", sa.DateTime(timezone=True), server_default=sa.func.now(), nullable=False),
    )
    op.create_index("ix_session_reports_install_id", "session_reports", ["install_id"])
    op.create_index("ix_session_reports_profile_id", "session_reports", ["profile_id"])
    op.create_index("ix_session_reports_received_at", "session_reports", ["received_at"])


def downgrade() -> None:
    op.drop_table("session_reports")
    op.drop_table("settings_changes")
    op.drop_table("gpu_settings")
