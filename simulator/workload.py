"""The games the simulator costs: the arena the renderer measured, the reference benchmarks it is
calibrated on, a studio's own workload file, and what-if variants of them. The schema is the
contract in `contracts.workload`."""

from __future__ import annotations

import hashlib
import json
import tomllib
from functools import lru_cache
from pathlib import Path

from contracts.workload import ARENA_WORKLOAD_FILE, Workload, load_workload, write_workload

DATA_DIR = Path(__file__).with_name("data")
# What the simulator plays unless told otherwise (simulate, fleet, settings seed, the demo): the
# measured arena's tiers weighted as the talk's game (simulator/fit/anchor.py); `arena` is the
# renderer's measurement itself.
DEFAULT_GAME = "arena-anchored"


def game_workload_path(name: str = "arena") -> Path:
    """The file of a game the renderer measured (`fidelity workload export`)."""
    return ARENA_WORKLOAD_FILE.with_name(f"{name}_workload.toml")


@lru_cache(maxsize=8)
def game_workload(name: str = "arena") -> Workload:
    """A game's tier table: `arena` (measured by the renderer), a reference benchmark by its name, a
    game of the simulator's own (`arena-anchored`), or a workload file of the same format (a path
    ending in .toml: a studio's own export or fit)."""
    refs = reference_workloads()
    if name in refs:
        return refs[name]
    own = DATA_DIR / f"{name}_workload.toml"
    if own.is_file():
        return load_workload(own)
    if name.endswith(".toml"):
        path = Path(name)
        if not path.is_file():
            raise FileNotFoundError(f"workload file not found: {name}")
        return load_workload(path)
    return load_workload(game_workload_path(name))


@lru_cache(maxsize=1)
def reference_workloads() -> dict[str, Workload]:
    """Benchmark-like workloads used to calibrate against GFXBench, one per benchmark."""
    with (DATA_DIR / "reference_workloads.toml").open("rb") as fh:
        data = tomllib.load(fh)
    return {name: Workload.model_validate(body) for name, body in data.items()}


def content_hash(w: Workload) -> str:
    """12 hex digits of the SHA-256 of the workload's content (its validated fields as canonical
    JSON): the same game under two file names, or written twice to temporary files, has one hash."""
    doc = json.dumps(w.model_dump(mode="json"), sort_keys=True, separators=(",", ":"))
    return hashlib.sha256(doc.encode()).hexdigest()[:12]


def workload_label(w: Workload) -> str:
    """How a seed or a report names a workload: its name and content hash, never a path."""
    return f"{w.name} (sha256 {content_hash(w)})"


def with_pixel_work(w: Workload, factor: float) -> Workload:
    """The same tiers with `factor` x the fragments of every screen pass: a what-if for a game with
    more overdraw, VFX or heavier materials than the measured one, on the same tier structure."""
    if not factor > 0:
        raise ValueError(f"pixel-work factor must be positive, got {factor}")
    doc = w.model_dump()
    doc["name"] = f"{w.name}-x{factor:g}"
    doc["provenance"] = f"{w.provenance}; screen-pass coverage x{factor:g} (what-if)"
    for tier in doc["tiers"]:
        for p in tier["passes"]:
            if p["target"] == "screen":
                p["coverage"] *= factor
    return Workload.model_validate(doc)


def save_workload(w: Workload, path: Path) -> Path:
    """Write `w` in the format `load_workload` reads (what-if games, a studio's edited export)."""
    write_workload(w, path)
    return path
