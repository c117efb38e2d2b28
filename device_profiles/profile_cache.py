"""The on-disk cache of device_profiles' validated data: the profiles and the shipping table, pickled.

Parsing the TOML of every profile and validating it is most of what `fidelity devices --match`
costs; unpickling what validation gave is a fraction of it, and with the models' schemas built
only when something is validated (`defer_build`) a cached load builds none. Each entry's key is a
hash of every data file's name and bytes (the folder's contents, FIDELITY_PROFILES's copy alike: a
file changed, added or removed is a new key), of the source of the models that validate them
(`model.py`, `shipping.py`), of the pydantic and Python versions and of FORMAT: whatever could make
validation give another answer. The file is `$XDG_CACHE_HOME/fidelity/profiles/<kind>-<key>.pickle`
(`contracts.cache.user_cache_dir`: the user's own cache folder, as numba's cache of pickled code),
written atomically, only once the data passed every check; what it gives back must pass the
caller's `valid`, else the files are loaded again. A folder that cannot be written or read (the
Docker image's `nobody` has no home) means no cache, never an error; at most KEEP files of a kind
are kept (test copies of the profiles each make one).
"""

from __future__ import annotations

import hashlib
import os
import pickle
import sys
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any, TypeVar

import pydantic

from contracts.cache import user_cache_dir

FORMAT = "fidelity validated data 2"
KEEP = 16
SUFFIX = ".pickle"
T = TypeVar("T")


def cache_dir() -> Path | None:
    """The cache's folder; None where there is none (no XDG_CACHE_HOME and no home directory: a
    user without a passwd entry)."""
    try:
        return user_cache_dir("profiles")
    except RuntimeError:  # pathlib: "Could not determine home directory"
        return None


def key(kind: str, names: Sequence[str], blobs: Sequence[bytes], code: Sequence[Path]) -> str:
    h = hashlib.sha256(f"{FORMAT}\0{kind}\0{sys.version}\0pydantic {pydantic.VERSION}\0".encode())
    for src in code:
        h.update(src.read_bytes())
        h.update(b"\0")
    h.update(f"{len(names)}\0".encode())
    for name, blob in zip(names, blobs, strict=True):
        h.update(f"{name}\0{len(blob)}\0".encode())
        h.update(blob)
    return h.hexdigest()[:32]


def cached(kind: str, files: Sequence[Path], code: Sequence[Path],
           build: Callable[[list[bytes]], T], valid: Callable[[Any], bool]) -> T:
    """What `build` makes of the files' bytes (it validates and raises on bad data), from the cache
    when the files and `code` are the cached ones and the cached value is `valid`."""
    blobs = [p.read_bytes() for p in files]
    k = f"{kind}-{key(kind, [p.name for p in files], blobs, code)}"
    hit = read(k)
    if hit is not None and valid(hit):
        return hit  # type: ignore[no-any-return]
    value = build(blobs)
    write(k, value)
    return value


def read(k: str) -> Any | None:
    """The value of key `k`, or None (no cache, or unreadable)."""
    folder = cache_dir()
    if folder is None:
        return None
    try:
        return pickle.loads((folder / f"{k}{SUFFIX}").read_bytes())
    except Exception:  # missing, truncated or foreign: no cache, the files decide
        return None


def write(k: str, value: object) -> None:
    """Store `value` under key `k`; quietly nothing where that cannot be done."""
    folder = cache_dir()
    if folder is None:
        return
    try:
        import tempfile  # here: its imports (shutil, random) would cost every load

        data = pickle.dumps(value, protocol=pickle.HIGHEST_PROTOCOL)
        folder.mkdir(parents=True, exist_ok=True)
        fd, tmp = tempfile.mkstemp(dir=folder, prefix=".", suffix=".part")  # not *.pickle till done
        try:
            with os.fdopen(fd, "wb") as fh:
                fh.write(data)
            os.replace(tmp, folder / f"{k}{SUFFIX}")
        except BaseException:
            Path(tmp).unlink(missing_ok=True)
            raise
        _prune(folder, k.split("-", 1)[0])
    except (OSError, pickle.PicklingError):
        return


def _prune(folder: Path, kind: str) -> None:
    """Keep the KEEP newest cache files of a kind (each changed copy of the profiles made one)."""
    files = []
    for path in folder.glob(f"{kind}-*{SUFFIX}"):
        try:
            files.append((path.stat().st_mtime_ns, path))
        except OSError:
            continue
    for _, path in sorted(files, reverse=True)[KEEP:]:
        path.unlink(missing_ok=True)
