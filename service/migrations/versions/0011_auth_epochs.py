"""Dashboard logins a logout can revoke: `auth_epochs`, one row per principal (the dashboard
token's holders, the admin token's), whose epoch every login cookie carries; a logout raises it,
and every cookie minted before, on any replica, stops opening anything.

Revision ID: 0011
Revises: 0010
"""

import sqlalchemy as sa
from alembic import op

revision = "0011"
down_revision = "0010"
branch_labels = None
depends_on = None


def upgrade() -> None:
    op.create_table(
        "auth_epochs",
        sa.Column("principal", sa.String(16), primary_key=True),
        sa.Column("epoch", sa.Integer, nullable=False),
    )


def downgrade() -> None:
    op.drop_table("auth_epochs")
