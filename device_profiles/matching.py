"""The one GL_RENDERER resolver: string (and device model) -> profile, used by the CLI, the
simulator and the service alike.

Order, first answer wins:
1. a name that names no model (a driver code name such as "PowerVR Rogue Han", a bare "tegra";
   shipping.toml `code_names`): the part a device model ties it to where a source says so (`rule`),
   else the conservative default (`default`);
2. a profile's own renderer string (normalised): `exact`; a Mali string without a core count
   ("Mali-G51", as Android drivers report it) is never `exact` by itself: the device model picks a
   profiled configuration when it names one (`exact`), else the answer is the smallest configuration
   that ships (shipping.toml, from the shared data and the profiles): its profile (`family`), or the
   nearest profiled configuration scaled to it by cores (`scaled`);
3. the ordered rules of `rules.toml` (as Unreal's device profiles): `rule`, a profile or an
   unsupported GPU class (OpenGL ES 2.0 only);
4. model-number logic on the parsed string: the same model and core count (`exact`); a Mali core
   count without a profile scales a sibling of the same GPU by cores (`scaled`), and a Mali model
   without one is assumed at its smallest shipping configuration as in 2; an unknown model of a known
   series maps to the nearest
   profile that is not stronger than it (`family`): Adreno pools its generation's lower numbers with
   the previous generations' models of its class or below (3xx < 4xx < ... < 8xx, the second digit
   the performance class), nearest class first, and never crosses a generation upward; Mali compares
   architecture generation and class, and takes no more cores than the smallest that ships; PowerVR
   Rogue never falls to SGX; and whatever is picked is no stronger than any profiled model numbered
   above the string;
5. nothing recognisable, or a family named without a model: the conservative default (`default`),
   which is weaker than every supported profile.

Every answer says which configuration it assumed and why (`Match.configuration`).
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
from device_profiles.shipping import code_names, shipping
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
    configuration: str = ""  # which configuration (core count) the answer assumed, and why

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
                                  "match": self.kind, "via": self.via, "supported": self.supported,
                                  "configuration": self.configuration}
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


def _names_one_device(a: str, b: str) -> bool:
    """Whether two device names (as _words) name one device: every word of the shorter is a word of
    the longer, and it has two or more ("huawei mate 9" in "huawei mate 9 mha xxx"; a lone "x" or
    "galaxy" names no one device)."""
    wa, wb = a.split(), b.split()
    short, long_ = (wa, wb) if len(wa) <= len(wb) else (wb, wa)
    return len(short) >= 2 and set(short) <= set(long_)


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
        elif any(_names_one_device(want, n) for n in names if n):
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


def _config_name(family: str, model: str, cores: int) -> str:
    return f"{family.capitalize()}-{model.upper()} MC{cores}"


def _assume_bare(idx: _Index, model: str, immortalis: bool,
                 ) -> tuple[GpuProfile, MatchKind, str, str, str] | None:
    """A Mali string naming model `model` and no core count: every configuration of the model that
    ships could be the phone, so the answer is the smallest that ships (shipping.toml), its profile
    when it has one, else the nearest profiled configuration scaled to it; never `exact`. Returns
    the profile, kind, how, whose settings it gets and the configuration assumed; None when the
    model has no profile."""
    every = _distinct([p for k, p in idx.keys if (k.family, k.model) == ("mali", model)])
    configs = [p for p in every if p.core_count]
    if not configs:
        if not every:
            return None
        pick = _weakest(every)
        why = (f"no core count in the string, in the data (shipping.toml) or in the profile: "
               f"{pick.id}, anchored on results that name none")
        return pick, "family", why, pick.id, f"not known ({why})"
    row = shipping().mali_model(model)
    ship = row.smallest(immortalis) if row is not None else None
    fewest = min(p.core_count for p in configs)  # type: ignore[type-var]
    name = ("Immortalis-" if immortalis else "Mali-") + model.upper()
    if ship is None or ship.cores >= fewest:
        pick = _weakest([p for p in configs if p.core_count == fewest])
        if ship is None:
            why = (f"no core count in the string and none in the data (shipping.toml): the fewest "
                   f"cores profiled, {pick.id}")
        elif ship.cores == fewest:
            why = (f"no core count in the string: the smallest {name} that ships, MC{fewest} "
                   f"({ship.source}: {ship.named}), profiled as {pick.id}")
        else:  # the data names only larger ones than a profile: the profile is the smallest known
            why = (f"no core count in the string: the fewest cores known to ship, MC{fewest}, "
                   f"profiled as {pick.id}")
        return pick, "family", why, pick.id, f"MC{fewest} assumed ({why})"
    # the nearest profiled core count, the smaller one on a tie: the scaled figures move least
    sib = min(configs, key=lambda p: (abs(p.core_count - ship.cores), p.core_count, strength(p)))  # type: ignore[operator]
    derived = scale_by_cores(sib, model, ship.cores)
    how = (f"no core count in the string: the smallest {name} that ships, MC{ship.cores} "
           f"({ship.source}: {ship.named}), scaled from {sib.id} ({sib.core_count} cores)")
    return (derived, "scaled", how, _settings_proxy(idx, derived, sib),
            f"{_config_name('mali', model, ship.cores)} assumed ({how})")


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
def _named_configuration(p: GpuProfile | None, key: Key | None) -> str:
    """What an answer says about the configuration when nothing had to be assumed."""
    if p is None or key is None or not key.model:
        return ""
    if key.family == "mali" and key.cores is not None:
        return f"MC{key.cores}: named in the string"
    if key.family == "powervr" and (row := shipping().powervr_model(key.model)) is not None:
        return (f"{row.clusters} cluster{'s' if row.clusters > 1 else ''}: the model number names "
                f"{'them' if row.clusters > 1 else 'it'} ({row.source})")
    if key.family in ("adreno", "powervr", "apple", "tegra", "xclipse"):
        return "the model names its configuration"
    return ""


def _code_name(idx: _Index, norm: str, device_model: str) -> tuple[GpuProfile, MatchKind, str] | None:
    """A name that names no model (a driver code name, a bare 'tegra'): the part a device model ties
    it to where a source says so, else the conservative default."""
    for pattern, c in code_names():
        if not pattern.search(norm):
            continue
        want = _words(device_model)
        for d in c.devices:
            if want and _names_one_device(_words(d.device_model), want) and d.profile in idx.by_id:
                return (idx.by_id[d.profile], "rule",
                        f"{c.name} on device model {device_model!r}: {d.profile} ({d.source})")
        return idx.default, "default", f"{c.name}: {c.reason} (conservative default)"
    return None


def _resolve(idx: _Index, text: str, norm: str, device_model: str) -> Match:
    key = parse_normalized(norm)

    def answer(p: GpuProfile | None, kind: MatchKind, via: str, un: Unsupported | None = None,
               settings: str | None = None, config: str | None = None) -> Match:
        if settings is None:
            settings = p.id if p is not None and p.supported else ""
        if config is None:
            config = ("none assumed: the conservative default" if kind == "default"
                      else _named_configuration(p, key) if p is not None and p.supported else "")
            if not config and p is not None and p.supported:  # a rule's or an id's profile
                config = f"the profile's own, {p.id}" + (f" ({p.core_count} cores)" if p.core_count else "")
        return Match(text, norm, p, kind, via, un, settings, config)

    def bare_mali(candidates: list[GpuProfile]) -> Match | None:
        """A Mali model without a core count: the device model, else the smallest that ships."""
        assert key is not None
        if pick := _by_device_model(candidates, device_model):
            return answer(pick, "exact", f"renderer string and device model {device_model!r}",
                          config=f"MC{pick.core_count}: the configuration of device model "
                          f"{device_model!r}" if pick.core_count else None)
        if got := _assume_bare(idx, key.model, "immortalis" in norm):
            p, kind, how, settings, config = got
            return answer(p, kind, how, settings=settings, config=config)
        return None

    if text in idx.by_id:  # a profile id names its profile, at every entry point alike
        p = idx.by_id[text]
        return answer(p, "exact", "profile id",
                      config=f"MC{p.core_count}: the profile's" if p.core_count else "the profile's")
    if not norm:
        return answer(idx.default, "default", "empty or unreadable renderer string")
    if code := _code_name(idx, norm, device_model):
        return answer(*code)
    same = _distinct(idx.by_string.get(norm, []))
    bare = key is not None and key.family == "mali" and bool(key.model) and key.cores is None
    if same and key is not None and key.cores is None:
        # no core count in the string (Mali drivers on Android report "Mali-T628"): every profiled
        # configuration of the model could be the phone, so the string names them all
        same = _distinct(same + [p for k, p in idx.keys
                                 if (k.family, k.model) == (key.family, key.model)])
    if same and bare and (m := bare_mali(same)):
        return m
    if len(same) == 1:
        return answer(same[0], "exact", "renderer string")
    if same:
        if pick := _by_device_model(same, device_model):
            return answer(pick, "exact", f"renderer string and device model {device_model!r}")
        return answer(_weakest(same), "family", config=f"the weakest configuration, {_weakest(same).id}",
                      via=f"no core count in the string: weakest of {len(same)} configurations: "
                      + ", ".join(sorted(p.id for p in same)))
    for r in rules():
        if r.profile is not None and r.profile not in idx.by_id:
            continue  # a subset of the profiles (tests)
        if r.pattern.search(norm):
            if r.unsupported is not None:
                return answer(None, "rule", f"rule {r.pattern.pattern!r}: {r.note}", r.unsupported)
            return answer(idx.by_id[r.profile], "rule",
                          f"rule {r.pattern.pattern!r}: {r.note}")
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
        if bare and (m := bare_mali(distinct)):
            return m
        if len(distinct) == 1:
            return answer(distinct[0], "exact", "model")
        if pick := _by_device_model(distinct, device_model):
            return answer(pick, "exact", f"model and device model {device_model!r}")
        return answer(_weakest(distinct), "family", config=f"the weakest configuration, "
                      f"{_weakest(distinct).id}",
                      via=f"weakest of {len(distinct)} configurations of this model: "
                      + ", ".join(sorted(p.id for p in distinct)))
    if fb := _family_fallback(idx, key):
        # the neighbour's configurations are not the only ones that ship: no core count in the
        # string, no more cores than its smallest
        if bare and (small := _assume_bare(idx, fb[2].model, False)):
            p, _, how, settings, config = small
            return answer(p, "family", f"{fb[1]}; {how}", settings=settings, config=config)
        return answer(fb[0], "family", fb[1],
                      config=f"none named: the nearest profiled model below, {fb[0].id}"
                      + (f" (MC{fb[0].core_count}, its weakest configuration)"
                         if key.family == "mali" and fb[0].core_count else ""))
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
