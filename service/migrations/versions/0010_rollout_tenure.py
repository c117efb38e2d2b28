"""The installs a rollout may serve its canary to and count: `rollout_tenure`, one row per install
the service knew when the rollout started, with its days and sessions seen before (a rollout's
tenure weights). Rollouts running across the upgrade get their snapshot from the reports kept.

Revision ID: 0010
Revises: 0009
"""

import sqlalchemy as sa
from alembic import op

revision = "0010"
down_revision = "0009"
branch_labels = None
depends_on = None


def upgrade() -> None:
    op.create_table(
        "rollout_tenure",
        sa.Column("rollout_id", sa.Integer, sa.ForeignKey("rollouts.id"), primary_key=True),
        sa.Column("install_id", sa.String(64), primary_key=True),
        sa.Column("days", sa.Integer, nullable=False),
        sa.Column("sessions", sa.Integer, nullable=False),
    )
    op.execute(
        "INSERT INTO rollout_tenure (rollout_id, install_id, days, sessions) "
        "SELECT r.id, s.install_id, count(DISTINCT date(s.received_at)), count(*) "
        "FROM rollouts r JOIN session_reports s "
        "ON s.profile_id = r.profile_id AND s.received_at < r.started_at "
        "WHERE r.status = 'running' GROUP BY r.id, s.install_id")


def downgrade() -> None:
    op.drop_table("rollout_tenure")
