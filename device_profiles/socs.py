"""Systems-on-chip: which SoC a phone or a SoC name is, and what the SoC changes about its GPU.

Data (`soc_data/`, copied from the shared data with every row's sources): `soc_table.csv` (one row per
SoC: CPU configuration, Geekbench 5 single-core score, GPU and its max clock, example devices,
`source_urls`; the copy adds `profile_id`, the GPU profile the SoC ships, and `profile_basis`, why)
and `gpu_clock_variants.csv` (one GPU at different clocks in different SoCs). An empty cell was not
found in any source; nothing is interpolated.

The SoC level of a profile (`soc_level`):

- **GPU clock.** ALU and texture rates, and every DVFS step, scale with the SoC's GPU max clock over
  that of the profile's reference device's SoC in the same table (else the profile's own clock):
  the roofline's clocked limits; DRAM bandwidth does not scale. A clock given as a
  range or as two sources' different figures is no figure: the profile's stays.
- **CPU.** The CPU side of a frame (fixed work and draw submission) scales with the reference SoC's
  Geekbench 5 single-core score over the SoC's: a game's frame loop is mostly one thread (its main
  or render thread), whose speed the single-core score measures. This is an assumption, not a
  measurement of any game: it ignores multi-threaded engines, memory latency and the OS's thread
  placement. The reference SoC is REFERENCE_SOC, the studio's reference phone's (the Galaxy S7's
  Snapdragon 820, whose GPU is `simulator.run.REFERENCE_GPU`): the profiles' family-default CPU
  figures (4 ms of game work, 4-6 us a draw) are read as that SoC's. Geekbench 5 and 6 scores are
  never mixed: a SoC with only a GB6 score has no CPU figure.

Where the table has no figure for a SoC, the profile's reference device's SoC's stays (else the
profile's own default), and `SocLevel.notes` says so. The tier rule costs the fleet on the profiles
as they are (their family-default CPU); `costed(profile)` is a profile at its reference device's
SoC, and the fit lists every profile at each of its SoCs beside the fleet.
"""

from __future__ import annotations

import csv
import re
from dataclasses import dataclass
from functools import cache
from pathlib import Path

from pydantic import BaseModel, ConfigDict, Field, field_validator

from device_profiles.model import GpuProfile

DATA = Path(__file__).with_name("soc_data")
SOC_FILE = DATA / "soc_table.csv"
VARIANTS_FILE = DATA / "gpu_clock_variants.csv"
REFERENCE_SOC = "Snapdragon 820"
_VENDORS = ("qualcomm", "mediatek", "samsung", "hisilicon", "huawei", "google", "unisoc", "apple")


class Soc(BaseModel):
    """One row of `soc_table.csv`; numbers are None where the sources gave none."""

    model_config = ConfigDict(extra="forbid", frozen=True)
    soc: str = Field(min_length=1)
    vendor: str
    year: int | None
    process_nm: float | None
    cpu_config: str
    cpu_max_ghz: float | None
    gpu: str
    gpu_max_mhz: float | None  # None also where the cell is a range or two figures
    gpu_max_mhz_text: str
    geekbench5_single: float | None
    geekbench5_multi: float | None
    geekbench6_single: float | None
    geekbench6_multi: float | None
    example_devices: list[str]
    source_urls: list[str] = Field(min_length=1)
    note: str
    profile_id: str | None
    profile_basis: str

    @field_validator("source_urls")
    @classmethod
    def _sourced(cls, v: list[str]) -> list[str]:
        for u in v:
            if not (u.startswith("http") or u.startswith("github:")):
                raise ValueError(f"source {u!r} is neither a URL nor a github: reference")
        return v


class ClockVariant(BaseModel):
    """One row of `gpu_clock_variants.csv`."""

    model_config = ConfigDict(extra="forbid", frozen=True)
    gpu_model: str
    soc: str
    gpu_max_mhz: float | None
    gpu_max_mhz_text: str
    source_urls: list[str] = Field(min_length=1)
    note: str


def _num(text: str) -> float | None:
    t = (text or "").strip()
    return float(t) if re.fullmatch(r"\d+(\.\d+)?", t) else None


def _split(text: str, sep: str) -> list[str]:
    return [s.strip() for s in (text or "").split(sep) if s.strip()]


@cache
def socs() -> tuple[Soc, ...]:
    with SOC_FILE.open(newline="", encoding="utf-8") as fh:
        rows = list(csv.DictReader(fh))
    out = []
    for r in rows:
        out.append(Soc(
            soc=r["soc"], vendor=r["vendor"], year=int(r["year"]) if r["year"].strip() else None,
            process_nm=_num(r["process_nm"]), cpu_config=r["cpu_config"],
            cpu_max_ghz=_num(r["cpu_max_ghz"]), gpu=r["gpu"], gpu_max_mhz=_num(r["gpu_max_mhz"]),
            gpu_max_mhz_text=r["gpu_max_mhz"],
            geekbench5_single=_num(r["geekbench5_single"]),
            geekbench5_multi=_num(r["geekbench5_multi"]),
            geekbench6_single=_num(r["geekbench6_single"]),
            geekbench6_multi=_num(r["geekbench6_multi"]),
            example_devices=_split(r["example_devices"], ";"),
            source_urls=_split(r["source_urls"], "|"), note=r["note"],
            profile_id=r["profile_id"] or None, profile_basis=r["profile_basis"]))
    names = [normalise(s.soc) for s in out]
    if len(set(names)) != len(names):
        raise ValueError(f"{SOC_FILE.name}: two SoCs with one name")
    return tuple(out)


@cache
def clock_variants() -> tuple[ClockVariant, ...]:
    with VARIANTS_FILE.open(newline="", encoding="utf-8") as fh:
        return tuple(ClockVariant(gpu_model=r["gpu_model"], soc=r["soc"],
                                  gpu_max_mhz=_num(r["gpu_max_mhz"]),
                                  gpu_max_mhz_text=r["gpu_max_mhz"],
                                  source_urls=_split(r["source_urls"], "|"), note=r["note"])
                     for r in csv.DictReader(fh))


def normalise(name: str) -> str:
    """Lower case, vendor words, 'Bionic'/'Fusion', model codes in brackets and punctuation other
    than '+' dropped: 'Qualcomm Snapdragon 865 (SM8250)' -> 'snapdragon 865'."""
    t = re.sub(r"\([^)]*\)", " ", name.lower())
    t = re.sub(r"[^a-z0-9+ ]", " ", t)
    words = [w for w in t.split() if w not in _VENDORS and w not in ("bionic", "fusion")]
    return " ".join(words)


@cache
def _by_name() -> dict[str, Soc]:
    return {normalise(s.soc): s for s in socs()}


@cache
def _by_device() -> dict[str, Soc]:
    """Phone model (normalised) -> SoC: the table's example devices and the profiles' devices."""
    from device_profiles.store import load_profiles

    out: dict[str, Soc] = {}
    for p in load_profiles():
        for d in p.devices:
            s = find_soc(d.soc)
            if s is not None:
                out.setdefault(_device_key(d.name), s)
    for s in socs():
        for d in s.example_devices:
            out.setdefault(_device_key(d), s)
    return out


def _device_key(name: str) -> str:
    return " ".join(re.sub(r"[^a-z0-9+ ]", " ", name.lower()).split())


def find_soc(name: str) -> Soc | None:
    """The SoC a name means ('Snapdragon 8 Gen 2', 'Qualcomm Snapdragon 865 (SM8250)'), or None."""
    n = normalise(name)
    return _by_name().get(n) if n else None


def soc_of_device(text: str) -> Soc | None:
    """The SoC of a phone model or SoC name: the SoC's own name, a phone the table or a profile
    lists, or a SoC named in brackets ('Samsung Galaxy S7 (Snapdragon 820)')."""
    if not text.strip():
        return None
    s = find_soc(text)
    if s is not None:
        return s
    s = _by_device().get(_device_key(text))
    if s is not None:
        return s
    for inner in re.findall(r"\(([^)]*)\)", text):
        s = find_soc(inner)
        if s is not None:
            return s
    return None


def socs_of(profile_id: str) -> list[Soc]:
    """The SoCs a GPU profile ships in (the table's `profile_id`)."""
    return [s for s in socs() if s.profile_id == profile_id]


def gpu_clock_mhz(soc: Soc) -> tuple[float | None, str]:
    """The SoC's GPU max clock and where it comes from: the SoC table, else the clock-variants table."""
    if soc.gpu_max_mhz is not None:
        return soc.gpu_max_mhz, f"{SOC_FILE.name} ({soc.source_urls[0]})"
    for v in clock_variants():
        if normalise(v.soc) == normalise(soc.soc) and v.gpu_max_mhz is not None:
            return v.gpu_max_mhz, f"{VARIANTS_FILE.name} ({v.source_urls[0]})"
    text = soc.gpu_max_mhz_text.strip()
    return None, (f"no single GPU clock ({text!r})" if text else "no GPU clock in the tables")


def reference_soc() -> Soc:
    s = find_soc(REFERENCE_SOC)
    assert s is not None and s.geekbench5_single is not None
    return s


@dataclass(frozen=True)
class SocLevel:
    soc: str
    gpu_clock_ratio: float  # the SoC's GPU max clock / the profile's (1: no figure)
    cpu_time_ratio: float  # CPU time of a frame / the profile default's (1: no figure)
    notes: tuple[str, ...]  # what the table lacked, so the profile's default stayed

    @property
    def complete(self) -> bool:
        return not self.notes

    def as_dict(self) -> dict[str, object]:
        return {"soc": self.soc, "gpu_clock_ratio": round(self.gpu_clock_ratio, 4),
                "cpu_time_ratio": round(self.cpu_time_ratio, 4), "defaults_kept": list(self.notes)}


def reference_device_soc(profile: GpuProfile) -> Soc | None:
    """The SoC of the profile's reference device (the one the simulator models), where the SoC
    table knows it and it ships this GPU."""
    s = find_soc(profile.device.soc) or soc_of_device(profile.device.name)
    if s is None or (s.profile_id is not None and s.profile_id != profile.id):
        return None
    return s


def soc_level(profile: GpuProfile, soc: Soc | None) -> SocLevel | None:
    """What the SoC (None: the profile's reference device's) changes. A figure the table lacks
    for the SoC is the reference device's SoC's where it has one (the profile's default: its
    clock is that device's), else the profile's own default; `notes` says which."""
    home = reference_device_soc(profile)
    soc = soc or home
    if soc is None:
        return None
    notes = []
    mhz, why = gpu_clock_mhz(soc)
    # relative to the reference device's SoC's clock in the same table where it has one: the
    # profile's rates (and their calibration) are its reference device's, whatever clock figure
    # the profile cites (the A15's 1338 MHz against the table's 1200)
    home_mhz = gpu_clock_mhz(home)[0] if home is not None else None
    if mhz is None:
        clock = 1.0
        notes.append(f"GPU clock: {why}, the {profile.id} profile's {profile.max_clock_mhz.value:g} "
                     "MHz kept")
    else:
        clock = mhz / (home_mhz or profile.max_clock_mhz.value)
    ref = reference_soc()
    score = soc.geekbench5_single
    if score is None and home is not None and home.geekbench5_single is not None:
        score = home.geekbench5_single
        notes.append(f"CPU: no Geekbench 5 single-core score, the profile's reference device's "
                     f"SoC's ({home.soc}, {score:g}) taken")
    elif score is None:
        notes.append("CPU: no Geekbench 5 single-core score, the profile's default CPU kept")
    cpu = 1.0 if score is None else float(ref.geekbench5_single) / score  # type: ignore[arg-type]
    return SocLevel(soc.soc, clock, cpu, tuple(notes))


def costed(profile: GpuProfile, soc: Soc | None = None) -> tuple[GpuProfile, SocLevel | None]:
    """The profile at a SoC (None: its reference device's), and the level applied (None: the SoC
    table knows neither, the profile as it is)."""
    level = soc_level(profile, soc)
    return (profile, None) if level is None else (with_soc(profile, level), level)


def with_soc(profile: GpuProfile, level: SocLevel) -> GpuProfile:
    """The profile as it ships in the SoC: clocked rates and DVFS steps x the clock ratio, CPU
    figures x the CPU time ratio. The id stays the GPU's (one GPU, several SoCs)."""
    c, k = level.gpu_clock_ratio, level.cpu_time_ratio
    if c == 1.0 and k == 1.0:
        return profile
    basis = f"x{c:.3f} for the {level.soc}'s GPU clock ({SOC_FILE.name})"

    def scaled(fig, factor: float):  # type: ignore[no-untyped-def]
        if factor == 1.0:
            return fig
        return fig.model_copy(update={"value": fig.value * factor,
                                      "note": (fig.note + "; " if fig.note else "") + basis})

    steps = sorted({max(1, round(s * c)) for s in profile.dvfs_mhz})
    top = profile.max_clock_mhz.value * c
    steps[-1] = round(top) if abs(steps[-1] - top) > 1.0 else steps[-1]
    cpu = profile.cpu.model_copy(update={
        "frame_fixed_ms": profile.cpu.frame_fixed_ms * k,
        "draw_call_us": profile.cpu.draw_call_us.model_copy(
            update={"value": profile.cpu.draw_call_us.value * k})})
    return profile.model_copy(update={
        "fp32_gflops": scaled(profile.fp32_gflops, c),
        "texel_rate_gtexels": scaled(profile.texel_rate_gtexels, c),
        "max_clock_mhz": profile.max_clock_mhz.model_copy(update={"value": float(steps[-1])}),
        "dvfs_mhz": steps, "cpu": cpu})
