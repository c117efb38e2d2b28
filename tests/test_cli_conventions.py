"""The conventions of the console script across every subcommand, run for real: `--version` and
`python -m fidelity`, `--json` wherever a command reports something (and then nothing but JSON on
stdout and no progress bar, even on a terminal), help text on every option, writes into the package
only when asked and said, no silent folders, caches under the platform cache directory."""

from __future__ import annotations

import argparse
import fcntl
import json
import os
import pty
import re
import struct
import subprocess
import sys
import termios
import threading
from collections.abc import Iterator
from importlib import metadata
from pathlib import Path

import pytest

from fidelity.cli import build_parser, main

FIDELITY = str(Path(sys.executable).with_name("fidelity"))
# what tqdm draws: "label:  40%|####      | 4/10 [...]" (the `|` after the percentage), redrawn after "\r"
BAR = re.compile(r"\d+%\||\r")
# commands whose only job is to keep running, not to report
NO_REPORT = {("serve",)}


def leaf_commands(parser: argparse.ArgumentParser,
                  path: tuple[str, ...] = ()) -> Iterator[tuple[tuple[str, ...], argparse.ArgumentParser]]:
    subs = [a for a in parser._actions if isinstance(a, argparse._SubParsersAction)]
    if not subs:
        yield path, parser
        return
    for name, sub in subs[0].choices.items():
        yield from leaf_commands(sub, (*path, name))


def options(parser: argparse.ArgumentParser) -> list[argparse.Action]:
    return [a for a in parser._actions if not isinstance(a, argparse._HelpAction)]


def test_version_and_python_dash_m() -> None:
    want = f"fidelity {metadata.version('fidelity')}"
    for cmd in ([FIDELITY], [sys.executable, "-m", "fidelity"]):
        r = subprocess.run([*cmd, "--version"], capture_output=True, text=True, timeout=60)
        assert r.returncode == 0 and r.stdout.strip() == want
    r = subprocess.run([sys.executable, "-m", "fidelity", "simulte"], capture_output=True, text=True)
    assert r.returncode == 2 and "usage: fidelity" in r.stderr and "Traceback" not in r.stderr


def test_every_reporting_command_has_json_and_every_option_has_help() -> None:
    leaves = dict(leaf_commands(build_parser()))
    assert len(leaves) >= 15 and ("db", "upgrade") in leaves and ("vfx", "bake") in leaves
    no_json = [" ".join(k) for k, p in leaves.items()
               if k not in NO_REPORT and not any("--json" in a.option_strings for a in options(p))]
    assert not no_json, f"reporting commands without --json: {no_json}"
    no_help = [f"{' '.join(k)} {a.option_strings or a.dest}" for k, p in leaves.items()
               for a in options(p) if not (a.help or "").strip()]
    assert not no_help, f"options without help text: {no_help}"


@pytest.mark.parametrize("command", [("serve",), ("demo",), ("settings", "seed")])
def test_options_of_the_service_commands_state_their_defaults(command: tuple[str, ...]) -> None:
    parser = dict(leaf_commands(build_parser()))[command]
    for a in options(parser):
        if a.default not in (None, False):
            shown = f"{a.default:g}" if isinstance(a.default, float) else str(a.default)
            assert f"default {shown}" in a.help, (command, a.dest, a.help)
        elif a.default is None:  # an option whose default comes from elsewhere says from where
            assert "default" in a.help, (command, a.dest)


# -- --json through a pipe, and on a terminal ----------------------------------------------------------
def _json_commands(tmp: Path) -> list[list[str]]:
    db = f"sqlite:///{tmp / 'conv.sqlite3'}"
    return [
        ["fleet", "--devices", "adreno-330,adreno-740", "--minutes", "3", "--json"],  # fraction_progress
        ["simulate", "--device", "adreno-530", "--minutes", "10", "--json"],
        ["vfx", "bake", "--frames", "3", "--size", "16", "--out", str(tmp / "vfx"), "--json"],  # progress
        ["skin", "bake", "--report", "--json"],  # progress_bar
        ["db", "upgrade", "--database-url", db, "--json"],
        ["settings", "seed", "--database-url", db, "--json"],
    ]


def test_json_through_a_pipe_is_only_json_and_no_bar(tmp_path: Path) -> None:
    for cmd in _json_commands(tmp_path):
        r = subprocess.run([FIDELITY, *cmd], capture_output=True, text=True, timeout=300)
        assert r.returncode == 0, (cmd, r.stderr)
        json.loads(r.stdout)  # the whole of stdout is one document
        assert not BAR.search(r.stdout) and not BAR.search(r.stderr), (cmd, r.stderr[-300:])


def _on_a_terminal(cmd: list[str]) -> tuple[int, str, str]:
    """Run with stderr on a pseudo-terminal (where tqdm draws), stdout on a pipe."""
    master, slave = pty.openpty()
    # a new pty is 0 columns wide, and tqdm draws a bar of that width: give it a terminal's size
    fcntl.ioctl(slave, termios.TIOCSWINSZ, struct.pack("HHHH", 24, 100, 0, 0))
    proc = subprocess.Popen([FIDELITY, *cmd], stdin=subprocess.DEVNULL, stdout=subprocess.PIPE, stderr=slave)
    os.close(slave)
    chunks: list[bytes] = []

    def drain() -> None:
        while True:
            try:
                data = os.read(master, 4096)
            except OSError:  # EIO: the child closed its end
                return
            if not data:
                return
            chunks.append(data)

    reader = threading.Thread(target=drain, daemon=True)
    reader.start()
    out, _ = proc.communicate(timeout=300)
    reader.join(10)
    os.close(master)
    return proc.returncode, out.decode(), b"".join(chunks).decode(errors="replace")


@pytest.mark.parametrize("index", [0, 2, 3])  # one command per progress helper
def test_json_on_a_terminal_draws_no_bar_and_text_mode_does(tmp_path: Path, index: int) -> None:
    cmd = _json_commands(tmp_path)[index]
    rc, out, err = _on_a_terminal(cmd)
    assert rc == 0, err
    json.loads(out)
    assert not BAR.search(err), err[-300:]
    rc, out, err = _on_a_terminal([c for c in cmd if c != "--json"])
    assert rc == 0 and BAR.search(err), f"no bar on a terminal without --json: {err[-300:]!r}"
    assert not BAR.search(out)  # the bar is on stderr only


def test_service_commands_report_as_json(tmp_path: Path) -> None:
    db = f"sqlite:///{tmp_path / 'svc.sqlite3'}"

    def fidelity(*args: str) -> dict:
        r = subprocess.run([FIDELITY, *args], capture_output=True, text=True, timeout=300)
        assert r.returncode == 0, r.stderr
        return json.loads(r.stdout)

    from alembic.script import ScriptDirectory

    from service.db import alembic_config

    up = fidelity("db", "upgrade", "--database-url", db, "--json")
    head = ScriptDirectory.from_config(alembic_config(db)).get_current_head()
    assert up == {"database": db, "revision": head} and head
    first = fidelity("settings", "seed", "--database-url", db, "--json")
    assert first["written"] == len(first["seeds"]) >= 30 and first["kept"] == 0
    assert {"profile": "generic-gles3-low", "tier": "very-low", "target_fps": 30} in first["seeds"]
    again = fidelity("settings", "seed", "--database-url", db, "--json")
    assert again["written"] == 0 and again["kept"] == len(first["seeds"])
    demo = fidelity("demo", "--story", "fleet", "--rounds", "1", "--installs", "1", "--minutes", "2",
                    "--out", str(tmp_path / "d"), "--json")
    assert demo["totals"]["sessions"] == demo["gpus"] * demo["installs"] * demo["rounds"] > 30
    assert len(demo["misseeded"]) == 2 and Path(demo["dashboard"]).is_file()
    assert all(len(rows) == 1 for rows in demo["per_gpu"].values())


def test_database_passwords_are_not_printed() -> None:
    from service.cli import shown_url

    shown = shown_url("postgresql+psycopg://fidelity:s3cret@db:5432/fidelity")
    assert "s3cret" not in shown and shown.startswith("postgresql+psycopg://fidelity:") and "@db:5432" in shown
    assert shown_url("sqlite:///x.sqlite3") == "sqlite:///x.sqlite3"


# -- files: no silent folders, writes into the package only when asked ------------------------------
def test_plot_into_a_missing_folder_is_a_usage_error(tmp_path: Path) -> None:
    missing = tmp_path / "no" / "such"
    r = subprocess.run([FIDELITY, "simulate", "--device", "adreno-530", "--minutes", "1", "--plot",
                        str(missing / "p.png")], capture_output=True, text=True, timeout=120)
    assert r.returncode == 2 and "does not exist" in r.stderr and "Traceback" not in r.stderr
    assert len(r.stderr.strip().splitlines()) == 1
    assert not (tmp_path / "no").exists()


def test_bad_service_options_are_usage_errors(tmp_path: Path) -> None:
    for args, needle in ((("serve", "--log-level", "loud"), "invalid choice"),
                         (("serve", "--workers", "0"), "--workers"),
                         (("demo", "--rounds", "0", "--out", str(tmp_path)), "--rounds"),
                         (("settings", "seed", "--seed", "x"), "--seed")):
        r = subprocess.run([FIDELITY, *args], capture_output=True, text=True, timeout=60)
        assert r.returncode == 2 and needle in r.stderr and "Traceback" not in r.stderr, (args, r.stderr)
    # a story that cannot be set up on this game: one line on stderr, nothing in the JSON stream
    r = subprocess.run([FIDELITY, "demo", "--pixel-work", "0.01", "--out", str(tmp_path), "--json"],
                       capture_output=True, text=True, timeout=120)
    assert r.returncode == 2 and r.stdout == "" and len(r.stderr.strip().splitlines()) == 1, r.stderr
    assert "--pixel-work 0.01" in r.stderr


def _package_files(profiles: Path) -> dict[Path, bytes]:
    from simulator.cost_model import CALIBRATION_FILE

    return {p: p.read_bytes() for p in [CALIBRATION_FILE, *profiles.glob("*.toml")]}


def test_calibrate_writes_only_with_write_and_says_what(profiles_copy: Path, tmp_path: Path,
                                                        monkeypatch: pytest.MonkeyPatch,
                                                        capsys: pytest.CaptureFixture[str]) -> None:
    import simulator.calibrate_job as job
    import simulator.cost_model as cm

    # calibrate --report alone: the real fit (leave-one-out too), and not one byte written
    before = _package_files(profiles_copy)
    assert main(["calibrate", "--report"]) == 0
    out = capsys.readouterr().out
    assert "fitting points" in out and "every published row" in out and "nothing written" in out
    assert _package_files(profiles_copy) == before

    # --write: the global parameters and every profile, into copies; the changed files are listed
    params = tmp_path / "calibration.toml"
    params.write_bytes(cm.CALIBRATION_FILE.read_bytes())
    monkeypatch.setattr(cm, "CALIBRATION_FILE", params)
    monkeypatch.setattr(job, "save_params", lambda p, r: cm.save_params(p, r, params))
    real = job.calibrate
    monkeypatch.setattr(job, "calibrate", lambda profiles, loo: real(profiles, loo=False))  # 50x faster
    target = profiles_copy / "adreno-530.toml"
    target.write_text(target.read_text().split("[calibration]")[0])
    assert main(["calibrate", "--write", "--json"]) == 0
    doc = json.loads(capsys.readouterr().out)
    assert doc["written"] is True and str(target) in doc["files_changed"]
    assert "[calibration]" in target.read_text()
    assert main(["calibrate", "--write"]) == 0
    assert f"written: {params}" in capsys.readouterr().out


# -- caches ------------------------------------------------------------------------------------------
def test_caches_live_in_the_platform_cache_directory(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    from contracts.cache import user_cache_dir
    from renderer import lightmap
    from renderer.shader_stats import compile as shader_compile

    monkeypatch.delenv("FIDELITY_LIGHTMAP_CACHE", raising=False)
    monkeypatch.delenv("FIDELITY_SHADER_CACHE", raising=False)
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path))
    assert user_cache_dir("x") == tmp_path / "fidelity" / "x"
    assert lightmap._cache_file("{}").parent == tmp_path / "fidelity" / "lightmap"  # type: ignore[union-attr]
    assert shader_compile._cache_dir() == tmp_path / "fidelity" / "shader-stats"
    monkeypatch.setenv("XDG_CACHE_HOME", "relative/cache")  # the XDG spec: ignore a relative path
    monkeypatch.setenv("HOME", str(tmp_path / "home"))
    if sys.platform.startswith("linux"):
        assert user_cache_dir("x") == tmp_path / "home" / ".cache" / "fidelity" / "x"
    assert user_cache_dir("x").is_absolute()
