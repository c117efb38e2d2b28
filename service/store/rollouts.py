"""Rollouts: their rows, decisions and per-install evidence (service.rollouts.tables)."""

from __future__ import annotations

import hashlib
import hmac
import secrets
from collections.abc import Callable, Iterable
from datetime import UTC, datetime

from sqlalchemy import func, insert, literal, select, tuple_
from sqlalchemy.dialects.postgresql import insert as pg_insert
from sqlalchemy.dialects.sqlite import insert as sqlite_insert
from sqlalchemy.orm import Session

from contracts.frame_histogram import BUCKETS
from service.rollouts.evidence import InstallEvidence, SessionOutcome
from service.rollouts.tables import RUNNING, Rollout, RolloutDecisionRow, RolloutInstall, RolloutTenure
from service.store.batch import chunks, driver
from service.store.settings import _next_version
from service.tables import SessionReport, SettingsChange


def _dialect_insert(s: Session):  # type: ignore[no-untyped-def]
    """The dialect's INSERT (ON CONFLICT): issue 14's store/reports.py no longer exports one."""
    return pg_insert if s.get_bind().dialect.name == "postgresql" else sqlite_insert


def aware(t: datetime | None) -> datetime | None:
    """SQLite hands back naive UTC."""
    return None if t is None else (t if t.tzinfo is not None else t.replace(tzinfo=UTC))


def running(s: Session, profile_ids: Iterable[str] | None = None, lock: bool = False) -> list[Rollout]:
    q = select(Rollout).where(Rollout.status == RUNNING).order_by(Rollout.id)
    if profile_ids is not None:
        q = q.where(Rollout.profile_id.in_(sorted(set(profile_ids))))
    if lock:
        q = q.with_for_update()
    return list(s.scalars(q))


def running_later(s: Session, profile_ids: Iterable[str]) -> Callable[[], bool]:
    """Whether a rollout runs on any of `profile_ids`, asked now and read when called: inside
    `batch.pipeline` PostgreSQL answers it in the round trip of the statements after it (ingest asks
    it beside its insert, and spares most batches `running`'s round trip). SQLite: always True (the
    caller asks `running`, in process)."""
    if s.get_bind().dialect.name != "postgresql":
        return lambda: True
    cur = driver(s).cursor()
    cur.execute("SELECT EXISTS (SELECT 1 FROM rollouts WHERE status = %s AND profile_id = ANY(%s))",
                (RUNNING, sorted(set(profile_ids))))

    def read() -> bool:
        with cur:
            return bool(cur.fetchone()[0])  # type: ignore[index]

    return read


def get(s: Session, rollout_id: int, lock: bool = False) -> Rollout | None:
    return s.get(Rollout, rollout_id, with_for_update=lock)


def listing(s: Session, status: str | None = None, profile_id: str | None = None,
            since: datetime | None = None, limit: int = 100) -> list[Rollout]:
    """Newest first; running ones whatever `since`."""
    q = select(Rollout).order_by(Rollout.id.desc()).limit(limit)
    if status is not None:
        q = q.where(Rollout.status == status)
    if profile_id is not None:
        q = q.where(Rollout.profile_id == profile_id)
    if since is not None:
        q = q.where((Rollout.started_at >= since) | (Rollout.status == RUNNING))
    return list(s.scalars(q))


def ended_since(s: Session, profile_id: str, app_version: str, control_version: int, canary_tier: str,
                since: datetime) -> bool:
    """A rollout of this very change (same settings in force, same candidate tier) ended recently."""
    q = select(Rollout.id).where(
        Rollout.profile_id == profile_id, Rollout.app_version == app_version,
        Rollout.control_version == control_version, Rollout.canary_tier == canary_tier,
        Rollout.status != RUNNING, Rollout.ended_at >= since).limit(1)
    return s.scalar(q) is not None


def create(s: Session, *, profile_id: str, app_version: str, direction: str, share: float,
           control: tuple[str, int, int], canary: tuple[str, int], plan: dict, source: str,
           reason: str, now: datetime, arm_secret: str = "") -> tuple[Rollout, SettingsChange]:
    """A running rollout and its canary's settings version (recorded in the change history, so
    that reports of it are known as served); the settings in force are left as they are."""
    version = _next_version(s, profile_id)
    ro = Rollout(profile_id=profile_id, app_version=app_version, direction=direction, status=RUNNING,
                 share=share, control_tier=control[0], control_target_fps=control[1],
                 control_version=control[2], canary_tier=canary[0], canary_target_fps=canary[1],
                 canary_version=version, plan=plan, looks=[], source=source, reason=reason,
                 started_at=now)
    s.add(ro)
    s.flush()
    # the arm hash's secret: random, or derived from the service's secret (reproducible arms)
    ro.arm_key = (hmac.new(arm_secret.encode(), f"rollout {ro.id}".encode(), hashlib.sha256).hexdigest()[:32]
                  if arm_secret else secrets.token_hex(16))
    rec = SettingsChange(profile_id=profile_id, app_version=app_version, version=version,
                         from_tier=control[0], to_tier=canary[0], target_fps=canary[1],
                         reason=f"rollout {ro.id}: canary at {share:.0%} of installs: {reason}", at=now)
    s.add(rec)
    s.flush()
    snapshot_tenure(s, ro, now)
    return ro, rec


def snapshot_tenure(s: Session, ro: Rollout, now: datetime) -> int:
    """The installs known when `ro` starts: every install with a report of the GPU received before
    `now` (within the raw retention: what is kept), with its distinct days and reports. One
    statement, at the start only; returns how many."""
    t = SessionReport
    sel = (select(literal(ro.id), t.install_id, func.count(func.distinct(func.date(t.received_at))),
                  func.count())
           .where(t.profile_id == ro.profile_id, t.received_at < now).group_by(t.install_id))
    res = s.execute(insert(RolloutTenure).from_select(["rollout_id", "install_id", "days", "sessions"], sel))
    # a marker (no install has an empty id: the schema refuses it) says the snapshot was taken,
    # even of no installs: the rollout then counts nobody, unlike one from before 0010
    s.add(RolloutTenure(rollout_id=ro.id, install_id="", days=0, sessions=0))
    s.flush()
    return res.rowcount or 0


def known_installs(s: Session, rollout_id: int) -> frozenset[str]:
    """The installs `rollout_id` may serve its canary to (fixed at its start)."""
    return frozenset(s.scalars(select(RolloutTenure.install_id).where(RolloutTenure.rollout_id == rollout_id)))


def without_tenure(s: Session, rollout_ids: Iterable[int]) -> set[int]:
    """Of `rollout_ids`, those started before tenure was recorded (0010): no tenure rows, and
    started before the migration; a rollout started since with no known install has a marker row."""
    ids = sorted(set(rollout_ids))
    if not ids:
        return set()
    have = set(s.scalars(select(RolloutTenure.rollout_id).where(RolloutTenure.rollout_id.in_(ids)).distinct()))
    return set(ids) - have


def tenure(s: Session, pairs: Iterable[tuple[int, str]]) -> dict[tuple[int, str], tuple[int, int]]:
    """(days, sessions) before the start of each known (rollout, install) of `pairs`."""
    keys = sorted(set(pairs))
    out: dict[tuple[int, str], tuple[int, int]] = {}
    pair = tuple_(RolloutTenure.rollout_id, RolloutTenure.install_id)
    for part in chunks(keys, 500):
        for rid, iid, d, n in s.execute(select(RolloutTenure.rollout_id, RolloutTenure.install_id,
                                               RolloutTenure.days, RolloutTenure.sessions)
                                        .where(pair.in_(part))):
            out[(rid, iid)] = (int(d), int(n))
    return out


def add_decision(s: Session, ro: Rollout, *, by: str, action: str, share_from: float, share_to: float,
                 reason: str, statistics: dict | None, now: datetime) -> RolloutDecisionRow:
    row = RolloutDecisionRow(rollout_id=ro.id, at=now, by=by, action=action, share_from=share_from,
                             share_to=share_to, reason=reason, statistics=statistics)
    s.add(row)
    s.flush()
    return row


def decisions(s: Session, rollout_ids: Iterable[int], actions: Iterable[str] | None = None
              ) -> list[RolloutDecisionRow]:
    ids = sorted(set(rollout_ids))
    if not ids:
        return []
    q = select(RolloutDecisionRow).where(RolloutDecisionRow.rollout_id.in_(ids)).order_by(RolloutDecisionRow.id)
    if actions is not None:
        q = q.where(RolloutDecisionRow.action.in_(list(actions)))
    return list(s.scalars(q))


def arm_evidence(s: Session, rollout_id: int, cap: int) -> dict[str, list[tuple[InstallEvidence, int, int]]]:
    """Each arm's evidence sample: the `cap` installs with the lowest points of the keyed sample
    hash (one statement per arm, bounded by the cap, never by the rollout's traffic), each with
    its tenure (days, sessions before the start; (-1, -1): a rollout from before 0010)."""
    out: dict[str, list[tuple[InstallEvidence, int, int]]] = {"control": [], "canary": []}
    for arm in out:
        rows = s.execute(select(RolloutInstall, RolloutTenure.days, RolloutTenure.sessions)
                         .outerjoin(RolloutTenure, (RolloutTenure.rollout_id == RolloutInstall.rollout_id)
                                    & (RolloutTenure.install_id == RolloutInstall.install_id))
                         .where(RolloutInstall.rollout_id == rollout_id, RolloutInstall.arm == arm)
                         .order_by(RolloutInstall.position.asc().nulls_first(), RolloutInstall.install_id)
                         .limit(cap)).all()
        out[arm] = [(InstallEvidence(r.sessions, r.on_target_sessions, int(r.slow_frames), int(r.frames),
                                     tuple(float(x) for x in r.drains), tuple(int(x) for x in r.histogram),
                                     r.held_sessions, r.slow_sessions, r.judged_sessions),
                     -1 if d is None else int(d), -1 if n is None else int(n))
                    for r, d, n in rows]
    return out


Sessions = dict[tuple[int, str], tuple[str, float, list[SessionOutcome]]]


def add_sessions(s: Session, sessions: Sessions, caps: dict[int, tuple[int, int]]) -> list[tuple[int, str]]:
    """Add sessions to installs' evidence: {(rollout, install): (arm, point, outcomes)}, `point`
    the install's place in the keyed arm hash; `caps` per rollout: (sessions per install, installs
    per arm). An install new to an arm that has its installs joins only if its point is below the
    arm's highest kept one (`_within_caps`): each arm's sample converges on the installs with the
    lowest points, which no client can choose, rather than on the first to arrive, which a flood at
    the rollout's start would be. Blank rows are inserted first (ignoring those that exist), then
    every row is read for update and written back: two workers adding to one install wait for each
    other instead of losing a session. A batch touches many rollouts (one per GPU it holds): each
    step is one statement for all of them, in (rollout, install) order, so that concurrent batches
    lock rows in the same order. Returns the keys kept."""
    if not sessions:
        return []
    sessions = _within_caps(s, sessions, {rid: c[1] for rid, c in caps.items()})
    if not sessions:
        return []
    max_sessions = {rid: c[0] for rid, c in caps.items()}
    keys = sorted(sessions)
    blank = [{"rollout_id": rid, "install_id": iid, "arm": sessions[(rid, iid)][0],
              "position": sessions[(rid, iid)][1], "sessions": 0, "on_target_sessions": 0,
              "slow_frames": 0, "frames": 0, "drains": [], "histogram": [0] * BUCKETS,
              "held_sessions": 0, "slow_sessions": 0, "judged_sessions": 0}
             for rid, iid in keys]
    s.execute(_dialect_insert(s)(RolloutInstall).on_conflict_do_nothing(
        index_elements=["rollout_id", "install_id"]), blank)
    for part in chunks(keys, 500):
        rows = s.scalars(select(RolloutInstall).where(_PAIR.in_(part))
                         .order_by(RolloutInstall.rollout_id, RolloutInstall.install_id).with_for_update())
        for r in rows:
            arm, _, outcomes = sessions[(r.rollout_id, r.install_id)]
            if r.arm != arm:
                continue  # an install's arm is fixed for the rollout; a report saying otherwise is ignored
            ev = InstallEvidence(r.sessions, r.on_target_sessions, int(r.slow_frames), int(r.frames),
                                 tuple(r.drains), tuple(r.histogram), r.held_sessions, r.slow_sessions,
                                 r.judged_sessions)
            for o in outcomes:
                ev = ev.add(o, max_sessions[r.rollout_id])
            r.sessions, r.on_target_sessions = ev.sessions, ev.on_target_sessions
            r.slow_frames, r.frames = ev.slow_frames, ev.frames
            r.drains, r.histogram = list(ev.drains), list(ev.histogram)
            r.held_sessions, r.slow_sessions, r.judged_sessions = (ev.held_sessions, ev.slow_sessions,
                                                                   ev.judged_sessions)
    s.flush()
    return keys


_PAIR = tuple_(RolloutInstall.rollout_id, RolloutInstall.install_id)


def _within_caps(s: Session, sessions: Sessions, cap: dict[int, int]) -> Sessions:
    """The batch less the installs new to a full arm whose point is not below the arm's
    `cap`-th lowest. An arm's rows may so pass its cap (a newcomer is admitted without evicting:
    a delete here would lock rows out of the batches' order), but only by installs that outrank
    the sample, ever fewer as it fills (about cap x ln(installs seen / cap) in all); the
    evaluation reads the `cap` lowest (`arm_evidence`). Every read is one statement per
    (rollout, arm) of the batch or per 500 keys, bounded by the caps and the batch."""
    keys = sorted(sessions)
    rids = sorted({rid for rid, _ in keys})
    count: dict[tuple[int, str], int] = {
        (rid, arm): n for rid, arm, n in s.execute(
            select(RolloutInstall.rollout_id, RolloutInstall.arm, func.count())
            .where(RolloutInstall.rollout_id.in_(rids))
            .group_by(RolloutInstall.rollout_id, RolloutInstall.arm)).all()}
    known: set[tuple[int, str]] = set()
    for part in chunks(keys, 500):
        known.update((rid, iid) for rid, iid in s.execute(
            select(RolloutInstall.rollout_id, RolloutInstall.install_id).where(_PAIR.in_(part))).all())
    bar: dict[tuple[int, str], float] = {}
    for key, n in count.items():
        if n >= cap[key[0]]:
            kth = s.scalar(select(RolloutInstall.position)
                           .where(RolloutInstall.rollout_id == key[0], RolloutInstall.arm == key[1])
                           .order_by(RolloutInstall.position.asc().nulls_first(), RolloutInstall.install_id)
                           .offset(cap[key[0]] - 1).limit(1))
            bar[key] = -1.0 if kth is None else kth  # a sample of points from before 0006: full
    keep = dict(sessions)
    admitted: dict[tuple[int, str], float] = {}  # the highest point let in by this batch, per arm
    for rid, iid in keys:
        if (rid, iid) in known:
            continue
        arm, u, _ = sessions[(rid, iid)]
        a = (rid, arm)
        if a in bar:
            if u >= bar[a]:
                del keep[(rid, iid)]
            continue
        count[a] = count.get(a, 0) + 1
        admitted[a] = max(admitted.get(a, u), u)
        if count[a] >= cap[rid]:  # filled by this batch: the bar is the highest point now in it
            stored = s.scalar(select(func.max(RolloutInstall.position))
                              .where(RolloutInstall.rollout_id == rid, RolloutInstall.arm == arm))
            bar[a] = max(admitted[a], stored if stored is not None else -1.0)
    return keep
