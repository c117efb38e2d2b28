"""Player-weighted fleets: which share of players owns each GPU, and fleet figures both per GPU
model (every model counts once) and weighted by players.

A fleet file (TOML, `simulator/data/fleet_<name>.toml` or any path) lists profiles with a weight and
the basis of that weight; `provenance` says where the weights come from and `proxy` whether they
are a stand-in for real player shares (the default fleet is: device-entry counts).
"""

from __future__ import annotations

import itertools
import math
import tomllib
from collections.abc import Iterable, Mapping
from pathlib import Path

from pydantic import BaseModel, ConfigDict, Field, model_validator

from device_profiles import get_profile
from device_profiles.model import GpuProfile

DATA_DIR = Path(__file__).with_name("data")


class _Strict(BaseModel):
    model_config = ConfigDict(extra="forbid", frozen=True)


class FleetEntry(_Strict):
    profile: str
    weight: float = Field(gt=0.0, description="players, in the fleet's unit")
    basis: str = Field(min_length=1, description="where this weight comes from")


class Fleet(_Strict):
    name: str
    unit: str
    proxy: bool = Field(description="true when the weights stand in for player shares")
    provenance: str = Field(min_length=1)
    source: str = ""
    gpus: list[FleetEntry] = Field(min_length=1)

    @model_validator(mode="after")
    def _unique(self) -> Fleet:
        ids = [g.profile for g in self.gpus]
        if len(set(ids)) != len(ids):
            raise ValueError("a profile is listed twice")
        return self

    def shares(self) -> dict[str, float]:
        total = sum(g.weight for g in self.gpus)
        return {g.profile: g.weight / total for g in self.gpus}

    def profiles(self) -> list[GpuProfile]:
        """The fleet's profiles; unknown or unsupported ones are errors (the file is wrong)."""
        out = []
        for g in self.gpus:
            try:
                p = get_profile(g.profile)
            except KeyError as exc:
                raise ValueError(f"fleet {self.name!r}: no profile {g.profile!r}") from exc
            if not p.supported:
                raise ValueError(f"fleet {self.name!r}: {g.profile} cannot run the game "
                                 f"({p.unsupported_reason})")
            out.append(p)
        return out


def fleet_path(spec: str) -> Path:
    """`default` (or another name under simulator/data), or a path to a fleet file."""
    if spec.endswith(".toml"):
        return Path(spec)
    return DATA_DIR / f"fleet_{spec}.toml"


def load_fleet(spec: str = "default") -> Fleet:
    path = fleet_path(spec)
    with path.open("rb") as fh:
        return Fleet.model_validate(tomllib.load(fh))


def weighted(values: Mapping[str, float], shares: Mapping[str, float]) -> float:
    """Player-weighted mean over the profiles present in both (shares renormalised)."""
    keys = [k for k in values if k in shares]
    total = sum(shares[k] for k in keys)
    return sum(values[k] * shares[k] for k in keys) / total if total else float("nan")


def per_model(values: Iterable[float]) -> float:
    v = list(values)
    return sum(v) / len(v) if v else float("nan")


def tier_spread(tiers: Mapping[str, str], shares: Mapping[str, float],
                order: Iterable[str]) -> dict[str, dict[str, float]]:
    """Per tier: how many GPU models settle on it, and which share of players."""
    out: dict[str, dict[str, float]] = {}
    total = sum(shares.get(k, 0.0) for k in tiers)
    for t in order:
        ids = [k for k, v in tiers.items() if v == t]
        out[t] = {"models": len(ids),
                  "players_pct": round(100.0 * sum(shares.get(k, 0.0) for k in ids) / total, 1)
                  if total else 0.0}
    return out


def split_pooled(predicted: Mapping[str, float], median: float) -> dict[str, float]:
    """Shares of a median's device entries over the configurations it pools (it names no core
    count), such that the mix reproduces the median under the model: the two configurations whose
    predictions bracket it, in the geometric proportion that puts their mix on it; a median below
    the weakest (or above the strongest) prediction goes wholly to that configuration. `predicted`:
    each configuration's prediction at the median's source level."""
    order = sorted(predicted, key=lambda k: (predicted[k], k))
    shares = dict.fromkeys(order, 0.0)
    if median <= predicted[order[0]]:
        shares[order[0]] = 1.0
        return shares
    for lo, hi in itertools.pairwise(order):
        if median <= predicted[hi]:
            a, b = math.log(predicted[lo]), math.log(predicted[hi])
            w = (b - math.log(median)) / (b - a) if b > a else 1.0
            shares[lo], shares[hi] = w, 1.0 - w
            return shares
    shares[order[-1]] = 1.0
    return shares


def mix_prediction(predicted: Mapping[str, float], shares: Mapping[str, float]) -> float:
    """The geometric mix of configurations' predictions (what split_pooled matches to a median)."""
    total = sum(shares.get(k, 0.0) for k in predicted)
    return math.exp(sum(shares.get(k, 0.0) * math.log(v) for k, v in predicted.items()) / total)
