"""Measured frame rates, the input of `fidelity workload fit`.

A studio's file has one row per phone and setting played:

| column | |
| --- | --- |
| gpu | profile id or GL_RENDERER string (optional where `device` or `soc` names a SoC whose GPU
  has a profile) |
| device | the phone, as studios write it: one of the profile's devices (sets the resolution and
  the SoC), a phone model the SoC table lists (`device_profiles.socs`: sets the SoC), a SoC name
  ("Snapdragon 8 Gen 2"), or a resolution ("2400x1080"); a name none of these know is an error
  where it would set the resolution, i.e. without `resolution` |
| soc | the SoC, where `device` does not say it (optional) |
| resolution | render resolution WxH (optional; default the profile's reference device) |
| tier | the base workload's tier that was played, or an alias as the table's presets read it
  (`max`, `highest`, `lowest`; optional; default `--tier`, else the top) |
| avg_fps | average FPS over the session (or the cold start when `minutes` is empty) |
| sustained_fps | FPS once thermally settled (the second half of `minutes`, else the settled state) |
| minutes | session length (optional) |
| fps_cap | the game's frame cap, if any; without one, a figure over the display's refresh (the
  device's, else the fastest of the profile's devices, + REFRESH_SLACK) is an error: under vsync
  a game cannot present faster, so it is a typo or a faster panel than the profile lists (then
  state the cap) |

The shared table of published results (`../shared/data/game_fps.csv`, a `game` column) is read too:
`game` selects its rows, a substring of `setting` filters them, the profile is `profile_id` or else
the GPU string, rows whose GPU has no profile are skipped (and listed), a session length is read
from the setting text where it states one ("10-minute", "30 min"), the tier from the graphics
preset the setting text names (`presets`: "Highest graphics settings", "Smooth graphics",
"NanoReview label [Ultra]"), else `--tier`, else the row is skipped and listed (never played at the
top tier by default), and the resolution from the `resolution` column where it starts with WxH. The
table's `device` column is free text (the phone a source tested, often not one of the profile's
devices): where it names none of them the row is rendered at the reference device's resolution and
the set lists it in its warnings. The refresh check does not apply to the table: its phones' panels
run at 90-144 Hz where the profiles' devices list 60, and its figures carry their sources.

A row whose phone or SoC is known is costed on its SoC (`gpu.at_soc`: the SoC's GPU clock and CPU
single-core score; a figure the table lacks is the profile's reference device's SoC's); a row
naming none keeps the profile's own figures, as the tier rule costs the fleet (each row's
`soc_level` says which). Columns the reader does not know are named in a
warning (they are ignored, so a typo of `sustained_fps` would otherwise vanish), and a file with
neither FPS column is refused naming the columns it has.

A row at its frame cap only says "at least the cap": within CENSOR_FPS of it, it is censored.

Enough to fit (`check_informative`): at least as many distinct file lines with a figure below the
cap as the model has factors (4), on at least 2 GPUs. Lines, not figures, because a line's average
and sustained figures are one session of one phone; below the cap, because a figure at it only
bounds the game; two GPUs, because one GPU cannot tell the game's cost from its profile's error
and leaves leave-one-GPU-out nothing to fit on.
"""

from __future__ import annotations

import csv
import math
import re
from dataclasses import dataclass, field
from pathlib import Path
from typing import Literal

from contracts.cli import UsageError, parse_size
from contracts.workload import Workload
from device_profiles.model import GpuProfile
from device_profiles.socs import SocLevel, find_soc, soc_of_device
from simulator.fit.gpu import at_soc, resolve_gpu
from simulator.fit.presets import preset_tier, tier_alias

Kind = Literal["peak", "session", "sustained"]
CENSOR_FPS = 1.0  # the data README: "a result within about 1 FPS of its cap is censored"
SETTLED_MINUTES = 30.0  # a sustained figure without a session length: minutes 20-30 of a run
SETTLED_FROM_MINUTES = 20.0
REFRESH_SLACK = 0.05  # FPS counters over short windows overshoot the refresh by a few %
MIN_GPUS = 2
_MINUTES_IN_TEXT = re.compile(r"(\d+(?:\.\d+)?)\s*-?\s*min(?:ute)?s?\b", re.IGNORECASE)
_SIZE_IN_TEXT = re.compile(r"^\s*(\d{3,4})\s*[xX]\s*(\d{3,4})\b")
_SIZE_ONLY = re.compile(r"^\s*(\d{3,4})\s*[xX]\s*(\d{3,4})\s*$")
FILE_COLUMNS = ("gpu", "device", "soc", "resolution", "tier", "avg_fps", "sustained_fps", "minutes",
                "fps_cap", "note", "notes", "source", "source_url")
TABLE_COLUMNS = ("game", "setting", "device", "soc", "gpu", "profile_id", "resolution", "avg_fps",
                 "sustained_fps", "fps_cap", "source_url", "note")
FPS_COLUMNS = ("avg_fps", "sustained_fps")


@dataclass(frozen=True)
class Measurement:
    line: int  # line of the file (header = 1)
    gpu: str  # as written
    profile: GpuProfile
    profile_basis: str  # `gpu.profile_basis`: benchmarks, anchored, specs or scaled
    device: str
    resolution: tuple[int, int]
    resolution_basis: str  # "given", "device", "reference device", "--resolution"
    tier: int
    tier_name: str
    kind: Kind
    fps: float
    cap: float | None
    minutes: float | None
    censored: bool
    soc: SocLevel | None = None  # the SoC it was costed on (None: the profile's default)

    def window_s(self) -> tuple[float, float] | None:
        """The stretch of a simulated session this figure is compared with (None: cold start)."""
        if self.kind == "peak":
            return None
        if self.kind == "session":
            assert self.minutes is not None
            return 0.0, self.minutes * 60.0
        if self.minutes is not None:
            return self.minutes * 30.0, self.minutes * 60.0
        return SETTLED_FROM_MINUTES * 60.0, SETTLED_MINUTES * 60.0


@dataclass(frozen=True)
class Skipped:
    line: int
    gpu: str
    reason: str


@dataclass(frozen=True)
class MeasurementSet:
    source: str
    rows: list[Measurement]
    skipped: list[Skipped] = field(default_factory=list)
    game: str | None = None
    warnings: list[str] = field(default_factory=list)

    @property
    def gpus(self) -> list[str]:
        return sorted({m.profile.id for m in self.rows})

    @property
    def lines_of_rows(self) -> set[int]:
        return {m.line for m in self.rows}


def _number(text: str | None, what: str, where: str, positive: bool = True) -> float | None:
    if text is None or not text.strip():
        return None
    try:
        v = float(text)
    except ValueError:
        raise UsageError(f"{where}: {what} {text.strip()!r} is not a number") from None
    if not math.isfinite(v) or (positive and v <= 0):
        raise UsageError(f"{where}: {what} {text.strip()!r} must be a positive number")
    return v


def _tier(text: str | None, base: Workload, default: str | None, where: str) -> int:
    name = (text or "").strip() or default
    if name is None:
        return len(base.tiers) - 1
    names = [t.name for t in base.tiers]
    for i, n in enumerate(names):
        if n.lower() == name.lower():
            return i
    alias = tier_alias(name, base)
    if alias is not None:
        return alias
    raise UsageError(f"{where}: unknown tier {name!r} (the {base.name} ladder has "
                     f"{', '.join(names)}, or an alias such as max, highest, lowest)")


def _resolution(row: dict[str, str], profile: GpuProfile, default: tuple[int, int] | None,
                where: str, strict: bool) -> tuple[tuple[int, int], str]:
    text = (row.get("resolution") or "").strip()
    if text and strict:
        return parse_size(text, flag=f"{where}: resolution"), "given"
    if text and (m := _SIZE_IN_TEXT.match(text)):
        # the shared table's column is free text: "2400x1080 display (notebookcheck)"
        return (int(m.group(1)), int(m.group(2))), "given (table)"
    device = (row.get("device") or "").strip()
    if (m := _SIZE_ONLY.match(device)):
        return (int(m.group(1)), int(m.group(2))), "given (device)"
    for d in profile.devices:
        if device and d.name.lower() == device.lower():
            return d.resolution, "device"
    if device and strict and soc_of_device(device) is None:
        # a studio's own file: the device was named to set the resolution, so an unknown one is a
        # typo, and falling back to another phone's resolution would cost the game on the wrong
        # number of pixels
        names = "; ".join(d.name for d in profile.devices)
        raise UsageError(f"{where}: device {device!r} is not one of the {profile.id} profile's "
                         f"devices ({names}) nor a phone or SoC of the SoC table: name one, or "
                         "give the resolution instead")
    if default is not None:
        return default, "--resolution"
    return profile.device.resolution, f"reference device ({profile.device.name})"


def _refresh_limit(profile: GpuProfile, device: str) -> tuple[float, str]:
    for d in profile.devices:
        if device and d.name.lower() == device.lower():
            return d.refresh_hz * (1.0 + REFRESH_SLACK), f"the {d.name}'s {d.refresh_hz} Hz display"
    hz = max(d.refresh_hz for d in profile.devices)
    return hz * (1.0 + REFRESH_SLACK), f"the {hz} Hz display of the {profile.id} profile's devices"


def _rows(path: Path) -> tuple[list[str], list[tuple[int, dict[str, str]]]]:
    try:
        with path.open(newline="", encoding="utf-8") as fh:
            reader = csv.DictReader(fh)
            header = list(reader.fieldnames or [])
            rows = [(reader.line_num, r) for r in reader]
    except FileNotFoundError:
        raise UsageError(f"--measurements {str(path)!r}: no such file") from None
    except (OSError, UnicodeDecodeError, csv.Error) as exc:
        raise UsageError(f"--measurements {str(path)!r}: not a readable CSV file ({exc})") from None
    if not {"gpu", "device", "soc"} & set(header):
        raise UsageError(f"--measurements {str(path)!r}: expected a CSV header with a 'gpu' column "
                         "(or a 'device' naming the phone or SoC; and tier, avg_fps, sustained_fps, "
                         f"minutes, fps_cap, resolution); it has {', '.join(map(repr, header))}")
    if not set(FPS_COLUMNS) & set(header):
        raise UsageError(f"--measurements {str(path)!r}: no FPS column: give avg_fps or "
                         f"sustained_fps (the file's columns: {', '.join(map(repr, header))})")
    return header, rows


def _device_soc(row: dict[str, str], table: bool) -> str | None:
    """The SoC a row names: its `soc` column, else its `device` (a SoC name, a phone of the SoC
    table or of a profile)."""
    for col in ("soc", "device"):
        text = (row.get(col) or "").strip()
        if not text:
            continue
        s = find_soc(text) if col == "soc" else soc_of_device(text)
        if s is not None:
            return s.soc
        if col == "soc" and table:
            return None  # the table's own SoC names: one the SoC table lacks means no SoC level
    return None


def read_measurements(
    path: Path,
    base: Workload,
    *,
    game: str | None = None,
    setting: str | None = None,
    tier: str | None = None,
    resolution: tuple[int, int] | None = None,
    session_minutes: float | None = None,
) -> MeasurementSet:
    header, raw = _rows(path)
    table = "game" in header
    known = TABLE_COLUMNS if table else FILE_COLUMNS
    unknown = [c for c in header if c not in known]
    if tier is not None:
        _tier(tier, base, None, "--tier")
    if table:
        games = sorted({r.get("game", "") for _, r in raw})
        if game is None:
            if len(games) != 1:
                raise UsageError(f"{path.name} holds {len(games)} games: choose one with --game "
                                 f"(e.g. {games[0]!r})")
            game = games[0]
        picked = [(n, r) for n, r in raw if r.get("game", "").lower() == game.lower()]
        if not picked:
            close = [g for g in games if game.lower() in g.lower()][:3]
            hint = f"; did you mean {', '.join(repr(c) for c in close)}?" if close else ""
            raise UsageError(f"--game {game!r}: no rows in {path.name}{hint}")
        if setting is not None:
            picked = [(n, r) for n, r in picked if setting.lower() in r.get("setting", "").lower()]
            if not picked:
                raise UsageError(f"--setting {setting!r}: no {game} rows have that setting")
        raw = picked
    elif game is not None or setting is not None:
        raise UsageError("--game and --setting select rows of the shared game table "
                         f"(a 'game' column), which {path.name} is not")

    rows: list[Measurement] = []
    skipped: list[Skipped] = []
    warnings: list[str] = []
    if unknown:
        warnings.append(f"{path.name}: column(s) {', '.join(map(repr, unknown))} not read (known: "
                        f"{', '.join(known)})")
    unlisted: list[int] = []  # table rows whose phone is none of the profile's devices
    no_soc_figure: set[str] = set()
    for line, r in raw:
        where = f"{path.name} line {line}"
        gpu = (r.get("gpu") or "").strip()
        pid = (r.get("profile_id") or "").strip()
        key = pid if table and pid and pid != "none" else gpu
        soc_name = _device_soc(r, table)
        soc_row = find_soc(soc_name) if soc_name else None
        if not key and soc_row is not None and soc_row.profile_id:
            key = gpu = soc_row.profile_id  # the SoC names its GPU
        if not key:
            raise UsageError(f"{where}: no gpu (and no device or soc that names a profiled GPU)")
        found = resolve_gpu(key)
        if found.profile is None:
            if table:
                skipped.append(Skipped(line, gpu, found.how))
                continue
            raise UsageError(f"{where}: unknown GPU {gpu!r}: {found.how}; measure on a profiled GPU "
                             "or drop the row (see `fidelity devices`)")
        profile = found.profile
        if soc_row is not None:
            ships = soc_row.profile_id or resolve_gpu(soc_row.gpu).profile
            ships_id = ships if isinstance(ships, str) else (ships.id if ships else None)
            if ships_id != profile.id:
                if not table:
                    raise UsageError(f"{where}: the {soc_row.soc} ships the {soc_row.gpu or '?'} "
                                     f"({ships_id or 'no profile'}), not {profile.id} ({gpu!r})")
                soc_name = None  # the table's phone and GPU disagree: cost the GPU's profile
        profile, level = at_soc(profile, soc_name)
        if level is not None and level.notes:
            no_soc_figure.add(f"{level.soc}: " + "; ".join(level.notes))
        if table:
            named, why = preset_tier(r.get("setting", ""), base)
            if named is None and tier is None:
                skipped.append(Skipped(line, gpu, f"{why}: give --tier to say what was played"))
                continue
            ti = named if named is not None else _tier(None, base, tier, where)
        else:
            ti = _tier(r.get("tier"), base, tier, where)
        avg = _number(r.get("avg_fps"), "avg_fps", where)
        sus = _number(r.get("sustained_fps"), "sustained_fps", where)
        cap_text = r.get("fps_cap")
        if table and cap_text and not re.fullmatch(r"\s*\d+(\.\d+)?\s*", cap_text):
            cap = None  # "mixed 30/60": no single cap
        else:
            cap = _number(cap_text, "fps_cap", where)
        if table:
            m = _MINUTES_IN_TEXT.search(r.get("setting", ""))
            minutes = float(m.group(1)) if m else None
        else:
            minutes = _number(r.get("minutes"), "minutes", where)
        if minutes is None:
            minutes = session_minutes
        if avg is None and sus is None:
            if table:
                skipped.append(Skipped(line, gpu, "no average or sustained FPS"))
                continue
            raise UsageError(f"{where}: no figure: give avg_fps or sustained_fps")
        res, basis = _resolution(r, profile, resolution, where, strict=not table)
        if basis.startswith("reference device") and (r.get("device") or "").strip():
            unlisted.append(line)
        for kind, fps in (("session" if minutes else "peak", avg), ("sustained", sus)):
            if fps is None:
                continue
            if cap is not None and fps > cap + CENSOR_FPS:
                raise UsageError(f"{where}: {fps:g} FPS is over the frame cap {cap:g}")
            if cap is None and not table:
                limit, panel = _refresh_limit(profile, (r.get("device") or "").strip())
                if fps > limit:
                    raise UsageError(f"{where}: {fps:g} FPS with no fps_cap is over {panel}: "
                                     "check the figure, or state the game's fps_cap (a faster "
                                     "panel than the profile lists)")
            rows.append(Measurement(
                line=line, gpu=gpu, profile=profile, profile_basis=found.basis,
                device=(r.get("device") or "").strip(),
                resolution=res, resolution_basis=basis, tier=ti, tier_name=base.tiers[ti].name,
                kind=kind,  # type: ignore[arg-type]
                fps=fps, cap=cap, minutes=minutes,
                censored=cap is not None and fps >= cap - CENSOR_FPS, soc=level,
            ))
    if unlisted:
        warnings.append(f"{len(unlisted)} row(s) name a phone that is not one of their profile's "
                        "devices, so they are costed at the profile's reference device's "
                        "resolution (each row's resolution_basis): lines "
                        + ", ".join(str(n) for n in unlisted))
    for note in sorted(no_soc_figure):
        warnings.append(f"the SoC table lacks a figure, so the profile's default stays: {note}")
    return MeasurementSet(str(path), rows, skipped, game if table else None, warnings)


def check_informative(ms: MeasurementSet, parameters: int) -> None:
    """One line and exit 2 unless the set can fit `parameters` factors (module docstring): that
    many distinct file lines with a figure below the cap, on at least MIN_GPUS GPUs."""
    lines = {(m.line, m.profile.id) for m in ms.rows if not m.censored}
    gpus = {g for _, g in lines}
    if len(lines) >= parameters and len(gpus) >= MIN_GPUS:
        return
    capped = len({m.line for m in ms.rows if m.censored} - {n for n, _ in lines})
    detail = [f"{len(ms.rows)} figure(s) on {len(ms.lines_of_rows)} line(s)"]
    if capped:
        detail.append(f"{capped} line(s) only at the cap (a bound)")
    if ms.skipped:
        detail.append(f"{len(ms.skipped)} row(s) skipped: no profile, no FPS or no preset")
    raise UsageError(f"{len(lines)} line(s) with a figure below the cap on {len(gpus)} GPU(s): "
                     f"the fit needs at least {parameters} (its free factors) on at least "
                     f"{MIN_GPUS} GPUs ({'; '.join(detail)})")
