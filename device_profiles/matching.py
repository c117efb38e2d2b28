"""The one GL_RENDERER resolver: string (and device model) -> profile, used by the CLI, the
simulator and the service alike.

Order, first answer wins:
1. a profile's own renderer string (normalised): `exact`; when the string names no core count and
   the model has several profiled configurations (Mali-G71 MP2/MP8/MP20, Mali-T628 MP2/MP6), the
   device model picks one (`exact`), else the weakest (`family`), never a stronger one; where a
   configuration with fewer cores ships without a profile, the weakest scaled down to it (`scaled`);
2. the ordered rules of `rules.toml` (as Unreal's device profiles): `rule`, a profile or an
   unsupported GPU class (OpenGL ES 2.0 only);
3. model-number logic on the parsed string: the same model and core count (`exact`); a Mali core
   count without a profile scales a sibling of the same GPU by cores (`scaled`), and so does a Mali
   string without core count whose smallest shipping configuration (rules.toml `mali_min_cores`,
   from the shared data) has no profile; an unknown model of a known series maps to the nearest
   profile that is not stronger than it (`family`): Adreno pools its generation's lower numbers with
   the previous generations' models of its class or below (3xx < 4xx < ... < 8xx, the second digit
   the performance class), nearest class first, and never crosses a generation upward; Mali compares
   architecture generation and class, and takes no more cores than the smallest that ships; PowerVR
   Rogue never falls to SGX; and whatever is picked is no stronger than any profiled model numbered
   above the string;
4. nothing recognisable, or a family named without a model: the conservative default (`default`),
   which is weaker than every supported profile.

Strength is the calibrated prediction of GFXBench Manhattan 3.0 (review level). Junk never raises.
"""

from __future__ import annotations

import math
import re
import tomllib
from dataclasses import dataclass
from functools import lru_cache
from pathlib import Path
from typing import Any, Literal

from device_profiles.model import Calibration, Figure, GpuProfile
from device_profiles.store import DEFAULT_ID, load_profiles

MatchKind = Literal["exact", "rule", "family", "scaled", "default"]
RULES_FILE = Path(__file__).with_name("rules.toml")

_MAX_INPUT = 256
_NOISE = re.compile(r"\(tm\)|\(r\)|™|®|\bcorporation\b|\binc\.?|\bltd\.?|\bgpu\b")
_VENDORS = re.compile(r"^(?:qualcomm|arm|imagination technologies|imagination|nvidia|samsung)\s+")
_ANGLE = re.compile(r"^\s*angle\s*\((.*)\)")
_CACHE_MAX = 65536

# Mali architecture generation of the two-digit G models (Bifrost and the first Valhall)
_MALI_G2 = {"71": 4, "51": 4, "72": 5, "31": 5, "76": 6, "52": 6, "77": 7, "57": 7, "78": 8, "68": 8}


@dataclass(frozen=True)
class Key:
    family: str  # adreno, mali, powervr, sgx, apple, tegra, xclipse
    model: str  # canonical model, e.g. "642l", "g76", "ge8320", "a15", "k1"; "" = family only
    gen: float  # architecture generation (ordering)
    cls: float  # performance class within the generation
    number: float  # the family's numbering (ordering)
    cores: int | None = None


@dataclass(frozen=True)
class Unsupported:
    id: str
    name: str
    reason: str


@dataclass(frozen=True)
class Match:
    input: str
    normalized: str
    profile: GpuProfile | None  # None only for an unsupported GPU class without a profile
    kind: MatchKind
    via: str  # which rule, sibling or neighbour gave the answer
    unsupported_class: Unsupported | None = None
    settings_profile: str = ""  # whose stored settings a server hands out ("" when unsupported)

    @property
    def profile_id(self) -> str:
        if self.profile is not None:
            return self.profile.id
        assert self.unsupported_class is not None
        return self.unsupported_class.id

    @property
    def supported(self) -> bool:
        return self.profile is not None and self.profile.supported

    @property
    def reason(self) -> str | None:
        if self.unsupported_class is not None:
            return self.unsupported_class.reason
        return self.profile.unsupported_reason if self.profile is not None else None

    def as_dict(self) -> dict[str, object]:
        out: dict[str, object] = {"input": self.input, "profile": self.profile_id,
                                  "match": self.kind, "via": self.via, "supported": self.supported}
        if not self.supported:
            out["reason"] = self.reason
        return out


def normalize(gl_renderer: object) -> str:
    if not isinstance(gl_renderer, str):
        return ""
    s = gl_renderer[:_MAX_INPUT].lower()
    s = _NOISE.sub(" ", s)
    if m := _ANGLE.match(s):  # ANGLE (Vendor, Renderer, Version) or ANGLE (Renderer) on Vulkan x
        parts = [p.strip() for p in m.group(1).split(",")]
        s = parts[1] if len(parts) >= 2 else parts[0]
    s = re.sub(r"[^a-z0-9\-\s.]", " ", s)
    s = re.sub(r"\s+", " ", s).strip()
    return _VENDORS.sub("", s)


def _cores(s: str, start: int) -> int | None:
    m = re.match(r"[\s\-]*(?:immortalis)?[\s\-]*(?:mp|mc)\s*(\d{1,2})\b", s[start:])
    return int(m.group(1)) if m else None


def parse_normalized(s: str) -> Key | None:
    """A key for a normalised string, or None when no known family is recognisable."""
    if not s:
        return None
    if m := re.search(r"adreno\s*-?\s*(\d{3})(l?)(?![\da-z])", s):
        n = int(m.group(1))
        lite = m.group(2) == "l"
        return Key("adreno", f"{n}{'l' if lite else ''}", n // 100, (n // 10) % 10, n - 0.5 * lite)
    if m := re.search(r"(?:mali|immortalis)[\s\-]*([tg])\s*-?(\d{2,3})(?!\d)", s):
        letter, num = m.group(1), m.group(2)
        n = int(num)
        if letter == "t":
            gen, cls = {6: 1, 7: 2, 8: 3}.get(n // 100, 0), (n // 10) % 10
        elif len(num) == 2:
            gen, cls = _MALI_G2.get(num, 4 + int(num[1]) // 2), n // 10
        else:
            gen, cls = 9 + (n % 100 - 10) / 5, n // 100
        return Key("mali", f"{letter}{n}", gen, cls, gen * 10 + cls, _cores(s, m.end()))
    if m := re.search(r"\bsgx\s*-?(\d{3})", s):
        return Key("sgx", f"sgx{m.group(1)}", 5, 0, float(m.group(1)), _cores(s, m.end()))
    if m := re.search(r"(?:powervr|rogue)\s*(?:rogue\s*)?(g[a-z]{0,2})\s*-?(\d{4})\b", s):
        n = int(m.group(2))
        return Key("powervr", f"{m.group(1)}{n}", n // 1000, 0, float(n))
    if m := re.search(r"\bapple\s*a(\d{1,2})\s*(x|z)?\b", s):
        variant = m.group(2) or ""
        n = int(m.group(1)) + (0.5 if variant else 0.0)
        # the X/Z tablet parts are a stronger line: a phone part never falls to one
        return Key("apple", f"a{m.group(1)}{variant}", n, 1 if variant else 0, n)
    if m := re.search(r"\btegra\s*(x1|k1|4)\b", s):
        n = {"4": 4.0, "k1": 5.0, "x1": 6.0}[m.group(1)]
        return Key("tegra", m.group(1), n, 0, n)
    if m := re.search(r"\bxclipse\s*(\d{3})\b", s):
        n = int(m.group(1))
        return Key("xclipse", str(n), n // 100, 0, float(n))
    if m := re.search(r"\b(mali|adreno|powervr|tegra|xclipse|immortalis)\b", s):
        return Key({"immortalis": "mali"}.get(m.group(1), m.group(1)), "", -1, -1, -1.0)
    return None


def parse(gl_renderer: object) -> Key | None:
    return parse_normalized(normalize(gl_renderer))


# -- rules --------------------------------------------------------------------------------------
@dataclass(frozen=True)
class Rule:
    pattern: re.Pattern[str]
    profile: str | None
    unsupported: Unsupported | None
    note: str


@lru_cache(maxsize=1)
def _rules_file() -> dict[str, Any]:
    with RULES_FILE.open("rb") as fh:
        return tomllib.load(fh)


@lru_cache(maxsize=1)
def rules() -> tuple[Rule, ...]:
    data = _rules_file()
    out = []
    for r in data["rules"]:
        if ("profile" in r) == ("unsupported" in r):
            raise ValueError(f"rule {r['pattern']!r}: give exactly one of profile, unsupported")
        un = (Unsupported(r["unsupported"], r["name"], r["reason"]) if "unsupported" in r else None)
        out.append(Rule(re.compile(r["pattern"]), r.get("profile"), un, r["note"]))
    return tuple(out)


@lru_cache(maxsize=1)
def mali_min_cores() -> dict[str, tuple[int, str]]:
    """Mali model -> (the smallest core count that ships, where the shared data names it), for the
    models whose smallest configuration has no profile (`[[mali_min_cores]]` of rules.toml)."""
    out: dict[str, tuple[int, str]] = {}
    for r in _rules_file().get("mali_min_cores", []):
        model, cores, source = r.get("model"), r.get("cores"), r.get("source")
        if not (isinstance(model, str) and isinstance(cores, int) and cores >= 1
                and isinstance(source, str) and source.strip()):
            raise ValueError(f"mali_min_cores {r!r}: give model (str), cores (int >= 1), source")
        if model in out:
            raise ValueError(f"mali_min_cores: {model} listed twice")
        out[model] = (cores, source)
    return out


# -- the profile index --------------------------------------------------------------------------
def strength(p: GpuProfile) -> float:
    """Calibrated Manhattan 3.0 prediction (review level): what 'not stronger' compares."""
    if p.calibration is not None and "manhattan30" in p.calibration.predicted_fps:
        return p.calibration.predicted_fps["manhattan30"]
    return p.fp32_gflops.value * 0.05


@dataclass
class _Index:
    profiles: tuple[GpuProfile, ...]
    default: GpuProfile
    by_string: dict[str, list[GpuProfile]]
    keys: list[tuple[Key, GpuProfile]]
    by_id: dict[str, GpuProfile]
    cache: dict[tuple[str, str], Match]


_state: dict[str, _Index] = {}


def _index() -> _Index:
    profiles = load_profiles()
    cur = _state.get("index")
    if cur is not None and cur.profiles is profiles:
        return cur
    for r in rules():
        if r.profile is not None and not any(p.id == r.profile for p in profiles):
            raise ValueError(f"rule {r.pattern.pattern!r} names no profile: {r.profile}")
    idx = build_index(profiles)
    _state["index"] = idx
    return idx


def build_index(profiles: tuple[GpuProfile, ...]) -> _Index:
    """The lookup structures over a set of profiles (the store's, or a subset in tests)."""
    by_string: dict[str, list[GpuProfile]] = {}
    keys: list[tuple[Key, GpuProfile]] = []
    for p in profiles:
        if p.id == DEFAULT_ID:
            continue
        for text in p.renderer_strings:
            norm = normalize(text)
            by_string.setdefault(norm, []).append(p)
            key = parse_normalized(norm)
            if key is None or not key.model:
                raise ValueError(f"{p.id}: renderer string {text!r} does not name a model")
            cores = key.cores if key.cores is not None else p.core_count
            keys.append((Key(key.family, key.model, key.gen, key.cls, key.number, cores), p))
    default = next(p for p in profiles if p.id == DEFAULT_ID)
    return _Index(profiles, default, by_string, keys, {p.id: p for p in profiles}, {})


def _words(text: str) -> str:
    return re.sub(r"[^a-z0-9]+", " ", text.lower()).strip()


def _by_device_model(candidates: list[GpuProfile], device_model: str) -> GpuProfile | None:
    """Several configurations report one string: the device model decides, when it names one."""
    want = _words(device_model)
    if not want:
        return None
    exact, partial = [], []
    for p in candidates:
        names = [_words(d.name) for d in p.devices]
        if want in names:
            exact.append(p)
        elif any(want in n or n in want for n in names if n):
            partial.append(p)
    hits = exact or partial
    return hits[0] if len(hits) == 1 else None


def _weakest(profiles: list[GpuProfile]) -> GpuProfile:
    return min(profiles, key=lambda p: (strength(p), p.id))


def _distinct(profiles: list[GpuProfile]) -> list[GpuProfile]:
    return list({p.id: p for p in profiles}.values())


# -- scaled Mali configurations -----------------------------------------------------------------
def scale_by_cores(sibling: GpuProfile, model: str, cores: int) -> GpuProfile:
    """A derived profile of Mali `model` (e.g. "g76"): the sibling's per-core rates times `cores`;
    bandwidth (the memory system) and clocks stay the sibling's."""
    assert sibling.core_count
    f = cores / sibling.core_count
    how = (f"scaled by cores: {cores} / {sibling.core_count} x the {sibling.id} profile's "
           f"figure (no profile of this core count)")

    def fig(src: Figure, value: float) -> Figure:
        return Figure(value=round(value, 3), unit=src.unit, source="derived",
                      source_type="derived (arithmetic on the cited figures)",
                      derivation=f"{how}: {src.value:g} {src.unit} x {f:.3g}")

    cal = sibling.calibration
    if cal is not None:  # an upper bound: bandwidth does not scale
        cal = Calibration(efficiency=cal.efficiency, arch_key=cal.arch_key, fitted_benchmarks=[],
                          predicted_fps={b: round(v * f, 2) for b, v in cal.predicted_fps.items()})
    power = sibling.power.model_copy(update={
        "gpu_peak_w": fig(sibling.power.gpu_peak_w, sibling.power.gpu_peak_w.value * f)})
    return sibling.model_copy(update={
        "id": f"mali-{model}-mc{cores}-scaled",
        "name": f"Arm Mali-{model.upper()} MC{cores} (scaled from {sibling.id})",
        "renderer_strings": [],
        "core_count": cores,
        "fp32_gflops": fig(sibling.fp32_gflops, sibling.fp32_gflops.value * f),
        "texel_rate_gtexels": fig(sibling.texel_rate_gtexels, sibling.texel_rate_gtexels.value * f),
        "power": power,
        "benchmarks": [],
        "sustained": [],
        "anchor": None,
        "calibration": cal,
        "notes": f"Derived at match time: {how}. Device, memory and thermal figures are the sibling's.",
    })


def _settings_proxy(idx: _Index, derived: GpuProfile, sibling: GpuProfile) -> str:
    """Whose stored settings a derived profile gets: never a stronger GPU's."""
    if strength(sibling) <= strength(derived):
        return sibling.id
    weaker = [p for _, p in idx.keys if p.family == derived.family and p.supported
              and strength(p) <= strength(derived)]
    return max(weaker, key=lambda p: (strength(p), p.id)).id if weaker else idx.default.id


def _smallest_shipping(idx: _Index, family: str, model: str) -> tuple[GpuProfile, str, str] | None:
    """For a string without core count: the model's smallest profiled configuration scaled down to
    the smallest one that ships, where the data names a smaller one (else None: the profiles stand).
    Returns the derived profile, how, and whose settings it gets."""
    if family != "mali" or (row := mali_min_cores().get(model)) is None:
        return None
    configs = _distinct([p for k, p in idx.keys
                         if (k.family, k.model) == (family, model) and p.core_count])
    if not configs:
        return None
    sib = min(configs, key=lambda p: (p.core_count, strength(p)))
    cores, source = row
    if cores >= sib.core_count:  # type: ignore[operator]
        return None
    derived = scale_by_cores(sib, model, cores)
    how = (f"no core count in the string: the smallest {model.upper()} that ships, MC{cores} "
           f"({source}), scaled from {sib.id} ({sib.core_count} cores)")
    return derived, how, _settings_proxy(idx, derived, sib)


# -- family fallback ----------------------------------------------------------------------------
def _below(key: Key, k: Key) -> bool:
    """Whether a profiled key k is numbered below the string's key (not stronger by numbering)."""
    if key.family == "adreno":
        return (k.gen == key.gen and k.number < key.number) or (k.gen < key.gen and k.cls <= key.cls)
    if key.family == "mali":
        return k.gen <= key.gen and k.cls <= key.cls and (k.gen, k.cls) != (key.gen, key.cls)
    if key.family == "apple":
        return k.number < key.number and k.cls <= key.cls
    return k.number < key.number


def _above(key: Key, k: Key) -> bool:
    """Whether a profiled key k is numbered above the string's key (its strength bounds the pick)."""
    if key.family == "mali":
        return k.gen >= key.gen and k.cls >= key.cls and (k.gen, k.cls) != (key.gen, key.cls)
    return k.gen == key.gen and k.number > key.number


# Adreno's numbering carries a performance class (the second digit) and one configuration per
# model: the nearest model numbered below is the nearest class, its own generation and the one before
# it first (a 725 is a class-2 part: the 620, not the entry 702 of its own generation), then the newer
# generation, then the higher number (a 613 takes the 612, not the stronger 512 of an older line).
# Elsewhere the numbering says less about strength (Mali core counts, PowerVR lines): the nearest
# number below.
_CLASS_NUMBERED = ("adreno",)


def _nearness(key: Key, k: Key) -> tuple[float, ...]:
    """Sort key of a profiled model below the string, nearest first (ascending)."""
    if key.family in _CLASS_NUMBERED:
        return (max(key.gen - k.gen, 1), -k.cls, -k.gen, -k.number)
    if key.family == "mali":
        return (-k.gen, -k.cls)
    return (k.gen != key.gen, -k.number)


def _family_fallback(idx: _Index, key: Key) -> tuple[GpuProfile, str, Key] | None:
    """The nearest profiled model numbered below the string and not stronger than any numbered above
    it: its weakest configuration, how, and that model's key."""
    fam = [(k, p) for k, p in idx.keys if k.family == key.family and p.supported]
    upper = min((strength(p) for k, p in fam if _above(key, k)), default=math.inf)
    below: dict[str, list[tuple[Key, GpuProfile]]] = {}
    for k, p in fam:
        if _below(key, k):
            below.setdefault(k.model, []).append((k, p))
    # a model of several configurations counts as its weakest (the string names no core count)
    picks = {m: _weakest(_distinct([p for _, p in rows])) for m, rows in below.items()}
    order = sorted(picks, key=lambda m: (_nearness(key, below[m][0][0]), m))
    for model in order:
        if strength(picks[model]) <= upper:
            bound = ("" if math.isinf(upper) else
                     f", no stronger than the profiled models numbered above ({upper:.1f} fps)")
            return (picks[model], f"nearest profiled model numbered below {key.model}: {model}{bound}",
                    below[model][0][0])
    return None


# -- the resolver -------------------------------------------------------------------------------
def _resolve(idx: _Index, text: str, norm: str, device_model: str) -> Match:
    def answer(p: GpuProfile | None, kind: MatchKind, via: str, un: Unsupported | None = None,
               settings: str | None = None) -> Match:
        if settings is None:
            settings = p.id if p is not None and p.supported else ""
        return Match(text, norm, p, kind, via, un, settings)

    if text in idx.by_id:  # a profile id names its profile, at every entry point alike
        return answer(idx.by_id[text], "exact", "profile id")
    if not norm:
        return answer(idx.default, "default", "empty or unreadable renderer string")
    same = _distinct(idx.by_string.get(norm, []))
    smallest = None
    if same and (skey := parse_normalized(norm)) is not None and skey.cores is None:
        # no core count in the string (Mali drivers on Android report "Mali-T628"): every profiled
        # configuration of the model could be the phone, so the string names them all, and so does
        # a smaller configuration that ships without a profile
        same = _distinct(same + [p for k, p in idx.keys
                                 if (k.family, k.model) == (skey.family, skey.model)])
        smallest = _smallest_shipping(idx, skey.family, skey.model)
    if len(same) == 1 and smallest is None:
        return answer(same[0], "exact", "renderer string")
    if same:
        if pick := _by_device_model(same, device_model):
            return answer(pick, "exact", f"renderer string and device model {device_model!r}")
        if smallest is not None:
            return answer(smallest[0], "scaled", smallest[1], settings=smallest[2])
        return answer(_weakest(same), "family",
                      f"no core count in the string: weakest of {len(same)} configurations: "
                      + ", ".join(sorted(p.id for p in same)))
    for r in rules():
        if r.profile is not None and r.profile not in idx.by_id:
            continue  # a subset of the profiles (tests)
        if r.pattern.search(norm):
            if r.unsupported is not None:
                return answer(None, "rule", f"rule {r.pattern.pattern!r}: {r.note}", r.unsupported)
            return answer(idx.by_id[r.profile], "rule",
                          f"rule {r.pattern.pattern!r}: {r.note}")
    key = parse_normalized(norm)
    if key is None:
        return answer(idx.default, "default", "no known GPU family in the string")
    if not key.model:
        return answer(idx.default, "default", f"{key.family} named without a model")
    models = [(k, p) for k, p in idx.keys if k.family == key.family and k.model == key.model]
    if models:
        if key.cores is not None:
            hits = _distinct([p for k, p in models if k.cores == key.cores])
            if len(hits) == 1:
                return answer(hits[0], "exact", "model and core count")
            sibs = _distinct([p for k, p in models if p.core_count])
            if key.family == "mali" and sibs and not hits:
                lower = [p for p in sibs if p.core_count <= key.cores]  # type: ignore[operator]
                sib = (max(lower, key=lambda p: (p.core_count, -strength(p))) if lower
                       else min(sibs, key=lambda p: (p.core_count, strength(p))))
                derived = scale_by_cores(sib, key.model, key.cores)
                return answer(derived, "scaled",
                              f"{key.cores} cores scaled from {sib.id} ({sib.core_count} cores)",
                              settings=_settings_proxy(idx, derived, sib))
        distinct = _distinct([p for _, p in models])
        smallest = _smallest_shipping(idx, key.family, key.model) if key.cores is None else None
        if len(distinct) == 1 and smallest is None:
            return answer(distinct[0], "exact", "model")
        if pick := _by_device_model(distinct, device_model):
            return answer(pick, "exact", f"model and device model {device_model!r}")
        if smallest is not None:
            return answer(smallest[0], "scaled", smallest[1], settings=smallest[2])
        return answer(_weakest(distinct), "family",
                      f"weakest of {len(distinct)} configurations of this model: "
                      + ", ".join(sorted(p.id for p in distinct)))
    if fb := _family_fallback(idx, key):
        # the neighbour's configurations are not the only ones that ship: no core count in the
        # string, no more cores than its smallest
        if key.cores is None and (small := _smallest_shipping(idx, fb[2].family, fb[2].model)):
            return answer(small[0], "family", f"{fb[1]}; {small[1]}", settings=small[2])
        return answer(fb[0], "family", fb[1])
    return answer(idx.default, "default",
                  f"{key.family} {key.model}: no profiled model below it (conservative default)")


def match(gl_renderer: object, device_model: object = "", index: _Index | None = None) -> Match:
    """The profile a GL_RENDERER string (and device model) gets, and how. Never raises on junk.
    `index` (build_index) resolves against a subset of the profiles instead of the store's."""
    text = gl_renderer[:_MAX_INPUT] if isinstance(gl_renderer, str) else ""
    dm = device_model[:128] if isinstance(device_model, str) else ""
    idx = index if index is not None else _index()
    ck = (text, dm)
    hit = idx.cache.get(ck)
    if hit is not None:
        return hit
    out = _resolve(idx, text, normalize(gl_renderer), dm)
    if len(idx.cache) >= _CACHE_MAX:
        idx.cache.clear()
    idx.cache[ck] = out
    return out
