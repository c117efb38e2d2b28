"""Start-up of the console script: the top-level parser comes from the light declarations of
`fidelity.commands` and only the group of the command run is imported. What that buys is timed by
bench/cli_startup.py; here, what could silently break: a declaration that drifted from its group,
a lazily built parser that differs from the full one, a heavy import that came back."""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
from collections.abc import Iterator
from pathlib import Path

import pytest

from contracts.cli import EXIT_UNAVAILABLE, Unavailable
from fidelity import cli
from fidelity.commands import COMMANDS, group_of

FIDELITY = str(Path(sys.executable).with_name("fidelity"))
NAMES = [name for _, commands in COMMANDS for name, _ in commands]
# what no light path may import: the renderer's GL, the service's web stack and database, the
# simulator's numerics, the client's HTTP library
HEAVY = ("numpy", "scipy", "numba", "fastapi", "starlette", "sqlalchemy", "moderngl", "httpx", "simulator.run")


def helps(parser: argparse.ArgumentParser, path: tuple[str, ...] = ()) -> Iterator[tuple[tuple[str, ...], str]]:
    """Every (sub)parser's help text, by its command path."""
    yield path, parser.format_help()
    for action in parser._actions:
        if isinstance(action, argparse._SubParsersAction):
            for name, sub in action.choices.items():
                yield from helps(sub, (*path, name))


def subcommands(parser: argparse.ArgumentParser) -> list[tuple[str, str | None]]:
    (action,) = [a for a in parser._actions if isinstance(a, argparse._SubParsersAction)]
    return [(c.dest, c.help) for c in action._choices_actions]


def test_the_declarations_are_the_groups_commands_in_order() -> None:
    declared = [(name, text) for _, commands in COMMANDS for name, text in commands]
    assert subcommands(cli.build_parser()) == declared
    assert len(set(NAMES)) == len(NAMES)
    assert group_of("devices") == "simulator" and group_of("simulte") is None


FULL = dict(helps(cli.build_parser()))


@pytest.mark.parametrize("command", NAMES)
def test_a_lazily_built_parser_helps_as_the_full_one(command: str) -> None:
    lazy = dict(helps(cli.build_parser(command)))
    assert lazy[()] == FULL[()]  # `fidelity --help` and the list of commands
    own = {path: text for path, text in lazy.items() if path[:1] == (command,)}
    assert own == {path: text for path, text in FULL.items() if path[:1] == (command,)}
    assert len(own) >= 1


@pytest.mark.parametrize(("argv", "command"), [
    (["devices", "--match", "x"], "devices"), (["--version"], ""), ([], ""), (["-h"], ""),
    (["--", "fleet"], "fleet"), (["simulte"], "simulte"),
])
def test_the_command_is_the_first_word_that_is_no_option(argv: list[str], command: str) -> None:
    assert cli.command_of(argv) == command


def _imported(code: str) -> dict[str, bool]:
    probe = (f"import sys, io, contextlib\n{code}\n"
             f"print(__import__('json').dumps({{m: m in sys.modules for m in {HEAVY!r}}}))")
    r = subprocess.run([sys.executable, "-c", probe], capture_output=True, text=True, timeout=120)
    assert r.returncode == 0, r.stderr
    return json.loads(r.stdout.splitlines()[-1])


@pytest.mark.parametrize("code", [
    "import fidelity.cli",
    "from fidelity.cli import main\ntry:\n    main(['--version'])\nexcept SystemExit:\n    pass",
    "from fidelity.cli import main\nwith contextlib.redirect_stdout(io.StringIO()):\n"
    "    assert main(['devices', '--match', 'Adreno (TM) 330']) == 0",
])
def test_light_paths_import_nothing_heavy(code: str) -> None:
    assert not any(_imported(code).values()), _imported(code)


def test_the_probe_sees_a_heavy_import() -> None:
    # the check above could pass by never seeing anything: the full parser imports the heavy groups
    got = _imported("from fidelity.cli import build_parser\nbuild_parser()")
    assert got["numpy"] and got["httpx"]


def test_version_and_help_from_the_console_script() -> None:
    r = subprocess.run([FIDELITY, "--version"], capture_output=True, text=True, timeout=120)
    assert r.returncode == 0 and r.stdout.startswith("fidelity ") and r.stdout.strip() != "fidelity"
    r = subprocess.run([FIDELITY, "--help"], capture_output=True, text=True, timeout=120)
    assert r.returncode == 0 and r.stdout == FULL[()]


def test_a_missing_capability_of_any_room_is_one_line_and_exit_1(capsys: pytest.CaptureFixture[str],
                                                                 monkeypatch: pytest.MonkeyPatch) -> None:
    from renderer.shader_stats.tools import ShaderToolsMissing
    from service.web.browser import BrowserUnavailable

    assert issubclass(ShaderToolsMissing, Unavailable) and issubclass(BrowserUnavailable, Unavailable)
    parser = cli.build_parser("tiers")

    def no_tools(_: argparse.Namespace) -> int:
        raise ShaderToolsMissing("glslangValidator not found")

    (action,) = [a for a in parser._actions if isinstance(a, argparse._SubParsersAction)]
    action.choices["tiers"].set_defaults(func=no_tools)
    monkeypatch.setattr(cli, "build_parser", lambda command=None: parser)
    assert cli.main(["tiers"]) == EXIT_UNAVAILABLE
    assert capsys.readouterr().err == "fidelity tiers: glslangValidator not found\n"
