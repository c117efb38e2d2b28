"""Measured frame rates, the input of `fidelity workload fit`.

A studio's file has one row per phone and setting played:

| column | |
| --- | --- |
| gpu | profile id or GL_RENDERER string (required) |
| device | the phone: one of the profile's devices sets the resolution (optional) |
| resolution | render resolution WxH (optional; default the profile's reference device) |
| tier | the base workload's tier that was played (optional; default `--tier`, else the top) |
| avg_fps | average FPS over the session (or the cold start when `minutes` is empty) |
| sustained_fps | FPS once thermally settled (the second half of `minutes`, else the settled state) |
| minutes | session length (optional) |
| fps_cap | the game's frame cap, if any |

The shared table of published results (`../shared/data/game_fps.csv`, a `game` column) is read too:
`game` selects its rows, a substring of `setting` filters them, the profile is `profile_id` or else
the GPU string, rows whose GPU has no profile are skipped (and listed), a session length is read
from the setting text where it states one ("10-minute", "30 min"), the tier from a preset label
that names one of the base's tiers ("NanoReview label [Ultra]"), else `--tier` (default the top),
and the resolution from the `resolution` column where it starts with WxH.

A row at its frame cap only says "at least the cap": within CENSOR_FPS of it, it is censored.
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
from simulator.fit.gpu import resolve_gpu

Kind = Literal["peak", "session", "sustained"]
CENSOR_FPS = 1.0  # the data README: "a result within about 1 FPS of its cap is censored"
SETTLED_MINUTES = 30.0  # a sustained figure without a session length: minutes 20-30 of a run
SETTLED_FROM_MINUTES = 20.0
_MINUTES_IN_TEXT = re.compile(r"(\d+(?:\.\d+)?)\s*-?\s*min(?:ute)?s?\b", re.IGNORECASE)
_LABEL_IN_TEXT = re.compile(r"\[([A-Za-z\- ]+)\]")  # the aggregator's preset label: "[Ultra]"
_SIZE_IN_TEXT = re.compile(r"^\s*(\d{3,4})\s*[xX]\s*(\d{3,4})\b")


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

    @property
    def gpus(self) -> list[str]:
        return sorted({m.profile.id for m in self.rows})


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
    raise UsageError(f"{where}: unknown tier {name!r} (the {base.name} ladder has "
                     f"{', '.join(names)})")


def _resolution(row: dict[str, str], profile: GpuProfile, default: tuple[int, int] | None,
                where: str, strict: bool) -> tuple[tuple[int, int], str]:
    text = (row.get("resolution") or "").strip()
    if text and strict:
        return parse_size(text, flag=f"{where}: resolution"), "given"
    if text and (m := _SIZE_IN_TEXT.match(text)):
        # the shared table's column is free text: "2400x1080 display (notebookcheck)"
        return (int(m.group(1)), int(m.group(2))), "given (table)"
    device = (row.get("device") or "").strip().lower()
    for d in profile.devices:
        if device and d.name.lower() == device:
            return d.resolution, "device"
    if default is not None:
        return default, "--resolution"
    return profile.device.resolution, f"reference device ({profile.device.name})"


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
    if "gpu" not in header:
        raise UsageError(f"--measurements {str(path)!r}: expected a CSV header with a 'gpu' column "
                         "(and tier, avg_fps, sustained_fps, minutes, fps_cap, device, resolution)")
    return header, rows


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
    for line, r in raw:
        where = f"{path.name} line {line}"
        gpu = (r.get("gpu") or "").strip()
        pid = (r.get("profile_id") or "").strip()
        key = pid if table and pid and pid != "none" else gpu
        if not key:
            raise UsageError(f"{where}: no gpu")
        found = resolve_gpu(key)
        if found.profile is None:
            if table:
                skipped.append(Skipped(line, gpu, found.how))
                continue
            raise UsageError(f"{where}: unknown GPU {gpu!r}: {found.how}; measure on a profiled GPU "
                             "or drop the row (see `fidelity devices`)")
        profile = found.profile
        if table:
            label = _LABEL_IN_TEXT.search(r.get("setting", ""))
            named = label.group(1) if label and label.group(1).lower() in \
                {t.name.lower() for t in base.tiers} else None
            ti = _tier(named, base, tier, where)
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
            raise UsageError(f"{where}: give avg_fps or sustained_fps")
        res, basis = _resolution(r, profile, resolution, where, strict=not table)
        for kind, fps in (("session" if minutes else "peak", avg), ("sustained", sus)):
            if fps is None:
                continue
            if cap is not None and fps > cap + CENSOR_FPS:
                raise UsageError(f"{where}: {fps:g} FPS is over the frame cap {cap:g}")
            rows.append(Measurement(
                line=line, gpu=gpu, profile=profile, profile_basis=found.basis,
                device=(r.get("device") or "").strip(),
                resolution=res, resolution_basis=basis, tier=ti, tier_name=base.tiers[ti].name,
                kind=kind,  # type: ignore[arg-type]
                fps=fps, cap=cap, minutes=minutes,
                censored=cap is not None and fps >= cap - CENSOR_FPS,
            ))
    return MeasurementSet(str(path), rows, skipped, game if table else None)
