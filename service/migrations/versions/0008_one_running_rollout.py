"""One running rollout per GPU, enforced by the database: a partial unique index on
`rollouts.profile_id` where `status = 'running'`. A database that already holds several running
rollouts of one GPU (concurrent starts could make them) keeps the oldest running; the others are
aborted, with a decision that says why.

Revision ID: 0008
Revises: 0007
"""

import sqlalchemy as sa
from alembic import op

revision = "0008"
down_revision = "0007"
branch_labels = None
depends_on = None

_WHY = "aborted by migration 0008: another rollout of this GPU was already running (one at a time)"


def upgrade() -> None:
    c = op.get_bind()
    dup = c.execute(sa.text(
        "SELECT r.id, r.share FROM rollouts r WHERE r.status = 'running' AND EXISTS (SELECT 1 FROM rollouts o "
        "WHERE o.profile_id = r.profile_id AND o.status = 'running' AND o.id < r.id)")).all()
    for rid, share in dup:
        c.execute(sa.text("INSERT INTO rollout_decisions (rollout_id, at, by, action, share_from, share_to, "
                          "reason) VALUES (:id, CURRENT_TIMESTAMP, 'admin', 'abort', :share, 0, :why)"),
                  {"id": rid, "share": share, "why": _WHY})
        c.execute(sa.text("UPDATE rollouts SET status = 'aborted', share = 0, ended_at = CURRENT_TIMESTAMP "
                          "WHERE id = :id"), {"id": rid})
    running = sa.text("status = 'running'")
    op.create_index("uq_rollouts_running_gpu", "rollouts", ["profile_id"], unique=True,
                    postgresql_where=running, sqlite_where=running)


def downgrade() -> None:
    op.drop_index("uq_rollouts_running_gpu", table_name="rollouts")
