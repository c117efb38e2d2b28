"""The graphics preset a row of the shared results table was played at, read from its `setting` text.

The table's settings are the sources' own words ("Highest graphics settings", "Smooth graphics +
Extreme (60) fps", "recommended Medium graphics", "NanoReview label [Ultra]"). A row is played at
the tier its words name: the vocabulary of `simulator/data/fit_presets.toml` (validated here), the
base's own tier names, and the aggregator's bracketed labels. A text that names no preset, or
presets of different tiers, has no tier: the caller skips and lists the row (or uses `--tier`),
because a default of the top tier would fit a game played at its lowest preset as if at its
highest.
"""

from __future__ import annotations

import re
import tomllib
from functools import cache
from pathlib import Path

from pydantic import BaseModel, ConfigDict, Field

from contracts.workload import Workload

FILE = Path(__file__).resolve().parents[1] / "data" / "fit_presets.toml"


class Preset(BaseModel):
    model_config = ConfigDict(extra="forbid", frozen=True)
    words: list[str] = Field(min_length=1)
    tier: str  # "top", "bottom" or a tier name (a name the base lacks makes the words unknown)
    note: str


class PresetTable(BaseModel):
    model_config = ConfigDict(extra="forbid", frozen=True)
    preset: list[Preset] = Field(min_length=1)


@cache
def presets() -> PresetTable:
    with FILE.open("rb") as fh:
        return PresetTable.model_validate(tomllib.load(fh))


def _words(base: Workload) -> dict[str, int]:
    """Every recognised word (lower case) -> the base's tier index."""
    names = [t.name.lower() for t in base.tiers]
    out: dict[str, int] = {}
    for n in names:
        out[n] = names.index(n)
        out[n.replace("-", " ")] = names.index(n)  # "very low" as well as "very-low"
    for p in presets().preset:
        i = {"top": len(names) - 1, "bottom": 0}.get(p.tier)
        if i is None:
            if p.tier.lower() not in names:
                continue  # this base has no such tier: the word means nothing here
            i = names.index(p.tier.lower())
        for w in p.words:
            out[w.lower()] = i
    return out


def preset_tier(text: str, base: Workload) -> tuple[int | None, str]:
    """The tier the setting text names and the words that name it, or (None, why not)."""
    words = _words(base)
    # the longest words first, so that "ultra hd" is one word and not "ultra" + "hd"
    pattern = re.compile(r"(?<![\w-])(" + "|".join(re.escape(w) for w in
                                                   sorted(words, key=len, reverse=True))
                         + r")(?![\w-])", re.IGNORECASE)
    found = {m.group(1).lower() for m in pattern.finditer(text)}
    tiers = {words[w] for w in found}
    if not tiers:
        return None, "no graphics preset named in the setting text"
    if len(tiers) > 1:
        named = ", ".join(f"{w!r} = {base.tiers[words[w]].name}" for w in sorted(found))
        return None, f"the setting text names several presets ({named})"
    return tiers.pop(), ", ".join(sorted(found))


def tier_alias(name: str, base: Workload) -> int | None:
    """The tier a studio's `tier` cell means when it is a preset word rather than a tier name
    ("max", "highest", "lowest"): the same vocabulary as the table's setting text, whole cell only."""
    return _words(base).get(name.strip().lower())
