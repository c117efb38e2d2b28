"""The named session metrics in the rollups: per daily row, the sessions that held the tier served
(and of how many that is known) and Android vitals' slow sessions (and how many were judged); the
raw reports keep the first minute's frame counts apart (`first_minute_counts`, null for reports
without it). Rows from before know neither (their `held_known` and `vitals_sessions` are 0, so the
dashboard shows no figure rather than a zero): `fidelity analytics rebuild` fills them for the days
that still have raw reports. A rollout's per-install evidence counts the same metrics
(`held_sessions`, `slow_sessions`, `judged_sessions`); its `on_target_sessions` counts on target
alone from now on (it counted "on target on the tier served"): a running rollout's installs start
with held = that old count, which is at most what they held, in both arms alike. Reasons are
stored whole (text: the pages shorten them, with the full text on hover; a history cut at 500
characters lost the end of the statistics it quoted).

Revision ID: 0009
Revises: 0008
"""

import sqlalchemy as sa
from alembic import op

revision = "0009"
down_revision = "0008"
branch_labels = None
depends_on = None

COLUMNS = ("held_tier", "held_known", "slow_sessions", "vitals_sessions")
ROLLOUT_COLUMNS = ("held_sessions", "slow_sessions", "judged_sessions")
REASONS = (("settings_changes", 500), ("rollouts", 500), ("rollout_decisions", 2000))


def upgrade() -> None:
    with op.batch_alter_table("rollup_daily") as b:
        for c in COLUMNS:
            b.add_column(sa.Column(c, sa.Integer, nullable=False, server_default=sa.text("0")))
    op.add_column("session_reports", sa.Column("first_minute_counts", sa.JSON, nullable=True))
    with op.batch_alter_table("rollout_installs") as b:
        for c in ROLLOUT_COLUMNS:
            b.add_column(sa.Column(c, sa.Integer, nullable=False, server_default=sa.text("0")))
    op.execute("UPDATE rollout_installs SET held_sessions = on_target_sessions")
    for table, n in REASONS:
        with op.batch_alter_table(table) as b:
            b.alter_column("reason", type_=sa.Text, existing_type=sa.String(n), existing_nullable=False)


def downgrade() -> None:
    for table, n in REASONS:  # (a reason longer than the old column is cut to fit)
        op.execute(f"UPDATE {table} SET reason = substr(reason, 1, {n}) WHERE length(reason) > {n}")
        with op.batch_alter_table(table) as b:
            b.alter_column("reason", type_=sa.String(n), existing_type=sa.Text, existing_nullable=False)
    with op.batch_alter_table("rollout_installs") as b:
        for c in ROLLOUT_COLUMNS:
            b.drop_column(c)
    with op.batch_alter_table("session_reports") as b:
        b.drop_column("first_minute_counts")
    with op.batch_alter_table("rollup_daily") as b:
        for c in COLUMNS:
            b.drop_column(c)
