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


BACKENDS = ("sqlite", "postgresql")


def pytest_generate_tests(metafunc: pytest.Metafunc) -> None:
    """Which backends a service test runs on: SQLite, the embedded default, always; PostgreSQL too
    where the backend matters (`@pytest.mark.both_backends` on the test or its module: locks,
    races, durability, partitions, dialect SQL, what the database refuses). A test whose every
    step is the same Python over either store runs once. A test's own
    `parametrize("database_url", ...)` wins."""
    if "database_url" not in metafunc.fixturenames:
        return
    if any("database_url" in str(m.args[0]) for m in metafunc.definition.iter_markers("parametrize")):
        return
    both = metafunc.definition.get_closest_marker("both_backends") is not None
    metafunc.parametrize("database_url", BACKENDS if both else BACKENDS[:1], indirect=True, scope="module")


@pytest.fixture(scope="module")
def database_url(request: pytest.FixtureRequest, tmp_path_factory: pytest.TempPathFactory) -> Iterator[str]:
    """A fresh database of the backend asked for; PostgreSQL must be reachable (no silent skip)."""
    from .servers import create_pg_database, drop_pg_database

    if request.param == "sqlite":
        yield f"sqlite:///{tmp_path_factory.mktemp('db') / 'service.sqlite3'}"
        return
    name, url = create_pg_database()
    try:
        yield url
    finally:
        drop_pg_database(name)


@pytest.fixture(scope="module")
def running_server(database_url: str) -> Iterator[object]:
    """A real `fidelity serve` on loopback, one per backend and test module."""
    from .servers import Server, base_env, seed_database

    seed_database(database_url)
    srv = Server(database_url, base_env())
    srv.start()
    try:
        yield srv
    finally:
        srv.stop()


@pytest.fixture
def server(running_server: object) -> object:
    """The module's server over a database reset to freshly seeded settings and no reports."""
    from .servers import reset_database

    reset_database(running_server.database_url)  # type: ignore[attr-defined]
    return running_server


@pytest.fixture(scope="session")
def gl():  # type: ignore[no-untyped-def]
    """The process's real headless OpenGL context (EGL; llvmpipe here). No skip: CI has Mesa."""
    from renderer.context import shared_context

    ctx = shared_context()
    assert ctx.error == "GL_NO_ERROR"
    return ctx
