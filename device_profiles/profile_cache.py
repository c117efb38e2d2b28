"""The on-disk cache of the validated profiles: what the store made of the profile files, pickled.

Parsing the TOML of every profile and validating it is most of what `fidelity devices --match`
costs; unpickling the validated profiles is a fraction of it, and with the models' schemas built
only when something is validated (`defer_build`) a cached load builds none. The key is a hash of
every file's name and bytes (the folder's contents, FIDELITY_PROFILES's copy alike: a file changed,
added or removed is a new key), of the model's source (`device_profiles/model.py`), of the pydantic
and Python versions and of FORMAT: whatever could make validation give another answer. The file is
`$XDG_CACHE_HOME/fidelity/profiles/<key>.pickle` (`contracts.cache.user_cache_dir`: the user's own
cache folder, as numba's cache of pickled code), written atomically and only after the profiles
passed the store's checks; what it gives back must be a tuple of profiles named as the files, else
the files are loaded. A folder that cannot be written or read (the Docker image's `nobody` has no
home) means no cache, never an error; at most KEEP files are kept (test copies each make one).
"""

from __future__ import annotations

import hashlib
import os
import pickle
import sys
from collections.abc import Sequence
from pathlib import Path

import pydantic

from contracts.cache import user_cache_dir
from device_profiles import model
from device_profiles.model import GpuProfile

FORMAT = "fidelity validated profiles 1"
KEEP = 16
SUFFIX = ".pickle"


def cache_dir() -> Path | None:
    """The cache's folder; None where there is none (no XDG_CACHE_HOME and no home directory: a
    user without a passwd entry)."""
    try:
        return user_cache_dir("profiles")
    except RuntimeError:  # pathlib: "Could not determine home directory"
        return None


def key(names: Sequence[str], blobs: Sequence[bytes]) -> str:
    h = hashlib.sha256(f"{FORMAT}\0{sys.version}\0pydantic {pydantic.VERSION}\0".encode())
    h.update(Path(model.__file__).read_bytes())
    h.update(f"\0{len(names)}\0".encode())
    for name, blob in zip(names, blobs, strict=True):
        h.update(f"{name}\0{len(blob)}\0".encode())
        h.update(blob)
    return h.hexdigest()[:32]


def read(k: str, names: Sequence[str]) -> tuple[GpuProfile, ...] | None:
    """The profiles of key `k`, or None (no cache, unreadable, or not what is stored there)."""
    folder = cache_dir()
    if folder is None:
        return None
    try:
        profiles = pickle.loads((folder / f"{k}{SUFFIX}").read_bytes())
    except Exception:  # missing, truncated or foreign: no cache, the files decide
        return None
    if (not isinstance(profiles, tuple) or len(profiles) != len(names)
            or not all(isinstance(p, GpuProfile) and f"{p.id}.toml" == n
                       for p, n in zip(profiles, names, strict=True))):
        return None
    return profiles


def write(k: str, profiles: tuple[GpuProfile, ...]) -> None:
    """Store the profiles under key `k`; quietly nothing where that cannot be done."""
    folder = cache_dir()
    if folder is None:
        return
    try:
        import tempfile  # here: its imports (shutil, random) would cost every load

        data = pickle.dumps(profiles, protocol=pickle.HIGHEST_PROTOCOL)
        folder.mkdir(parents=True, exist_ok=True)
        fd, tmp = tempfile.mkstemp(dir=folder, prefix=".", suffix=".part")  # not *.pickle till done
        try:
            with os.fdopen(fd, "wb") as fh:
                fh.write(data)
            os.replace(tmp, folder / f"{k}{SUFFIX}")
        except BaseException:
            Path(tmp).unlink(missing_ok=True)
            raise
        _prune(folder)
    except (OSError, pickle.PicklingError):
        return


def _prune(folder: Path) -> None:
    """Keep the KEEP newest cache files (each changed copy of the profiles made one)."""
    files = []
    for path in folder.glob(f"*{SUFFIX}"):
        try:
            files.append((path.stat().st_mtime_ns, path))
        except OSError:
            continue
    for _, path in sorted(files, reverse=True)[KEEP:]:
        path.unlink(missing_ok=True)
