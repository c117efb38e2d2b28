"""Executing one INSERT over many rows, fast, on both backends.

SQLAlchemy runs an executemany with RETURNING as "insertmanyvalues": one INSERT with a VALUES row
per parameter set. psycopg then parses that statement (hundreds of KB, never cached) every time:
in the rebuild that parsing was half the time, and it costs ingest too. Building the upserts of
the rollups (150 columns) anew for each batch cost as much again, and an executemany pays
psycopg's per-row work for every row. So each statement is built once per process and dialect
(`build`, keyed by `name`); on PostgreSQL it becomes `INSERT ... SELECT * FROM unnest(arrays)`:
one statement, one parameter per column, one round trip, whatever the number of rows. Each array
goes as one array literal (`{a,b,c}`, built by str.join; psycopg's list adaptation costs about a
microsecond per element in Python). On SQLite (in-process, a fast parser) SQLAlchemy runs it as
an executemany. The rows of one call must have distinct keys (an upsert cannot touch a row twice
in one statement).
"""

from __future__ import annotations

import re
from collections import OrderedDict
from collections.abc import Callable, Iterator, Sequence
from contextlib import contextmanager
from datetime import date
from typing import Any

from sqlalchemy import bindparam
from sqlalchemy.dialects.postgresql import insert as pg_insert
from sqlalchemy.dialects.sqlite import insert as sqlite_insert
from sqlalchemy.orm import Session

_MAX_CACHED = 1024  # statements (the daily upsert has one per set of columns a batch adds to)
_STATEMENTS: OrderedDict[tuple[str, str], Any] = OrderedDict()
_SQL: OrderedDict[tuple[str, tuple[str, ...]], str] = OrderedDict()

Builder = Callable[[Any], Any]  # (the dialect's insert()) -> the statement


def _cached(cache: OrderedDict, key: Any, make: Callable[[], Any]) -> Any:
    got = cache.get(key)
    if got is None:
        got = cache[key] = make()
        while len(cache) > _MAX_CACHED:
            cache.popitem(last=False)
    else:
        cache.move_to_end(key)
    return got


def driver(s: Session) -> Any:
    """The session's psycopg connection, in the session's transaction (PostgreSQL only)."""
    return s.connection().connection.driver_connection


@contextmanager
def pipeline(s: Session) -> Iterator[None]:
    """PostgreSQL: the statements sent on `driver(s)` inside go to the server without waiting for
    each other's answers (psycopg's pipeline mode): one round trip up to the first result read (a
    fetch) and one at the end, instead of one each. Statements of the session itself (SQLAlchemy's)
    must not run inside. SQLite (in process, no round trips): nothing."""
    if s.get_bind().dialect.name != "postgresql":
        yield
        return
    with driver(s).pipeline():
        yield


def commit_in_pipeline(s: Session) -> None:
    """Inside `pipeline(s)`, PostgreSQL: COMMIT the session's transaction in the same round trip as
    the statements queued before it, instead of one more after the pipeline's. Ingest's last
    upserts lock the rows every batch adds to (a GPU's day, its votes); committed here, the server
    releases them as soon as they are written, not after their answer has come back and the
    session has sent COMMIT. The session's own commit then finds no transaction open (psycopg
    sends nothing), so this must be the transaction's last statement, and the session must hold
    no unflushed ORM change: its flush would run after this COMMIT, outside the transaction and
    its row locks (ValueError, before anything is sent; flush before the pipeline). SQLite:
    nothing (the session commits)."""
    if s.new or s.dirty or s.deleted:
        raise ValueError("the session holds ORM changes not flushed: they would be written after the COMMIT")
    if s.get_bind().dialect.name == "postgresql":
        driver(s).execute("COMMIT")


def chunks(xs: Sequence, n: int) -> Iterator[Sequence]:
    """`xs` in consecutive slices of at most `n` (statements and parameter lists stay bounded)."""
    for i in range(0, len(xs), n):
        yield xs[i : i + n]


def many(s: Session, name: str, build: Builder, rows: list[dict], returning: bool = False) -> list[tuple]:
    """Run the statement `build` makes once per row of `rows` (all with the same keys); returns
    what the rows returned (`returning`), else []."""
    if not rows:
        return []
    dialect = s.get_bind().dialect
    pg = dialect.name == "postgresql"
    stmt = _cached(_STATEMENTS, (name, dialect.name), lambda: build(pg_insert if pg else sqlite_insert))
    if not pg:
        result = s.execute(stmt, rows)
        return [tuple(r) for r in result] if returning else []
    cols = tuple(rows[0])
    sql = _cached(_SQL, (name, cols), lambda: _unnest(stmt, cols, dialect))
    with driver(s).cursor() as cur:
        cur.execute(sql, {c: array_literal([r[c] for r in rows]) for c in cols})
        return [tuple(r) for r in cur.fetchall()] if returning else []


def many_columns(s: Session, name: str, build: Builder, columns: dict[str, Sequence],
                 returning: bool = False) -> list[tuple]:
    """`many` for rows given as columns (name -> one value per row, all of one length): the
    rollups' daily rows have about 150 columns, and a dict per row only to be taken apart again
    per column was a third of their ingest cost (and a sixth of the install sums')."""
    if not columns:
        return []
    dialect = s.get_bind().dialect
    if dialect.name != "postgresql":
        names = list(columns)
        return many(s, name, build, [dict(zip(names, r, strict=True))
                                     for r in zip(*columns.values(), strict=True)], returning=returning)
    stmt = _cached(_STATEMENTS, (name, dialect.name), lambda: build(pg_insert))
    cols = tuple(columns)
    sql = _cached(_SQL, (name, cols), lambda: _unnest(stmt, cols, dialect))
    with driver(s).cursor() as cur:
        cur.execute(sql, {c: array_literal(v) for c, v in columns.items()})
        return [tuple(r) for r in cur.fetchall()] if returning else []


def _unnest(stmt: Any, cols: tuple[str, ...], dialect: Any) -> str:
    """The single-row form of `stmt`, its VALUES replaced by rows from arrays of each column (in
    the order the compiled INSERT lists its columns, which is the table's, not the rows')."""
    sql = str(stmt.values({k: bindparam(k) for k in cols}).compile(dialect=dialect))
    table = stmt.table
    head, sep, tail = sql.partition(" VALUES (")
    if not sep or not head.endswith(")"):
        raise ValueError(f"not a single-row INSERT: {sql[:200]}")
    listed = [c.strip().strip('"') for c in head[head.rindex("(") + 1 : -1].split(",")]
    if sorted(listed) != sorted(cols):
        raise ValueError(f"columns {listed} are not the rows' {cols}")
    arrays = ", ".join(f"%({c})s::{table.c[c].type.compile(dialect)}[]" for c in listed)
    ends = [i for i in (tail.find(") ON CONFLICT"), tail.find(") RETURNING")) if i >= 0]
    close = min(ends) if ends else tail.rindex(")")  # the ")" that closes VALUES
    return f"{head} SELECT * FROM unnest({arrays}){tail[close + 1:]}"


# needs no quotes inside an array literal (NULL, in any case, would be read as a null)
_PLAIN = re.compile(r"^(?![Nn][Uu][Ll][Ll]$)[A-Za-z0-9._:+\-]+$")


def _element(v: object) -> str:
    if v is None:
        return "NULL"
    if isinstance(v, bool):
        return "t" if v else "f"
    if isinstance(v, int | float):
        return repr(v)
    if isinstance(v, date):
        return v.isoformat()
    text = str(v)
    if _PLAIN.match(text):
        return text
    return '"' + text.replace("\\", "\\\\").replace('"', '\\"') + '"'


_NUMBERS = frozenset((int, float))  # by type(), so never bool
_NUMBERS_OR_NULL = frozenset((int, float, type(None)))
_BOOLS_OR_NULL = frozenset((bool, type(None)))
_BOOL_TEXT = {True: "t", False: "f", None: "NULL"}
_TEXT_OR_NULL = frozenset((str, type(None)))
_SEP, _NULL_MARK = "\x00", "\x01"  # never in a stored text (the schema refuses NUL; checked anyway)


def _quoted(values: Sequence) -> str | None:
    """Every value quoted, None as NULL (a quoted NULL is the text NULL), escaped in one pass
    over the joined text instead of two replaces per value; None when a value holds one of the
    markers the pass relies on (then `_element`, value by value)."""
    nulls = values.count(None) if isinstance(values, list) else sum(v is None for v in values)
    joined = _SEP.join([_NULL_MARK if v is None else v for v in values] if nulls else values)
    if joined.count(_SEP) != len(values) - 1 or joined.count(_NULL_MARK) != nulls:
        return None
    text = '{"' + joined.replace("\\", "\\\\").replace('"', '\\"').replace(_SEP, '","') + '"}'
    return text.replace(f'"{_NULL_MARK}"', "NULL") if nulls else text


def array_literal(values: Sequence) -> str:
    """A PostgreSQL array literal of `values` (the common cases by C-level passes: a per-element
    Python check was a fifth of the rollups' ingest cost, and `_element` per value of the raw
    rows' nullable columns a tenth of the insert's)."""
    types = set(map(type, values))
    if types == {str}:
        if all(map(_PLAIN.match, values)):
            return "{" + ",".join(values) + "}"  # ids, profile ids, tiers
    if types <= _TEXT_OR_NULL and types != {type(None)}:
        # GPU strings, device models, JSON: every one quoted
        got = _quoted(values)
        if got is not None:
            return got
    elif types <= _NUMBERS:
        return "{" + ",".join(map(repr, values)) + "}"  # counts and sums (repr: what _element writes)
    elif types <= _NUMBERS_OR_NULL:  # a number's repr never holds "None"
        return "{" + ",".join(map(repr, values)).replace("None", "NULL") + "}"
    elif types <= _BOOLS_OR_NULL:
        return "{" + ",".join(map(_BOOL_TEXT.__getitem__, values)) + "}"
    return "{" + ",".join(map(_element, values)) + "}"
