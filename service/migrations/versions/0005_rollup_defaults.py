"""Cheaper rollups at ingest: every sum of `rollup_daily` defaults to 0, so that an upsert names
only the columns a batch of reports adds to (a handful of the 150 histogram columns); the distinct
installs of a day come from `install_evidence.prev_day` (the day an install played before), so
`rollup_installs` (who played on which day) goes.

Revision ID: 0005
Revises: 0004

(Written on issue-14 as 0003 beside issue-15's 0003_rollouts and main's battery migration, now
0004; rechained after them so the history has one head.)
"""

import sqlalchemy as sa
from alembic import op

revision = "0005"
down_revision = "0004"
branch_labels = None
depends_on = None

FRAME_BUCKETS, FPS_BINS, DRAIN_BINS = 36, 73, 30  # as in 0002
SUMS = ("sessions", "installs", "on_target", "counted", "drain_n", "duration_s", "frames", "slow_frames",
        "fps_sum", "drain_sum",
        *(f"ft_{i:02d}" for i in range(FRAME_BUCKETS)), *(f"fps_{i:02d}" for i in range(FPS_BINS)),
        *(f"dr_{i:02d}" for i in range(DRAIN_BINS)))


def _set(default: str | None) -> None:
    with op.batch_alter_table("rollup_daily") as b:
        for c in SUMS:
            b.alter_column(c, server_default=sa.text(default) if default is not None else None)


def upgrade() -> None:
    _set("0")
    op.add_column("install_evidence", sa.Column("prev_day", sa.Date, nullable=True))
    op.drop_table("rollup_installs")


def downgrade() -> None:
    op.create_table(
        "rollup_installs",
        sa.Column("day", sa.Date, primary_key=True),
        sa.Column("profile_id", sa.String(64), primary_key=True),
        sa.Column("settings_version", sa.Integer, primary_key=True),
        sa.Column("tier", sa.String(32), primary_key=True),
        sa.Column("app_version", sa.String(64), primary_key=True),
        sa.Column("install_id", sa.String(64), primary_key=True),
    )
    with op.batch_alter_table("install_evidence") as b:
        b.drop_column("prev_day")
    _set(None)
