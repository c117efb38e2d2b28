"""The workload contract: the render passes of each quality tier of a game, as the renderer measures
them and the simulator costs them.

The renderer writes a workload through `write_workload` (validated before a byte is written) and
the simulator reads it through `load_workload`; neither imports the other. The arena's measured
export lives beside this module (`ARENA_WORKLOAD_FILE`); a studio's own file (an export, a fit) has
the same format.
"""

from __future__ import annotations

import tomllib
from pathlib import Path
from typing import Any, Literal

from pydantic import BaseModel, ConfigDict, Field, model_validator

DATA_DIR = Path(__file__).with_name("data")
ARENA_WORKLOAD_FILE = DATA_DIR / "arena_workload.toml"


class _Strict(BaseModel):
    # schemas built at the first validation, not at import: every `fidelity` subcommand of the
    # simulator imports this module, few of them read a workload (`fidelity devices`)
    model_config = ConfigDict(extra="forbid", frozen=True, defer_build=True)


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


class TierCost(_Strict):
    """One quality tier as the simulator costs it (the renderer's `renderer.tiers.Tier` is the knob
    table it was rendered from)."""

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
    cpu_scale: float = Field(
        1.0, gt=0.0, description="CPU-side frame time (game logic, animation, draw submission) "
        "relative to the profile's figure for the arena; a fitted game's own (`workload fit`)"
    )
    tiers: list[TierCost] = Field(min_length=1, description="ordered from lowest to highest quality")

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


def write_workload(w: Workload | dict[str, Any], path: Path, header: str = "") -> Workload:
    """Validate `w` against the schema, then write it in the format `load_workload` reads; nothing is
    written when it does not validate. `header` lines become TOML comments."""
    import tomli_w

    model = w if isinstance(w, Workload) else Workload.model_validate(w)
    # a document is written as given (once it validates), so an export lists only what it measured
    body = model.model_dump(mode="json", exclude_none=True) if isinstance(w, Workload) else w
    comments = "".join(f"# {line}\n" if line else "#\n" for line in header.splitlines())
    path.write_text(comments + tomli_w.dumps(body))
    return model
