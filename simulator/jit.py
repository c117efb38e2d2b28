"""`njit`: numba's compiler for the engine's compiled tick, with its on-disk cache keyed by our source.

numba's own cache checks only the source file of the function it loads: a compiled tick that calls
`fidelity_step.step`, or reads a constant of `governors.fidelity`, would load from the cache as it
was before either changed (stale numbers, or a crash where an array's layout changed). So every
function compiled here caches in a folder named for the hash of every module the compiled code can
read (`SOURCES`: the simulator's, the governors' and the contracts' top-level modules) and of numba's
and numpy's versions: `$NUMBA_CACHE_DIR` or `$XDG_CACHE_HOME/fidelity/numba`, then `<hash>/`. A
change to any of them compiles afresh (seconds, once); old folders are only files a cleaner may
delete. Nothing is written beside the source (an installed package may be read-only). Where that
folder cannot be written (the Docker image's `nobody` has no home), the system's temporary folder
takes its place, and where neither can, the code compiles in every process without a cache.
"""

from __future__ import annotations

import hashlib
import os
import tempfile
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numba
import numba.core.config
import numpy as np

from contracts.cache import user_cache_dir

ROOT = Path(__file__).resolve().parent.parent
SOURCES = ("simulator", "governors", "contracts")


def fingerprint() -> str:
    h = hashlib.sha256(f"numba {numba.__version__} numpy {np.__version__}".encode())
    for pkg in SOURCES:
        for src in sorted((ROOT / pkg).glob("*.py")):
            h.update(src.name.encode())
            h.update(src.read_bytes())
    return h.hexdigest()[:16]


def cache_dir() -> Path:
    base = os.environ.get("NUMBA_CACHE_DIR", "")
    return (Path(base) if base else user_cache_dir("numba")) / fingerprint()


def _writable(path: Path) -> bool:
    try:
        path.mkdir(parents=True, exist_ok=True)
        probe = path / f".probe-{os.getpid()}"
        probe.write_bytes(b"")
        probe.unlink()
        return True
    except OSError:
        return False


def _chosen_dir() -> str | None:
    user = os.getuid() if hasattr(os, "getuid") else 0
    try:
        first: list[Path] = [cache_dir()]
    except RuntimeError:  # no $HOME and no passwd entry (a bare container user): no home to cache in
        first = []
    for path in (*first, Path(tempfile.gettempdir()) / f"fidelity-numba-{user}" / fingerprint()):
        if _writable(path):
            return str(path)
    return None


_CACHE_DIR = _chosen_dir()


def njit(fn: Callable[..., Any]) -> Any:
    """`numba.njit(cache=True)`, its cache in `cache_dir()`: numba picks the cache's place when a
    function is decorated, from `numba.core.config.CACHE_DIR`, set here for that moment only."""
    if _CACHE_DIR is None:
        return numba.njit(cache=False)(fn)
    before = numba.core.config.CACHE_DIR
    numba.core.config.CACHE_DIR = _CACHE_DIR
    try:
        return numba.njit(cache=True)(fn)
    finally:
        numba.core.config.CACHE_DIR = before
