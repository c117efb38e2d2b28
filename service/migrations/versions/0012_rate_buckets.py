"""Rate limits that hold across replicas: `rate_buckets`, one token bucket per install (its
reports) and per source address (its failed credentials), shared by every server process on one
PostgreSQL database (`service.fleet_limits`). SQLite (one process) keeps its buckets in memory; the
table exists there too, unused, so both schemas are the same.

Revision ID: 0012
Revises: 0011
"""

import sqlalchemy as sa
from alembic import op

revision = "0012"
down_revision = "0011"
branch_labels = None
depends_on = None


def upgrade() -> None:
    op.create_table(
        "rate_buckets",
        sa.Column("scope", sa.String(8), primary_key=True),
        sa.Column("name", sa.String(128), primary_key=True),
        sa.Column("tokens", sa.Float, nullable=False),
        sa.Column("at", sa.DateTime(timezone=True), nullable=False),
    )


def downgrade() -> None:
    op.drop_table("rate_buckets")
