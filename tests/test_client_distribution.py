"""The client library alone (`clients/python`, the `fidelity-client` distribution): its wheel is
built, unpacked into a folder of its own and imported in a process where the server's, the
simulator's and the renderer's packages cannot be imported at all; there the docs' integration
example (`docs/examples/game_session.py`) plays a session against a real `fidelity serve`, with
its state folder given as a `str`, and the service stores the report."""

from __future__ import annotations

import ast
import os
import subprocess
import sys
import tomllib
import zipfile
from pathlib import Path

import pytest
from sqlalchemy import create_engine, text

from .servers import API_KEY, Server

REPO = Path(__file__).resolve().parents[1]
DIST = REPO / "clients" / "python"
EXAMPLE = REPO / "docs" / "examples" / "game_session.py"
# what a game's process does not have: the server, its database drivers, the simulator, the
# renderer and every heavy dependency of theirs
SERVER_SIDE = ("fastapi", "starlette", "uvicorn", "sqlalchemy", "alembic", "psycopg", "jinja2", "scipy",
               "matplotlib", "moderngl", "PIL", "pygltflib", "tqdm", "tomli_w", "pydantic_settings",
               "service", "simulator", "device_profiles", "renderer", "fidelity")
# the core library is httpx alone; the live governor adds these
GOVERNOR_SIDE = ("numpy", "pydantic", "governors")

BLOCKER = """
import sys
class _Blocked:
    def __init__(self, names): self.names = set(names)
    def find_spec(self, name, path=None, target=None):
        if name.split('.')[0] in self.names:
            raise ModuleNotFoundError(f'{name} is blocked: not part of the client library', name=name)
        return None
sys.meta_path.insert(0, _Blocked(%r))
"""


@pytest.fixture(scope="module")
def installed(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """The wheel, built from clients/python (hatchling, no network) and unpacked: installed."""
    out = tmp_path_factory.mktemp("wheel")
    subprocess.run([sys.executable, "-m", "pip", "wheel", "--quiet", "--no-deps", "--no-build-isolation",
                    str(DIST), "-w", str(out)], check=True, capture_output=True, timeout=300)
    (wheel,) = out.glob("fidelity_client-*.whl")
    site = out / "site"
    with zipfile.ZipFile(wheel) as z:
        z.extractall(site)
    return site


def _run(site: Path, blocked: tuple[str, ...], code: str, *args: str,
         cwd: Path) -> subprocess.CompletedProcess:
    env = {k: v for k, v in os.environ.items() if not k.startswith("FIDELITY_")}
    env["PYTHONPATH"] = str(site)
    return subprocess.run([sys.executable, "-c", BLOCKER % (blocked,) + code, *args], cwd=cwd, env=env,
                          capture_output=True, text=True, timeout=120)


def test_the_wheel_needs_only_what_it_declares(installed: Path) -> None:
    meta = tomllib.loads((DIST / "pyproject.toml").read_text())["project"]
    core = {d.split(">")[0].split("=")[0].strip() for d in meta["dependencies"]}
    extra = {d.split(">")[0].strip() for d in meta["optional-dependencies"]["governor"]}
    ours = {p.name for p in installed.iterdir() if p.is_dir() and not p.name.endswith(".dist-info")}
    assert ours == {"client", "contracts", "governors"}
    needs: dict[str, set[str]] = {}
    for py in installed.rglob("*.py"):
        for n in ast.walk(ast.parse(py.read_text())):
            mods = ([a.name for a in n.names] if isinstance(n, ast.Import)
                    else [n.module or ""] if isinstance(n, ast.ImportFrom) and not n.level else [])
            for m in mods:
                top = m.split(".")[0]
                if top and top not in sys.stdlib_module_names and top not in ours:
                    needs.setdefault(top, set()).add(str(py.relative_to(installed)))
    assert set(needs) <= core | extra, needs
    # numpy and pydantic only where the live governor needs them, never in the core's modules
    core_files = {"client/settings_client.py", "client/analytics_queue.py", "client/session_recorder.py",
                  "client/session_report.py", "client/state_dir.py", "client/battery.py", "client/__init__.py"}
    assert not {f for m in extra for f in needs.get(m, set())} & core_files


@pytest.mark.parametrize("database_url", ["sqlite"], indirect=True)
def test_the_docs_example_plays_a_session_with_only_the_client_library(
        installed: Path, server: Server, tmp_path: Path) -> None:
    state = tmp_path / "game state"  # a str below, as a game passes it; a space in it too
    code = (f"import client, runpy, sys; assert client.__file__.startswith({str(installed)!r}); "
            f"sys.argv = [{str(EXAMPLE)!r}, *sys.argv[1:]]; "
            f"runpy.run_path({str(EXAMPLE)!r}, run_name='__main__')")
    r = _run(installed, SERVER_SIDE + GOVERNOR_SIDE, code, server.url, API_KEY, str(state), cwd=tmp_path)
    assert r.returncode == 0, r.stderr
    lines = r.stdout.splitlines()
    assert lines[0].startswith("settings: ") and "(server)" in lines[0], r.stdout
    sid = lines[1].split()[1].rstrip(":")
    assert f"delivered ['{sid}'], pending 0" in lines[1], r.stdout
    engine = create_engine(server.database_url)
    try:
        with engine.connect() as c:
            row = c.execute(text("SELECT device_model, duration_s FROM session_reports "
                                 "WHERE session_id = :s"), {"s": sid}).one()
    finally:
        engine.dispose()
    assert row[0] == "Samsung Galaxy S7" and abs(row[1] - 60.0) < 1.0  # the device model the game gave
    assert (state / "install_id").is_file() and (state / "settings.json").is_file()

    # a second start within the minimum interval: the cache answers, no request is made
    again = _run(installed, SERVER_SIDE + GOVERNOR_SIDE, code, "http://127.0.0.1:9", API_KEY, str(state),
                 cwd=tmp_path)
    assert again.returncode == 0 and "(cache)" in again.stdout.splitlines()[0], again.stdout + again.stderr


def test_the_live_governor_imports_nothing_of_the_simulator(installed: Path, tmp_path: Path) -> None:
    code = """
import client.live_governor as lg
from client.frame_clock import PresentedFrame
from governors import Prior
gov = lg.LiveGovernor(lg.make_governor("fidelity", Prior(2, 30)))
decisions = [d for i in range(1, 200) if (d := gov.frame(PresentedFrame(i / 30, 33.3, 20.0, 5.0, 13.3)))]
assert len(decisions) >= 5 and gov.ticks[0].obs.frames >= 29, len(decisions)
print("ok", decisions[-1].tier, decisions[-1].cap_fps)
"""
    r = _run(installed, SERVER_SIDE, code, cwd=tmp_path)
    assert r.returncode == 0 and r.stdout.startswith("ok "), r.stderr
    # and the core library needs not even numpy or pydantic
    r = _run(installed, SERVER_SIDE + GOVERNOR_SIDE, "import client.live_governor", cwd=tmp_path)
    assert r.returncode != 0 and "blocked" in r.stderr
