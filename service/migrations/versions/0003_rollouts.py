"""Staged rollouts: `rollouts`, `rollout_decisions`, `rollout_installs` (service.rollouts.tables).

Revision ID: 0003
Revises: 0002
"""

import sqlalchemy as sa
from alembic import op

revision = "0003"
down_revision = "0002"
branch_labels = None
depends_on = None


def upgrade() -> None:
    op.create_table(
        "rollouts",
        sa.Column("id", sa.Integer, primary_key=True, autoincrement=True),
        sa.Column("profile_id", sa.String(64), nullable=False),
        sa.Column("app_version", sa.String(64), nullable=False),
        sa.Column("direction", sa.String(8), nullable=False),
        sa.Column("status", sa.String(16), nullable=False),
        sa.Column("share", sa.Float, nullable=False),
        sa.Column("control_tier", sa.String(32), nullable=False),
        sa.Column("control_target_fps", sa.Integer, nullable=False),
        sa.Column("control_version", sa.Integer, nullable=False),
        sa.Column("canary_tier", sa.String(32), nullable=False),
        sa.Column("canary_target_fps", sa.Integer, nullable=False),
        sa.Column("canary_version", sa.Integer, nullable=False),
        sa.Column("plan", sa.JSON, nullable=False),
        sa.Column("looks", sa.JSON, nullable=False),
        sa.Column("source", sa.String(16), nullable=False),
        sa.Column("reason", sa.String(500), nullable=False),
        sa.Column("started_at", sa.DateTime(timezone=True), nullable=False),
        sa.Column("ended_at", sa.DateTime(timezone=True), nullable=True),
        sa.Column("last", sa.JSON, nullable=True),
    )
    op.create_index("ix_rollouts_status", "rollouts", ["status"])
    op.create_index("ix_rollouts_profile_started", "rollouts", ["profile_id", "started_at"])
    op.create_table(
        "rollout_decisions",
        sa.Column("id", sa.Integer, primary_key=True, autoincrement=True),
        sa.Column("rollout_id", sa.Integer, sa.ForeignKey("rollouts.id"), nullable=False),
        sa.Column("at", sa.DateTime(timezone=True), nullable=False),
        sa.Column("by", sa.String(16), nullable=False),
        sa.Column("action", sa.String(16), nullable=False),
        sa.Column("share_from", sa.Float, nullable=False),
        sa.Column("share_to", sa.Float, nullable=False),
        sa.Column("reason", sa.String(2000), nullable=False),
        sa.Column("statistics", sa.JSON, nullable=True),
    )
    op.create_index("ix_rollout_decisions_rollout_id", "rollout_decisions", ["rollout_id"])
    op.create_table(
        "rollout_installs",
        sa.Column("rollout_id", sa.Integer, sa.ForeignKey("rollouts.id"), primary_key=True),
        sa.Column("install_id", sa.String(64), primary_key=True),
        sa.Column("arm", sa.String(8), nullable=False),
        sa.Column("sessions", sa.Integer, nullable=False),
        sa.Column("on_target_sessions", sa.Integer, nullable=False),
        sa.Column("slow_frames", sa.BigInteger, nullable=False),
        sa.Column("frames", sa.BigInteger, nullable=False),
        sa.Column("drains", sa.JSON, nullable=False),
        sa.Column("histogram", sa.JSON, nullable=False),
    )


def downgrade() -> None:
    for t in ("rollout_installs", "rollout_decisions", "rollouts"):
        op.drop_table(t)
