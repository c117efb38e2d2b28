"""The workload contract (`contracts.workload`): validated on write as on read, so a bad export
never reaches the simulator's files, and what is written reads back as the same workload."""

from __future__ import annotations

import math
import tomllib
from pathlib import Path

import pytest
from pydantic import ValidationError

from contracts.workload import ARENA_WORKLOAD_FILE, load_workload, write_workload


def _arena_document() -> dict:
    with ARENA_WORKLOAD_FILE.open("rb") as fh:
        return tomllib.load(fh)


@pytest.mark.parametrize("spoil", [
    lambda d: d["tiers"][0].__setitem__("quality", 1.5),  # above the top tier's 1
    lambda d: d["tiers"][0]["passes"][0].__setitem__("coverage", math.nan),
    lambda d: d["tiers"].reverse(),  # not ordered by quality
    lambda d: d["tiers"][0]["passes"][0].__setitem__("shading_rate", 2),  # not in the schema
])
def test_a_bad_document_raises_and_writes_nothing(tmp_path: Path, spoil) -> None:  # type: ignore[no-untyped-def]
    doc = _arena_document()
    spoil(doc)
    out = tmp_path / "w.toml"
    out.write_text("# the file before\n")
    with pytest.raises(ValidationError):
        write_workload(doc, out, header="must not appear")
    assert out.read_text() == "# the file before\n"


def test_what_is_written_reads_back_as_the_same_workload(tmp_path: Path) -> None:
    doc = _arena_document()
    out = tmp_path / "w.toml"
    model = write_workload(doc, out, header="line one\n\nline three")
    assert out.read_text().startswith("# line one\n#\n# line three\n")
    assert load_workload(out) == model == load_workload(ARENA_WORKLOAD_FILE)
