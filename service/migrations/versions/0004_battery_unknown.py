"""Battery levels may be unknown (null) in session reports: devices without a battery.

Revision ID: 0004
Revises: 0003

(Written on main as 0002 beside issue 14's 0002 and issue 15's 0003; rechained after them so the
history has one head. On PostgreSQL `session_reports` is partitioned: the ALTER reaches every partition.)
"""

import sqlalchemy as sa
from alembic import op

revision = "0004"
down_revision = "0003"
branch_labels = None
depends_on = None


def upgrade() -> None:
    with op.batch_alter_table("session_reports") as batch:
        batch.alter_column("battery_start_pct", existing_type=sa.Float, nullable=True)
        batch.alter_column("battery_end_pct", existing_type=sa.Float, nullable=True)


def downgrade() -> None:
    # unknown levels have no honest number to become: such reports are dropped on the way down
    op.execute("DELETE FROM session_reports WHERE battery_start_pct IS NULL OR battery_end_pct IS NULL")
    with op.batch_alter_table("session_reports") as batch:
        batch.alter_column("battery_start_pct", existing_type=sa.Float, nullable=False)
        batch.alter_column("battery_end_pct", existing_type=sa.Float, nullable=False)
