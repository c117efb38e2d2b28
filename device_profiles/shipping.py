"""Shipping configurations (`shipping.toml`): the core counts each Mali and PowerVR model shipped in,
with where the shared data or a profile names each, and the names that name no model (driver code
names, a bare "tegra") with the parts a source ties them to. The resolver reads it to decide which
configuration a string without a core count denotes: the smallest that ships."""

from __future__ import annotations

import re
import tomllib
from functools import lru_cache
from pathlib import Path

from pydantic import BaseModel, ConfigDict, Field, field_validator, model_validator

from device_profiles import profile_cache

SHIPPING_FILE = Path(__file__).with_name("shipping.toml")
# "<file>.csv line <n>" of ../shared/data, a renderer-name list line, or "profile <id>"
_SOURCE = re.compile(r"^(?:(?:soc_table|gpu_figures|gpu_figures_fleet|gpu_clock_variants)\.csv line "
                     r"\d+|profile [a-z0-9][a-z0-9\-]*)$")


class _Strict(BaseModel):
    # schemas built at the first validation, not at import: a load from the cache of validated data
    # (device_profiles.profile_cache) validates nothing and builds none
    model_config = ConfigDict(extra="forbid", frozen=True, defer_build=True)


class Configuration(_Strict):
    """One core count a model shipped in, and the line that names it."""

    cores: int = Field(ge=1)
    source: str = Field(description="'<file>.csv line <n>' of ../shared/data or 'profile <id>'")
    named: str = Field(min_length=1, description="the configuration as the source writes it")
    immortalis: bool = Field(False, description="the source names it Immortalis")

    @field_validator("source")
    @classmethod
    def _cited(cls, v: str) -> str:
        if not _SOURCE.match(v):
            raise ValueError(f"source {v!r}: give '<file>.csv line <n>' or 'profile <id>'")
        return v


class MaliModel(_Strict):
    model: str = Field(pattern=r"^[gt]\d{2,3}$", description="as the resolver keys it: g76, t628")
    configurations: list[Configuration] = Field(
        description="ascending by cores; empty where no line names a core count")

    @model_validator(mode="after")
    def _ascending(self) -> MaliModel:
        cores = [c.cores for c in self.configurations]
        if cores != sorted(set(cores)):
            raise ValueError(f"mali {self.model}: configurations must be strictly ascending by cores")
        return self

    def smallest(self, immortalis: bool = False) -> Configuration | None:
        """The fewest cores that ship; of the ones named Immortalis for an Immortalis string."""
        rows = [c for c in self.configurations if c.immortalis] if immortalis else []
        rows = rows or list(self.configurations)
        return rows[0] if rows else None


class PowerVRModel(_Strict):
    model: str = Field(pattern=r"^g[a-z]{0,2}\d{4}$")
    clusters: int = Field(ge=1)
    source: str

    @field_validator("source")
    @classmethod
    def _cited(cls, v: str) -> str:
        return Configuration._cited(v)


class Doubtful(_Strict):
    """A configuration a line of the shared data mentions that is not taken as shipping."""

    model: str
    cores: int = Field(ge=1)
    reason: str = Field(min_length=1)


class CodeNameDevice(_Strict):
    device_model: str = Field(min_length=1, description="words the device model must contain")
    profile: str
    source: str = Field(min_length=1, description="the lines that tie the device to the name and the part")


class CodeName(_Strict):
    pattern: str = Field(description="regex searched in the normalised string (matching.normalize)")
    name: str
    reason: str = Field(min_length=1, description="why the name alone denotes no part")
    devices: list[CodeNameDevice] = []

    @field_validator("pattern")
    @classmethod
    def _compiles(cls, v: str) -> str:
        re.compile(v)
        return v


class ShippingTable(_Strict):
    doubtful: list[Doubtful] = []
    mali: list[MaliModel]
    powervr: list[PowerVRModel]
    code_names: list[CodeName] = []

    @model_validator(mode="after")
    def _unique(self) -> ShippingTable:
        for label, names in (("mali", [m.model for m in self.mali]),
                             ("powervr", [m.model for m in self.powervr])):
            if len(set(names)) != len(names):
                raise ValueError(f"{label}: a model is listed twice")
        return self

    def mali_model(self, model: str) -> MaliModel | None:
        return next((m for m in self.mali if m.model == model), None)

    def powervr_model(self, model: str) -> PowerVRModel | None:
        return next((m for m in self.powervr if m.model == model), None)


def load_file(path: Path) -> ShippingTable:
    return _validate(path, path.read_bytes())


def _validate(path: Path, blob: bytes) -> ShippingTable:
    data = tomllib.loads(blob.decode())
    try:
        return ShippingTable.model_validate(data)
    except ValueError as exc:
        raise ValueError(f"{path.name}: {exc}") from exc


@lru_cache(maxsize=1)
def shipping() -> ShippingTable:
    # from the on-disk cache of validated data when the file and this module are the cached ones
    # (validating it built every schema of this module: a part of each `fidelity devices --match`)
    return profile_cache.cached("shipping", [SHIPPING_FILE], [Path(__file__)],
                                lambda blobs: _validate(SHIPPING_FILE, blobs[0]),
                                lambda value: isinstance(value, ShippingTable))


@lru_cache(maxsize=1)
def code_names() -> tuple[tuple[re.Pattern[str], CodeName], ...]:
    return tuple((re.compile(c.pattern), c) for c in shipping().code_names)
