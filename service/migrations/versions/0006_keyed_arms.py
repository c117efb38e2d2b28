"""Keyed arms: each rollout's arm hash takes a secret of its own (`rollouts.arm_key`, never
served), and each arm's evidence keeps the installs with the lowest points of that hash
(`rollout_installs.position`, indexed per arm) instead of the first to arrive. Rollouts from before
keep no key (their arms stay as they were) and their rows no point (they stay in the sample).

Revision ID: 0006
Revises: 0005
"""

import sqlalchemy as sa
from alembic import op

revision = "0006"
down_revision = "0005"
branch_labels = None
depends_on = None


def upgrade() -> None:
    with op.batch_alter_table("rollouts") as b:
        b.add_column(sa.Column("arm_key", sa.String(64), nullable=True))
    with op.batch_alter_table("rollout_installs") as b:
        b.add_column(sa.Column("position", sa.Float, nullable=True))
    op.create_index("ix_rollout_installs_arm_position", "rollout_installs", ["rollout_id", "arm", "position"])


def downgrade() -> None:
    op.drop_index("ix_rollout_installs_arm_position", table_name="rollout_installs")
    with op.batch_alter_table("rollout_installs") as b:
        b.drop_column("position")
    with op.batch_alter_table("rollouts") as b:
        b.drop_column("arm_key")
