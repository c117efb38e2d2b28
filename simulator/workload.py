"""Workload data: the render passes of each quality tier (and of each reference benchmark)."""

from __future__ import annotations

import tomllib
from functools import lru_cache
from pathlib import Path
from typing import Literal

from pydantic import BaseModel, ConfigDict, Field, model_validator

DATA_DIR = Path(__file__).with_name("data")


class _Strict(BaseModel):
    model_config = ConfigDict(extra="forbid", frozen=True)


class RenderPass(_Strict):
    """One pass. Fragment counts are `coverage` x target pixels (overdraw included)."""

    name: str
    target: Literal["screen", "fixed"] = "screen"
    fixed_pixels: int = Field(0, ge=0, description="pixels of a fixed-size target (shadow map)")
    coverage: float = Field(ge=0.0, description="fragments shaded per target pixel")
    alu_flops: float = Field(ge=0.0, description="FP32-equivalent FLOPs per fragment")
    fp16_fraction: float = Field(0.0, ge=0.0, le=1.0, description="share of ALU work in mediump")
    tex_fetches: float = Field(ge=0.0, description="texel fetches per fragment (filtered)")
    bytes: float = Field(ge=0.0, description="DRAM bytes per fragment (targets + texture misses)")
    vertices: int = Field(0, ge=0)
    vertex_flops: float = Field(0.0, ge=0.0, description="FLOPs per vertex")
    draw_calls: int = Field(0, ge=0)

    @model_validator(mode="after")
    def _fixed(self) -> RenderPass:
        if self.target == "fixed" and self.fixed_pixels <= 0:
            raise ValueError(f"pass {self.name}: a fixed target needs fixed_pixels")
        return self


class Tier(_Strict):
    name: str
    quality: float = Field(gt=0.0, le=1.0, description="perceived quality score, top tier = 1")
    render_scale: float = Field(gt=0.0, le=1.0, description="render resolution / native")
    knobs: dict[str, str | int | float | bool] = {}
    passes: list[RenderPass] = Field(min_length=1)


class Workload(_Strict):
    name: str
    description: str
    provenance: str
    resolution: tuple[int, int] | None = Field(
        None, description="fixed render resolution (benchmarks); None = the device's native"
    )
    tiers: list[Tier] = Field(min_length=1, description="ordered from lowest to highest quality")

    @model_validator(mode="after")
    def _ordered(self) -> Workload:
        q = [t.quality for t in self.tiers]
        if q != sorted(q) or len(set(q)) != len(q):
            raise ValueError("tiers must be ordered by strictly increasing quality")
        names = [t.name for t in self.tiers]
        if len(set(names)) != len(names):
            raise ValueError("tier names must be unique")
        return self

    def tier_index(self, name: str) -> int:
        for i, t in enumerate(self.tiers):
            if t.name == name:
                return i
        raise KeyError(name)


def load_workload(path: Path) -> Workload:
    with path.open("rb") as fh:
        return Workload.model_validate(tomllib.load(fh))


# The renderer measures the game's tiers and exports them here (`fidelity workload export`); the
# simulator reads the data file only and never imports the renderer's code (or moderngl).
RENDERER_DATA_DIR = Path(__file__).resolve().parent.parent / "renderer" / "data"


def game_workload_path(name: str = "arena") -> Path:
    return RENDERER_DATA_DIR / f"{name}_workload.toml"


@lru_cache(maxsize=8)
def game_workload(name: str = "arena") -> Workload:
    """A game's tier table: `arena` (measured by the renderer), a reference benchmark by its name, or
    a workload file of the same format (a path ending in .toml: a studio's own export)."""
    refs = reference_workloads()
    if name in refs:
        return refs[name]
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
    import tomli_w

    path.write_text(tomli_w.dumps(w.model_dump(mode="json", exclude_none=True)))
    return path
