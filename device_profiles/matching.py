"""GL_RENDERER string -> profile.

A renderer string is parsed into (family, model, cores). `exact` means the same GPU model (and
core count, where the string or the profile has one) and a unique profile; `family` means a known
family whose model or configuration we do not have, resolved to a neighbour; `default` means we
could not tell, and the conservative default profile is used. Junk never raises.

Family fallback is deliberately conservative where numbering tracks performance (Adreno, Mali,
Apple: the nearest *lower* known model, else the lowest), and picks the weakest known GPU where it
does not (PowerVR, Tegra).
"""

from __future__ import annotations

import re
from dataclasses import dataclass
from typing import Literal

from device_profiles.model import GpuProfile
from device_profiles.store import DEFAULT_ID, load_profiles

MatchKind = Literal["exact", "family", "default"]

_MAX_INPUT = 256
_NOISE = re.compile(r"\(tm\)|\(r\)|™|®|\bcorporation\b|\binc\.?|\bltd\.?|\bgpu\b")
_VENDORS = re.compile(r"^(?:qualcomm|arm|imagination technologies|imagination|nvidia)\s+")


@dataclass(frozen=True)
class Key:
    family: str
    model: str  # canonical model name, e.g. "530", "g71", "ge8320", "a10x", "k1"
    order: float  # ordering within the family (bigger = newer/faster where numbering says so)
    cores: int | None = None


@dataclass(frozen=True)
class Match:
    input: str
    normalized: str
    profile: GpuProfile
    kind: MatchKind

    def as_dict(self) -> dict[str, str]:
        return {"input": self.input, "profile": self.profile.id, "match": self.kind}


def normalize(gl_renderer: object) -> str:
    if not isinstance(gl_renderer, str):
        return ""
    s = gl_renderer[:_MAX_INPUT].lower()
    s = _NOISE.sub(" ", s)
    s = re.sub(r"[^a-z0-9\-\s.]", " ", s)
    s = re.sub(r"\s+", " ", s).strip()
    return _VENDORS.sub("", s)


def _cores(text: str | None) -> int | None:
    return int(text) if text else None


def parse(gl_renderer: object) -> Key | None:
    """Parse a renderer string into a key, or None when no known family is recognisable."""
    s = normalize(gl_renderer)
    if not s:
        return None
    if m := re.search(r"adreno\s*-?\s*(\d{3})(?!\d)", s):
        n = int(m.group(1))
        return Key("adreno", str(n), float(n))
    if m := re.search(r"(?:mali|immortalis)[\s\-]*([tg])\s*-?(\d{2,3})(?!\d)(?:[\s\-]*(?:immortalis)?)"
                      r"(?:[\s\-]*(?:mp|mc)\s*(\d{1,2}))?", s):
        letter, num = m.group(1), int(m.group(2))
        if letter == "t":
            order = 1000.0 + num
        elif num < 100:
            order = 2000.0 + num * 10
        else:
            order = 3000.0 + num
        return Key("mali", f"{letter}{num}", order, _cores(m.group(3)))
    if m := re.search(r"\bsgx\s*-?(\d{3})\s*(?:mp\s*(\d{1,2}))?", s):
        return Key("powervr", f"sgx{m.group(1)}", float(m.group(1)), _cores(m.group(2)))
    if m := re.search(r"(?:powervr|rogue)\s*(?:rogue\s*)?(g[a-z]{0,2})\s*-?(\d{4})\b", s):
        return Key("powervr", f"{m.group(1)}{m.group(2)}", float(m.group(2)))
    if m := re.search(r"\bapple\s*a(\d{1,2})\s*(x|z)?\b", s):
        variant = m.group(2) or ""
        return Key("apple", f"a{m.group(1)}{variant}", int(m.group(1)) + (0.5 if variant else 0.0))
    if m := re.search(r"\btegra\s*(x1|k1|4|3)?\b", s):
        model = m.group(1) or ""
        order = {"3": 3.0, "4": 4.0, "k1": 5.0, "x1": 6.0}.get(model, 0.0)
        return Key("tegra", model, order)
    if re.search(r"\b(mali|adreno|powervr|tegra)\b", s):
        family = re.search(r"\b(mali|adreno|powervr|tegra)\b", s).group(1)  # type: ignore[union-attr]
        return Key(family, "", -1.0)
    return None


def _profile_keys() -> list[tuple[Key, GpuProfile]]:
    keys: list[tuple[Key, GpuProfile]] = []
    for profile in load_profiles():
        if profile.id == DEFAULT_ID:
            continue
        for text in profile.renderer_strings:
            key = parse(text)
            if key is None:
                raise ValueError(f"{profile.id}: renderer string {text!r} does not parse")
            cores = key.cores if key.cores is not None else profile.core_count
            keys.append((Key(key.family, key.model, key.order, cores), profile))
    return keys


def _weakest(profiles: list[GpuProfile]) -> GpuProfile:
    return min(profiles, key=lambda p: (p.fp32_gflops.value, p.id))


def match(gl_renderer: object) -> Match:
    """The profile a GL_RENDERER string gets, and how it was matched. Never raises on junk."""
    text = gl_renderer if isinstance(gl_renderer, str) else ""
    normalized = normalize(gl_renderer)
    key = parse(gl_renderer)
    profiles = load_profiles()
    default = next(p for p in profiles if p.id == DEFAULT_ID)
    if key is None:
        return Match(text, normalized, default, "default")
    known = _profile_keys()
    same_model = [(k, p) for k, p in known if k.family == key.family and k.model == key.model]
    if key.model and same_model:
        distinct = {p.id: p for _, p in same_model}
        if key.cores is not None:
            exact = [p for k, p in same_model if k.cores == key.cores]
            if exact:
                return Match(text, normalized, exact[0], "exact")
            lower = [(k.cores or 0, p) for k, p in same_model if (k.cores or 0) <= key.cores]
            pick = max(lower, key=lambda t: t[0])[1] if lower else _weakest(list(distinct.values()))
            return Match(text, normalized, pick, "family")
        if len(distinct) == 1:
            return Match(text, normalized, next(iter(distinct.values())), "exact")
        return Match(text, normalized, _weakest(list(distinct.values())), "family")
    family = [(k, p) for k, p in known if k.family == key.family]
    if not family:
        return Match(text, normalized, default, "default")
    if key.family in ("powervr", "tegra") or key.order < 0:
        return Match(text, normalized, _weakest([p for _, p in family]), "family")
    lower = [(k, p) for k, p in family if k.order <= key.order]
    if lower:
        best = max(k.order for k, _ in lower)
        pick = _weakest([p for k, p in lower if k.order == best])
    else:
        least = min(k.order for k, _ in family)
        pick = _weakest([p for k, p in family if k.order == least])
    return Match(text, normalized, pick, "family")
