"""store.batch.array_literal: what PostgreSQL reads from each literal is the values it was made of,
for every kind of column the raw rows and rollups send (text that needs quoting, NULLs among
text, numbers and booleans, infinities), checked by the real parser."""

from __future__ import annotations

import math
import random

import psycopg
import pytest

from service.store.batch import array_literal
from service.testing import PG_ADMIN

AWKWARD = ['a', '"', "\\", " ", "NULL", "null", "é", ",", "{", "}", "\x01", "", "Adreno (TM) 530", "[1, 2]"]
NUMBERS = [0, 1, -2, 3.5, 0.1, 1e300, -1e-300, 10**15, float("inf"), float("-inf")]


def _values(rng: random.Random, kind: str) -> list[object]:
    n = rng.randint(1, 7)
    nulls = kind.endswith("?")
    out: list[object] = []
    for _ in range(n):
        if nulls and rng.random() < 0.4:
            out.append(None)
        elif kind.startswith("text"):
            out.append("".join(rng.choice(AWKWARD) for _ in range(rng.randint(0, 3))))
        elif kind.startswith("float"):
            out.append(rng.choice(NUMBERS))
        else:
            out.append(rng.random() < 0.5)
    return out


@pytest.mark.parametrize("kind,cast", [("text", "text[]"), ("text?", "text[]"), ("float", "float8[]"),
                                       ("float?", "float8[]"), ("bool", "bool[]"), ("bool?", "bool[]")])
def test_postgresql_reads_back_the_values(kind: str, cast: str) -> None:
    rng = random.Random(kind)
    cases = [_values(rng, kind) for _ in range(300)]
    cases.append([None] * 3)
    with psycopg.connect(PG_ADMIN, autocommit=True) as c:
        for values in cases:
            got = c.execute(f"SELECT %s::{cast}", (array_literal(values),)).fetchone()[0]
            if kind.startswith("float"):
                assert len(got) == len(values)
                for g, v in zip(got, values, strict=True):
                    assert (g is None and v is None) or g == v or (math.isinf(g) and g == v), (values, got)
            else:
                assert got == values, (values, array_literal(values))


def test_text_with_nul_falls_back_value_by_value() -> None:
    # NUL is the one-pass escape's separator: such a list is quoted value by value (PostgreSQL
    # then refuses the NUL itself, as it always did)
    assert array_literal(["a b", "c\x00d"]) == '{"a b","c\x00d"}'
    assert array_literal(["a b", None, "\x01"]) == '{"a b",NULL,"\x01"}'


def test_json_texts_are_json_dumps_of_each_value() -> None:
    # the raw rows' JSON columns: one dumps for all, cut between values; a value whose own text
    # holds the cut ("], [") must not be cut
    import json

    from service.store.reports import json_texts

    rng = random.Random(7)

    def value() -> object:
        k = rng.random()
        if k < 0.2:
            return None
        if k < 0.4:
            return [rng.randint(0, 10**9) for _ in range(rng.randint(0, 4))]
        if k < 0.6:
            return [{"t_s": rng.random() * 100, "headroom": 0.5, "status": 1} for _ in range(rng.randint(0, 3))]
        if k < 0.8:
            return [[1], [2, [3]], "], [", {"a": "], ["}][: rng.randint(0, 4)]
        return []

    for _ in range(3000):
        values = [value() for _ in range(rng.randint(0, 6))]
        assert json_texts(values) == [None if v is None else json.dumps(v) for v in values], values
