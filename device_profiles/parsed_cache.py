"""The on-disk cache of the profile files as parsed: what `tomllib` made of each file, as JSON.

Parsing the TOML of every profile is most of what `fidelity devices --match` costs (about 0.1 s of
CPU here; reading the same data back as JSON takes a tenth of it). What is cached is the parser's
output, never the validated profiles: every load still validates it with the current model, so a
changed model, a changed package or a hand-edited cache file can never pass a profile that the
files themselves would not. The key is a hash of every file's name and bytes (the folder's
contents, FIDELITY_PROFILES's copy alike: a file changed, added or removed is a new key), of the
Python version (its `tomllib`) and of FORMAT. The file is `$XDG_CACHE_HOME/fidelity/profiles/<key>.json`
(`contracts.cache.user_cache_dir`), written atomically; a folder that cannot be written (the Docker
image's `nobody` has no home) or a file that cannot be read means no cache, never an error; at most
KEEP files are kept (test copies of the profiles each make one).
"""

from __future__ import annotations

import hashlib
import json
import os
import sys
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from contracts.cache import user_cache_dir

FORMAT = "fidelity parsed profiles 1"
KEEP = 16


def cache_dir() -> Path | None:
    """The cache's folder; None where there is none (no XDG_CACHE_HOME and no home directory: a
    user without a passwd entry)."""
    try:
        return user_cache_dir("profiles")
    except RuntimeError:  # pathlib: "Could not determine home directory"
        return None


def key(names: Sequence[str], blobs: Sequence[bytes]) -> str:
    h = hashlib.sha256(f"{FORMAT}\0{sys.version}\0{len(names)}\0".encode())
    for name, blob in zip(names, blobs, strict=True):
        h.update(f"{name}\0{len(blob)}\0".encode())
        h.update(blob)
    return h.hexdigest()[:32]


def read(k: str, names: Sequence[str]) -> list[dict[str, Any]] | None:
    """The parsed files of key `k`, or None (no cache, unreadable, or not what was stored)."""
    folder = cache_dir()
    if folder is None:
        return None
    try:
        payload = json.loads((folder / f"{k}.json").read_bytes())
    except (OSError, ValueError):
        return None
    if (not isinstance(payload, dict) or payload.get("names") != list(names)
            or not isinstance(data := payload.get("data"), list) or len(data) != len(names)
            or not all(isinstance(d, dict) for d in data)):
        return None
    return data


def write(k: str, names: Sequence[str], data: Sequence[dict[str, Any]]) -> None:
    """Store the parsed files under key `k`; quietly nothing where that cannot be done (a value JSON
    cannot hold as it is, such as a TOML date, is not cached either)."""
    try:
        text = json.dumps({"names": list(names), "data": list(data)}, allow_nan=True)
    except (TypeError, ValueError):
        return
    if json.loads(text)["data"] != list(data):  # what comes back must be what the parser gave
        return
    folder = cache_dir()
    if folder is None:
        return
    try:
        import tempfile  # here: its imports (shutil, random) would cost every load

        folder.mkdir(parents=True, exist_ok=True)
        fd, tmp = tempfile.mkstemp(dir=folder, prefix=".", suffix=".part")  # no *.json till done
        try:
            with os.fdopen(fd, "w", encoding="utf-8") as fh:
                fh.write(text)
            os.replace(tmp, folder / f"{k}.json")
        except BaseException:
            Path(tmp).unlink(missing_ok=True)
            raise
        _prune(folder)
    except OSError:
        return


def _prune(folder: Path) -> None:
    """Keep the KEEP newest cache files (each changed copy of the profiles made one)."""
    files = []
    for path in folder.glob("*.json"):
        try:
            files.append((path.stat().st_mtime_ns, path))
        except OSError:
            continue
    for _, path in sorted(files, reverse=True)[KEEP:]:
        path.unlink(missing_ok=True)
