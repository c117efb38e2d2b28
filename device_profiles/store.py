"""Loading and saving the GPU profile data files."""

from __future__ import annotations

import os
import tomllib
from collections.abc import Callable
from functools import lru_cache
from pathlib import Path
from typing import Any

import tomli_w

from device_profiles import model, profile_cache
from device_profiles.model import GpuProfile

DATA_DIR = Path(__file__).with_name("data")
DEFAULT_ID = "generic-gles3-low"


def profiles_dir() -> Path:
    """Where the profiles live; FIDELITY_PROFILES overrides it (tests write calibrations there)."""
    return Path(os.environ.get("FIDELITY_PROFILES", DATA_DIR))


def load_file(path: Path) -> GpuProfile:
    with path.open("rb") as fh:
        data = tomllib.load(fh)
    return _validate(path, data)


def _validate(path: Path, data: dict[str, Any]) -> GpuProfile:
    try:
        return GpuProfile.model_validate(data)
    except ValueError as exc:  # pydantic's ValidationError is a ValueError
        raise ValueError(f"{path.name}: {exc}") from exc


def _build(paths: list[Path], blobs: list[bytes]) -> tuple[GpuProfile, ...]:
    profiles = tuple(_validate(p, tomllib.loads(b.decode())) for p, b in zip(paths, blobs, strict=True))
    ids = [p.id for p in profiles]
    for path, profile in zip(paths, profiles, strict=True):
        if path.stem != profile.id:
            raise ValueError(f"{path.name}: id {profile.id!r} must match the file name")
    if len(set(ids)) != len(ids):
        raise ValueError("duplicate profile ids")
    return profiles


def _named_as(paths: list[Path]) -> Callable[[object], bool]:
    """Whether a cached value is profiles, one per file and named as the files."""
    def valid(value: object) -> bool:
        return (isinstance(value, tuple) and len(value) == len(paths)
                and all(isinstance(p, GpuProfile) and p.id == path.stem
                        for p, path in zip(value, paths, strict=True)))
    return valid


@lru_cache(maxsize=4)
def _load_all(directory: str) -> tuple[GpuProfile, ...]:
    paths = sorted(Path(directory).glob("*.toml"))
    # the validated profiles come from the on-disk cache when the files' bytes and the model are the
    # cached ones: parsing and validating them is most of a `fidelity devices --match`
    return profile_cache.cached("profiles", paths, [Path(model.__file__)],
                                lambda blobs: _build(paths, blobs), _named_as(paths))


def load_profiles() -> tuple[GpuProfile, ...]:
    """Every profile, sorted by id (the conservative default included)."""
    return _load_all(str(profiles_dir()))


def get_profile(profile_id: str) -> GpuProfile:
    for profile in load_profiles():
        if profile.id == profile_id:
            return profile
    raise KeyError(profile_id)


def default_profile() -> GpuProfile:
    return get_profile(DEFAULT_ID)


def save_profile(profile: GpuProfile, directory: Path | None = None) -> Path:
    """Write a profile back (used by calibration); the output is stable for the same input."""
    directory = directory or profiles_dir()
    path = directory / f"{profile.id}.toml"
    data = profile.model_dump(mode="json", exclude_none=True)
    path.write_text(tomli_w.dumps(data))
    _load_all.cache_clear()
    return path


def clear_cache() -> None:
    _load_all.cache_clear()
