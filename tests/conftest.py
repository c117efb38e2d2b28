"""Shared fixtures. Tests that write calibrations work on a copy of the profiles."""

from __future__ import annotations

import os
import shutil
from collections.abc import Iterator
from pathlib import Path

import pytest

from device_profiles.store import DATA_DIR, clear_cache
from simulator import run

# ../shared beside the checkout (as CI lays it out); FIDELITY_SHARED overrides
SHARED = Path(os.environ.get("FIDELITY_SHARED", Path(__file__).resolve().parents[2] / "shared"))


@pytest.fixture
def profiles_copy(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> Iterator[Path]:
    target = tmp_path / "profiles"
    shutil.copytree(DATA_DIR, target)
    monkeypatch.setenv("FIDELITY_PROFILES", str(target))
    clear_cache()
    run.clear_caches()
    yield target
    monkeypatch.delenv("FIDELITY_PROFILES")
    clear_cache()
    run.clear_caches()
