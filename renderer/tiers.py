"""Quality tiers: the knob table (`tiers.toml`, validated here) and each tier's shader `#define`s."""

from __future__ import annotations

import tomllib
from functools import lru_cache
from pathlib import Path
from typing import Literal

from pydantic import BaseModel, ConfigDict, Field, field_validator

TIERS_FILE = Path(__file__).with_name("tiers.toml")

# gamma.glsl's GAMMA_MODE: "gamma-2.0" encodes with sqrt (the exact inverse of its c*c decode),
# "gamma-2.0-pow" with the talk's literal pow(c, 1/2.2); "srgb-shader" is the exact sRGB curves in the
# shader (the reference where a device has no sRGB formats), "srgb" the hardware's
GammaMode = Literal["gamma", "gamma-2.0", "gamma-2.0-pow", "srgb", "srgb-shader"]
GAMMA_DEFINE: dict[str, int] = {"gamma": 0, "gamma-2.0": 1, "gamma-2.0-pow": 2, "srgb": 3, "srgb-shader": 4}
TILE_SIZE = 64
ENV_MAX_LOD = 6.0


class Tier(BaseModel):
    model_config = ConfigDict(extra="forbid", frozen=True)

    name: str
    render_scale: float = Field(gt=0.0, le=1.0)
    shadow_map: int = Field(ge=0, le=4096)
    shadow_pcf: bool
    point_lights: int = Field(ge=0, le=4)
    specular: bool
    fresnel: bool = False
    rim: bool
    env_reflection: bool
    gamma: GammaMode
    skinning: Literal["rigid", "dq", "matrix", "cpu"] = "rigid"
    anim_sample_rate: Literal[15, 30, 60] = 30
    skin_influences: Literal[1, 2, 4] = 4
    vfx_motion_vectors: bool = False
    vfx_mv_symmetric: bool = False
    vfx_sheet: int = Field(128, ge=8, le=2048, description="texels per flipbook frame (sheet = 4x4 frames)")
    msaa: Literal[1, 4] = Field(1, description="samples per pixel, resolved at the end of the frame")

    @field_validator("shadow_map", "vfx_sheet")
    @classmethod
    def _power_of_two(cls, v: int, info: object) -> int:
        if v and v & (v - 1):
            raise ValueError(f"must be 0 or a power of two, got {v}")
        return v

    @property
    def dynamic_shadows(self) -> bool:
        return self.shadow_map > 0

    def defines(self, shading_ggx: bool = False) -> dict[str, int | float]:
        """The `#define`s of this tier's shader variant (GGX only for the reference mode)."""
        return {
            "SHADOW_DYNAMIC": int(self.dynamic_shadows),
            "SHADOW_PCF": int(self.shadow_pcf and self.dynamic_shadows),
            "POINT_LIGHTS": self.point_lights,
            "SPECULAR": int(self.specular or shading_ggx),
            "FRESNEL": int(self.fresnel),
            "RIM": int(self.rim),
            "ENV_REFLECTION": int(self.env_reflection),
            "GAMMA_MODE": GAMMA_DEFINE[self.gamma],
            "SHADING_GGX": int(shading_ggx),
            "TILE_SIZE": TILE_SIZE,
            "ENV_MAX_LOD": ENV_MAX_LOD,
        }

    def vfx_defines(self) -> dict[str, int]:
        """flipbook.glsl tests these with #if defined(...): present means on."""
        d: dict[str, int] = {}
        if self.vfx_motion_vectors:
            d["VFX_MOTION_VECTORS"] = 1
            if self.vfx_mv_symmetric:
                d["VFX_MV_SYMMETRIC"] = 1
        return d

    def knobs(self) -> dict[str, str | int | float | bool]:
        return self.model_dump(exclude={"name"})


class TierTable(BaseModel):
    model_config = ConfigDict(extra="forbid", frozen=True)

    tiers: list[Tier] = Field(min_length=4)

    @field_validator("tiers")
    @classmethod
    def _unique(cls, tiers: list[Tier]) -> list[Tier]:
        names = [t.name for t in tiers]
        if len(set(names)) != len(names):
            raise ValueError("tier names must be unique")
        return tiers


class UnknownTier(KeyError):
    def __str__(self) -> str:
        return str(self.args[0])


@lru_cache(maxsize=4)
def load_tiers(path: Path = TIERS_FILE) -> TierTable:
    with path.open("rb") as fh:
        return TierTable.model_validate(tomllib.load(fh))


def tier_names() -> list[str]:
    return [t.name for t in load_tiers().tiers]


def get_tier(name: str) -> Tier:
    for t in load_tiers().tiers:
        if t.name == name:
            return t
    raise UnknownTier(f"unknown tier {name!r}; choose one of: {', '.join(tier_names())}")
