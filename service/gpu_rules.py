"""GPU string -> profile for the service: device_profiles.match, refined by ordered regex rules."""

from __future__ import annotations

import re
import tomllib
from dataclasses import dataclass
from functools import lru_cache
from pathlib import Path

from device_profiles import get_profile, load_profiles, match
from device_profiles.matching import normalize

RULES_FILE = Path(__file__).with_name("data") / "gpu_rules.toml"


@dataclass(frozen=True)
class Rule:
    pattern: re.Pattern[str]
    profile: str
    note: str


@lru_cache(maxsize=1)
def rules() -> tuple[Rule, ...]:
    with RULES_FILE.open("rb") as fh:
        data = tomllib.load(fh)
    out = tuple(Rule(re.compile(r["pattern"]), r["profile"], r["note"]) for r in data["rules"])
    for r in out:
        get_profile(r.profile)  # a rule must name a real profile
    return out


@dataclass(frozen=True)
class Resolved:
    profile_id: str
    match: str  # exact | family | default (override is decided by the settings layer)


def _by_device_model(gpu: str, device_model: str) -> str | None:
    """Several configurations report one GL_RENDERER (Mali-G71 MP8 and MP20): the device decides."""
    key = normalize(gpu)
    want = re.sub(r"[^a-z0-9]+", " ", device_model.lower()).strip()
    if not want:
        return None
    exact, partial = [], []
    for p in load_profiles():
        if any(normalize(r) == key for r in p.renderer_strings):
            names = [re.sub(r"[^a-z0-9]+", " ", d.name.lower()).strip() for d in p.devices]
            if want in names:
                exact.append(p.id)
            elif any(want in n or n in want for n in names):
                partial.append(p.id)
    hits = exact or partial
    return hits[0] if len(hits) == 1 else None


@lru_cache(maxsize=65536)
def resolve(gpu: str, device_model: str = "") -> Resolved:
    m = match(gpu)
    if m.kind == "exact":
        return Resolved(m.profile.id, "exact")
    if device_model and (pid := _by_device_model(gpu, device_model)):
        return Resolved(pid, "exact")
    text = normalize(gpu)
    for rule in rules():
        if rule.pattern.search(text):
            return Resolved(rule.profile, "family")
    return Resolved(m.profile.id, m.kind)
