"""The one place the fit asks `device_profiles` which profile a GPU string is: a measurement is
only fitted on a profile of the same GPU (an id, or a renderer string that matches exactly), never
on a family neighbour, whose rates would bend the factors."""

from __future__ import annotations

from dataclasses import dataclass

from device_profiles import load_profiles, match
from device_profiles.model import GpuProfile
from device_profiles.socs import SocLevel, costed, find_soc
from device_profiles.store import DEFAULT_ID

# the resolver's match kinds that name the GPU itself: the string, an ordered rule for that GPU, or
# a sibling configuration of the same GPU scaled by its core count (never a family neighbour)
ACCEPTED = frozenset({"exact", "rule", "scaled"})


@dataclass(frozen=True)
class Resolved:
    profile: GpuProfile | None
    how: str  # "id", the match kind, or why there is no profile

    @property
    def basis(self) -> str:
        assert self.profile is not None
        return profile_basis(self.profile, self.how)


def profile_basis(p: GpuProfile, how: str) -> str:
    """Where a profile's rates come from, which says how much a row on it can tell about the game:
    `benchmarks` (calibrated on its own published results), `anchored` (every rate one scale of a
    spec shape, set by one aggregator median: right for that benchmark's binding limit, a guess for
    the others), `specs` (no result of its own: predicted from its specs), `scaled` (a sibling
    configuration's rates times the core count, the sibling's memory system)."""
    if how == "scaled":
        return "scaled"
    if p.anchor is not None:
        return "anchored"
    if p.calibration is not None and p.calibration.fitted_benchmarks:
        return "benchmarks"
    return "specs"


def fleet_profiles() -> list[GpuProfile]:
    """The profiles the fleet report predicts: every GPU that can run an ES 3.0 game, without the
    conservative default."""
    return [p for p in load_profiles() if p.id != DEFAULT_ID and p.supported]


def resolve_gpu(text: str) -> Resolved:
    text = text.strip()
    for p in fleet_profiles():
        if p.id == text:
            return Resolved(p, "id")
    m = match(text)
    if m.kind in ACCEPTED and m.profile is not None and m.profile.id != DEFAULT_ID:
        if not m.supported:
            return Resolved(None, f"unsupported GPU ({m.reason})")
        return Resolved(m.profile, m.kind)
    got = m.profile.id if m.profile is not None else "none"
    return Resolved(None, f"no profile of this GPU (the resolver gives {got}, a {m.kind} match)")


def at_soc(profile: GpuProfile, soc_name: str | None) -> tuple[GpuProfile, SocLevel | None]:
    """The profile as it ships in the named SoC (`device_profiles.socs`: GPU clock and CPU single-
    core score); without one the profile itself, as the tier rule costs the fleet."""
    soc = find_soc(soc_name) if soc_name else None
    if soc is None:
        return profile, None
    return costed(profile, soc)
