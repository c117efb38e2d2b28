"""Rollups and evidence: additive upserts at ingest (and rebuild), and the reads of the dashboard
and the policy. Every write adds to what is stored (`col = col + excluded.col`), so any split of
the reports into batches gives the same tables."""

from __future__ import annotations

from collections import Counter
from collections.abc import Iterable, Sequence
from datetime import date
from functools import lru_cache
from typing import Any

import numpy as np
from sqlalchemy import (
    Float,
    Select,
    and_,
    bindparam,
    case,
    cast,
    delete,
    func,
    literal_column,
    select,
    tuple_,
)
from sqlalchemy.dialects.sqlite import insert as sqlite_insert
from sqlalchemy.orm import Session

from service.store.batch import chunks, many, many_columns
from service.tables import (
    EVIDENCE_KEY,
    ROLLUP_KEY,
    InstallVote,
    RollupDaily,
    VersionEvidence,
)

Key5 = tuple[date, str, int, str, str]  # day, profile, settings version, tier, release
Key4 = tuple[str, str, int, str]  # profile, release, settings version, install
Key3 = tuple[str, str, int]  # profile, release, settings version

INSTALL_SUMS = ("sessions", "counted", "missed", "long", "room", "drain_sum", "drain_n")
VOTES = ("installs", "missed", "long_installs", "room", "drain_installs", "drain_over", "drain_high",
         "sessions", "long_sessions")
_CHUNK = 5000
_ZERO = literal_column("0")  # in the SQL text, not one more bound parameter per column


# Every upsert runs over its rows in key order: two transactions that touch the same rows then
# lock them in the same order, so they wait for each other instead of deadlocking.


def _adding(ins: Any, table: Any, key: Sequence[str], add: Sequence[str], **more: Any) -> Any:
    stmt = ins(table)
    return stmt.on_conflict_do_update(index_elements=list(key),
                                      set_={**{c: table.c[c] + stmt.excluded[c] for c in add}, **more})


def add_daily(s: Session, sums: dict[Key5, Sequence[float]], installs_added: Counter[Key5],
              columns: Sequence[str]) -> None:
    """Add to the daily rows: `sums` holds each row's values in the order of `columns`. Only the
    columns some row adds to are named (the rest stay). Built by column, not by row."""
    if not sums:
        return
    t = RollupDaily.__table__
    keys = sorted(sums)
    for part in chunks(keys, _CHUNK):
        values = list(zip(*(sums[k] for k in part), strict=True))
        named = dict(zip(ROLLUP_KEY, zip(*part, strict=True), strict=True))
        for c, v in zip((*columns, "installs"), (*values, tuple(installs_added.get(k, 0) for k in part)),
                        strict=True):
            if any(v):
                named[c] = v
        used = [c for c in named if c not in ROLLUP_KEY]
        many_columns(s, f"daily:{','.join(used)}", lambda ins, used=used: _adding(ins, t, ROLLUP_KEY, used),
                     named)


def _installs_stmt(ins: Any) -> Any:
    t = InstallVote.__table__
    key = (*EVIDENCE_KEY, "install_id")
    stmt = ins(t)
    greatest = func.max if ins is sqlite_insert else func.greatest  # SQLite's max() of two is scalar
    # SET sees the row before the update on its right-hand side: prev_day = the last day till now
    return (stmt.on_conflict_do_update(
        index_elements=list(key),
        set_={**{c: t.c[c] + stmt.excluded[c] for c in INSTALL_SUMS},
              "last_day": greatest(t.c.last_day, stmt.excluded.last_day), "prev_day": t.c.last_day})
            .returning(*(t.c[c] for c in (*key, *INSTALL_SUMS, "prev_day"))))


def add_install_sums(s: Session, sums: dict[Key4, dict[str, float]], day: dict[Key4, date]
                     ) -> tuple[dict[Key4, dict[str, float]], dict[Key4, date | None]]:
    """Add to each install's sums; returns the sums after the addition, and for each install the
    last day it had played before (None: its first report on this settings version)."""
    if not sums:
        return {}, {}
    key = (*EVIDENCE_KEY, "install_id")
    ordered = sorted(sums)  # the lock order
    out: dict[Key4, dict[str, float]] = {}
    before: dict[Key4, date | None] = {}
    n, m = len(key), len(key) + len(INSTALL_SUMS)
    for part in chunks(ordered, _CHUNK):
        # by columns: a dict per install, only to be taken apart per column, was a sixth of this
        columns: dict[str, Sequence] = dict(zip(key, zip(*part, strict=True), strict=True))
        columns.update({c: [sums[k][c] for k in part] for c in INSTALL_SUMS})
        columns["last_day"] = [day[k] for k in part]
        for r in many_columns(s, "installs", _installs_stmt, columns, returning=True):
            k = tuple(r[:n])
            out[k] = dict(zip(INSTALL_SUMS, r[n:m], strict=True))  # type: ignore[index]
            before[k] = r[m]  # type: ignore[index]
    return out, before


def add_votes(s: Session, votes: dict[Key3, dict[str, int]]) -> None:
    votes = {k: v for k, v in votes.items() if any(v.values())}
    if not votes:
        return
    t = VersionEvidence.__table__
    rows = [{**dict(zip(EVIDENCE_KEY, k, strict=True)), **v} for k, v in sorted(votes.items())]
    for part in chunks(rows, _CHUNK):
        many(s, "votes", lambda ins: _adding(ins, t, EVIDENCE_KEY, VOTES), list(part))


def clear_from(s: Session, first_day: date | None) -> None:
    """Forget what `analytics rebuild` recomputes: the daily rollups from `first_day` on (older
    days have no raw rows left and are kept) and all evidence (rebuilt from the raw rows kept)."""
    if first_day is not None:
        s.execute(delete(RollupDaily).where(RollupDaily.day >= first_day))
    s.execute(delete(InstallVote))
    s.execute(delete(VersionEvidence))


def _withdrawn(c: Any, max_drain: float) -> list[Any]:
    """SUMs of the votes the installs `c` (columns of install_evidence) cast, in `VOTES` order: the
    rules of `service.rollups.votes` in SQL (a test checks that expiring every install brings
    `version_evidence` back to zero). `drain_high` is over 0.8 x the limit, computed in Python as
    `votes` computes it."""
    def n(cond: Any) -> Any:
        return func.coalesce(func.sum(case((cond, 1), else_=0)), 0)

    mean = c.drain_sum / func.nullif(c.drain_n, 0)  # NULL without drain: compares false
    exprs = {
        "installs": n(c.counted > 0), "missed": n(and_(c.counted > 0, 2 * c.missed > c.counted)),
        "long_installs": n(c.long > 0), "room": n(and_(c.long > 0, 2 * c.room > c.long)),
        "drain_installs": n(c.drain_n > 0), "drain_over": n(mean > max_drain),
        "drain_high": n(mean > 0.8 * max_drain),
        "sessions": func.coalesce(func.sum(c.counted), 0), "long_sessions": func.coalesce(func.sum(c.long), 0),
    }
    return [exprs[v] for v in VOTES]


def expire_installs(s: Session, before: date, limit: int, max_drain: float
                    ) -> tuple[int, dict[Key3, dict[str, int]]]:
    """Delete at most `limit` installs not seen since `before`; returns how many, and per settings
    version the votes they had cast (to withdraw from `version_evidence`). Set-based: the
    installs never come into Python, only a row per settings version. PostgreSQL: one statement
    (DELETE ... RETURNING under the aggregate) over installs locked FOR UPDATE SKIP LOCKED (an
    install an ingest holds is left for the next run: ingest moves it forward anyway). SQLite: the
    caller holds the write lock (`locks.write_lock`), so the SELECT and the DELETE see one state."""
    t = InstallVote.__table__
    key = [t.c[c] for c in (*EVIDENCE_KEY, "install_id")]
    cols = [t.c[c] for c in (*EVIDENCE_KEY, *INSTALL_SUMS)]
    pg = s.get_bind().dialect.name == "postgresql"
    if pg:
        batch = (select(*key).where(t.c.last_day < before).order_by(t.c.last_day).limit(limit)
                 .with_for_update(skip_locked=True).cte("batch"))
        src = delete(t).where(tuple_(*key).in_(select(*batch.c))).returning(*cols).cte("gone")
    else:
        rowid = literal_column("rowid")
        batch_ids = select(rowid).select_from(t).where(t.c.last_day < before).order_by(t.c.last_day, rowid)
        batch_ids = batch_ids.limit(limit)
        src = select(*cols).where(rowid.in_(batch_ids)).subquery("gone")
    groups = [src.c[c] for c in EVIDENCE_KEY]
    rows = s.execute(select(*groups, func.count(), *_withdrawn(src.c, max_drain))
                     .group_by(*groups).order_by(*groups)).all()
    if not pg:
        s.execute(delete(t).where(literal_column("rowid").in_(batch_ids)))
    out = {tuple(r[:3]): dict(zip(VOTES, map(int, r[4:]), strict=True)) for r in rows}
    return sum(int(r[3]) for r in rows), out  # type: ignore[return-value]


# -- reads ----------------------------------------------------------------------------------

def version_evidence(s: Session, versions: Iterable[int]) -> dict[Key3, dict[str, int]]:
    """Votes of every (GPU, release) on the given settings versions (the policy's only read)."""
    t = VersionEvidence.__table__
    vs = sorted(set(versions))
    out: dict[Key3, dict[str, int]] = {}
    for part in chunks(vs, 500):
        for r in s.execute(select(t).where(t.c.settings_version.in_(list(part)))):
            m = r._mapping
            out[(m["profile_id"], m["app_version"], m["settings_version"])] = {c: int(m[c]) for c in VOTES}
    return out


@lru_cache(maxsize=32)
def _sums_statement(group: tuple[str, ...], columns: tuple[str, ...], since: bool, until: bool,
                    app_version: bool, profile_id: bool) -> Select:
    # built once per shape (the dashboard's has 100+ SUMs: building it took about 4 ms of a 70 ms
    # request); the filters' values are bound parameters
    t = RollupDaily.__table__
    keys = [t.c[g] for g in group]
    # SUM of a BIGINT is NUMERIC in PostgreSQL, which the driver turns into a Decimal per value:
    # the sums come back as doubles, which is what the dashboard computes in anyway
    q = select(*keys, *(cast(func.coalesce(func.sum(t.c[c]), _ZERO), Float) for c in columns))
    if since:
        q = q.where(t.c.day >= bindparam("since"))
    if until:
        q = q.where(t.c.day <= bindparam("until"))
    if app_version:
        q = q.where(t.c.app_version == bindparam("app_version"))
    if profile_id:
        q = q.where(t.c.profile_id == bindparam("profile_id"))
    return q.group_by(*keys).order_by(*keys)


def daily_sums(s: Session, group: Sequence[str], columns: Sequence[str], since: date | None,
               until: date | None = None, app_version: str | None = None,
               profile_id: str | None = None) -> tuple[list[tuple], np.ndarray]:
    """SUM of `columns` over the daily rollups, grouped by `group` (names of key columns), in a
    day range and optionally one release or one GPU: the dashboard's reads. The group keys, in key
    order, and the sums as one float64 matrix (a row per key, a column per name of `columns`)."""
    params = {k: v for k, v in (("since", since), ("until", until), ("app_version", app_version),
                                ("profile_id", profile_id)) if v is not None}
    q = _sums_statement(tuple(group), tuple(columns), since is not None, until is not None,
                        app_version is not None, profile_id is not None)
    rows = s.execute(q, params).all()
    n = len(group)
    sums = np.array([r[n:] for r in rows], dtype=np.float64).reshape(len(rows), len(columns))
    return [tuple(r[:n]) for r in rows], sums
