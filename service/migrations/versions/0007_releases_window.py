"""Registered releases and a bounded settings history: `releases` lists the releases of the game an
admin registered (only these get evidence, settings and rollups of their own; a report naming
another counts toward every release's, '*'), and `settings_changes.at` is indexed so that the
policy and the dashboard read a window of the history, never all of it. The releases that already
have settings rows of their own (pins) are registered on the way up.

Revision ID: 0007
Revises: 0006
"""

import sqlalchemy as sa
from alembic import op

revision = "0007"
down_revision = "0006"
branch_labels = None
depends_on = None


def upgrade() -> None:
    op.create_table(
        "releases",
        sa.Column("app_version", sa.String(64), primary_key=True),
        sa.Column("note", sa.String(200), nullable=False, server_default=""),
        sa.Column("registered_at", sa.DateTime(timezone=True), nullable=False, server_default=sa.func.now()),
    )
    op.execute("INSERT INTO releases (app_version, note) SELECT DISTINCT app_version, 'registered by 0007' "
               "FROM gpu_settings WHERE app_version NOT IN ('*', '')")
    op.create_index("ix_settings_changes_at", "settings_changes", ["at"])


def downgrade() -> None:
    op.drop_index("ix_settings_changes_at", table_name="settings_changes")
    op.drop_table("releases")
