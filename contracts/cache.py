"""Where fidelity keeps files that only save time (the lightmap bake, compiled shaders): the platform's
user cache directory, so that a cleaner, a backup rule or a read-only home treats them as caches."""

from __future__ import annotations

import os
import sys
from pathlib import Path


def user_cache_dir(*parts: str) -> Path:
    """`$XDG_CACHE_HOME/fidelity/<parts>`; without it (or with a relative one, which the XDG base
    directory spec says to ignore) the platform's default: `~/Library/Caches` on macOS,
    `%LOCALAPPDATA%` on Windows, `~/.cache` elsewhere."""
    xdg = os.environ.get("XDG_CACHE_HOME", "")
    if xdg and Path(xdg).is_absolute():
        base = Path(xdg)
    elif sys.platform == "darwin":
        base = Path.home() / "Library" / "Caches"
    elif sys.platform == "win32" and os.environ.get("LOCALAPPDATA"):
        base = Path(os.environ["LOCALAPPDATA"])
    else:
        base = Path.home() / ".cache"
    return base.joinpath("fidelity", *parts)
