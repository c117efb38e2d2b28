"""The rollouts' tables (on the service's one metadata, `service.tables.Base`; migrations 0003, 0006,
0008, 0009, 0010).

- `rollouts`: one row per rollout: the (GPU, release) pair, both arms' settings and settings
  versions, the canary share in force, the pre-registered plan (frozen at the start), the looks
  taken, the status and the latest decision with its statistics;
- `rollout_decisions`: every look and every action (the policy's or an admin's), with statistics;
- `rollout_installs`: per rollout and install, the evidence of its arm (`service.rollouts.evidence`):
  bounded by the installs of one GPU that played during the rollout, canary and control sample only;
- `rollout_tenure`: the installs the service knew when the rollout started (reports of the GPU kept
  in the raw retention), with the days and sessions it had seen of each: only these are served the
  canary and counted, each weighed by its tenure (migration 0010).
"""

from __future__ import annotations

from datetime import datetime

from sqlalchemy import JSON, BigInteger, DateTime, Float, ForeignKey, Index, Integer, String, Text, text
from sqlalchemy.orm import Mapped, mapped_column

from service.tables import Base

RUNNING = "running"
ENDED = ("promoted", "reverted", "aborted")


class Rollout(Base):
    __tablename__ = "rollouts"

    id: Mapped[int] = mapped_column(Integer, primary_key=True, autoincrement=True)
    profile_id: Mapped[str] = mapped_column(String(64))
    app_version: Mapped[str] = mapped_column(String(64))
    direction: Mapped[str] = mapped_column(String(8))  # up | down
    status: Mapped[str] = mapped_column(String(16))  # running | promoted | reverted | aborted
    share: Mapped[float] = mapped_column(Float)
    control_tier: Mapped[str] = mapped_column(String(32))
    control_target_fps: Mapped[int] = mapped_column(Integer)
    control_version: Mapped[int] = mapped_column(Integer)
    canary_tier: Mapped[str] = mapped_column(String(32))
    canary_target_fps: Mapped[int] = mapped_column(Integer)
    canary_version: Mapped[int] = mapped_column(Integer)
    plan: Mapped[dict] = mapped_column(JSON)
    looks: Mapped[list] = mapped_column(JSON)
    source: Mapped[str] = mapped_column(String(16))  # policy | admin
    reason: Mapped[str] = mapped_column(Text)  # whole (migration 0009)
    started_at: Mapped[datetime] = mapped_column(DateTime(timezone=True))
    ended_at: Mapped[datetime | None] = mapped_column(DateTime(timezone=True), nullable=True)
    last: Mapped[dict | None] = mapped_column(JSON, nullable=True)  # the latest decision
    # the secret of its arm hash (`service.rollouts.assign`), never served; None: from before 0006
    arm_key: Mapped[str | None] = mapped_column(String(64), nullable=True)


Index("ix_rollouts_status", Rollout.__table__.c.status)
# one running rollout per GPU (whatever its release), held by the database itself: two admin starts
# (or an admin's and the policy's) at once cannot both find "none running" and both insert (0008)
Index("uq_rollouts_running_gpu", Rollout.__table__.c.profile_id, unique=True,
      postgresql_where=Rollout.__table__.c.status == RUNNING,
      sqlite_where=Rollout.__table__.c.status == RUNNING)
Index("ix_rollouts_profile_started", Rollout.__table__.c.profile_id, Rollout.__table__.c.started_at)


class RolloutDecisionRow(Base):
    __tablename__ = "rollout_decisions"

    id: Mapped[int] = mapped_column(Integer, primary_key=True, autoincrement=True)
    rollout_id: Mapped[int] = mapped_column(Integer, ForeignKey("rollouts.id"), index=True)
    at: Mapped[datetime] = mapped_column(DateTime(timezone=True))
    by: Mapped[str] = mapped_column(String(16))  # policy | admin
    action: Mapped[str] = mapped_column(String(16))  # promote | revert | collect | abort | start
    share_from: Mapped[float] = mapped_column(Float)
    share_to: Mapped[float] = mapped_column(Float)
    reason: Mapped[str] = mapped_column(Text)
    statistics: Mapped[dict | None] = mapped_column(JSON, nullable=True)


class RolloutInstall(Base):
    __tablename__ = "rollout_installs"

    rollout_id: Mapped[int] = mapped_column(Integer, ForeignKey("rollouts.id"), primary_key=True)
    install_id: Mapped[str] = mapped_column(String(64), primary_key=True)
    arm: Mapped[str] = mapped_column(String(8))
    sessions: Mapped[int] = mapped_column(Integer, default=0)
    on_target_sessions: Mapped[int] = mapped_column(Integer, default=0)
    slow_frames: Mapped[int] = mapped_column(BigInteger, default=0)
    frames: Mapped[int] = mapped_column(BigInteger, default=0)
    drains: Mapped[list] = mapped_column(JSON)
    histogram: Mapped[list] = mapped_column(JSON)
    # the install's point of the arm hash: each arm keeps the installs with the lowest (migration 0006)
    position: Mapped[float | None] = mapped_column(Float, nullable=True)
    # the named session metrics (migration 0008): sessions that held the tier served, and Android
    # vitals' slow sessions of those judged (on_target_sessions counts on target alone from 0008 on)
    held_sessions: Mapped[int] = mapped_column(Integer, default=0, server_default=text("0"))
    slow_sessions: Mapped[int] = mapped_column(Integer, default=0, server_default=text("0"))
    judged_sessions: Mapped[int] = mapped_column(Integer, default=0, server_default=text("0"))


# the arm's evidence sample by point (the highest is the one a lower newcomer displaces)
Index("ix_rollout_installs_arm_position", RolloutInstall.__table__.c.rollout_id,
      RolloutInstall.__table__.c.arm, RolloutInstall.__table__.c.position)


class RolloutTenure(Base):
    __tablename__ = "rollout_tenure"

    rollout_id: Mapped[int] = mapped_column(Integer, ForeignKey("rollouts.id"), primary_key=True)
    install_id: Mapped[str] = mapped_column(String(64), primary_key=True)
    days: Mapped[int] = mapped_column(Integer)  # distinct UTC days with a report before the start
    sessions: Mapped[int] = mapped_column(Integer)  # reports before the start
