"""Entry point of the `fidelity` console script; each package registers its own subcommands.

The conventions every group follows (one-line errors, exit status 2 on bad input) live in
`contracts.cli`; the dispatcher here is where they are applied. Start-up is paid by every CLI
call, test subprocess and server start: the top-level parser is built from the light declarations
of `fidelity.commands`, and only the group of the command being run is imported and registered
(`build_parser()` with no command registers every group: the docs' CLI reference, the tests)."""

from __future__ import annotations

import argparse
import sys
from collections.abc import Callable, Sequence
from typing import Any

from contracts.cli import EXIT_UNAVAILABLE, EXIT_USAGE, Unavailable, UsageError
from fidelity.commands import COMMANDS, group_of

SubParsers = argparse._SubParsersAction  # type: ignore[type-arg]


def _wire_fleet(fleet: argparse.ArgumentParser) -> None:
    """`fidelity fleet` runs the simulator's open-loop fleet, or with `--server` the closed loop of
    simulated installs as HTTP clients of a running service (`client/`)."""
    from client import cli as client_cli

    client_cli.add_server_options(fleet)
    local = fleet.get_default("func")

    def cmd_fleet(args: argparse.Namespace) -> int:
        return client_cli.cmd_fleet_server(args) if args.server else int(local(args) or 0)

    fleet.set_defaults(func=cmd_fleet)


def _simulator(sub: SubParsers, command: str | None) -> None:
    from simulator import cli as simulator_cli

    fleet = simulator_cli.register(sub)["fleet"]
    if command in (None, "fleet"):  # the client package (httpx) only where `--server` can be given
        _wire_fleet(fleet)


def _service(sub: SubParsers, command: str | None) -> None:
    from service import cli as service_cli

    service_cli.register(sub)


def _demo(sub: SubParsers, command: str | None) -> None:
    from fidelity import demo

    demo.register(sub)


def _dashboard(sub: SubParsers, command: str | None) -> None:
    from service.web import cli as dashboard_cli

    dashboard_cli.register(sub)


def _renderer(sub: SubParsers, command: str | None) -> None:
    from renderer import cli as renderer_cli
    from simulator.fit import cli as fit_cli

    fit_cli.register(renderer_cli.register(sub))  # `workload export` and `workload fit`


def _vfx(sub: SubParsers, command: str | None) -> None:
    from renderer.vfx import cli as vfx_cli

    vfx_cli.register(sub)


def _skin(sub: SubParsers, command: str | None) -> None:
    from renderer import crowd_cli
    from renderer.skinning import cli as skin_cli

    crowd_cli.register(skin_cli.register(sub))  # `skin render`: the crowd


def _shader_stats(sub: SubParsers, command: str | None) -> None:
    from renderer.shader_stats import cli as stats_cli

    stats_cli.register(sub)


def _client(sub: SubParsers, command: str | None) -> None:
    from client import cli as client_cli

    client_cli.register(sub)


# each group of fidelity.commands: the function that imports it and registers its subcommands (all
# of them, or for the one command being run: None for the full parser)
_GROUPS: dict[str, Callable[[SubParsers, str | None], None]] = {
    "simulator": _simulator, "service": _service, "demo": _demo, "dashboard": _dashboard,
    "renderer": _renderer, "vfx": _vfx, "skin": _skin, "shader-stats": _shader_stats, "client": _client,
}


def version() -> str:
    """The installed distribution's version (pyproject.toml is its one source)."""
    from importlib import metadata

    try:
        return metadata.version("fidelity")
    except metadata.PackageNotFoundError:  # run from a source tree that was never installed
        return "unknown (not installed)"


class _Version(argparse._VersionAction):
    """argparse's `--version`, the version looked up only when asked for (it reads the installed
    distribution's metadata: a cost every other call would pay)."""

    def __call__(self, parser: argparse.ArgumentParser, namespace: argparse.Namespace, values: Any,
                 option_string: str | None = None) -> None:
        self.version = f"fidelity {version()}"
        super().__call__(parser, namespace, values, option_string)


def build_parser(command: str | None = None) -> argparse.ArgumentParser:
    """The `fidelity` parser. With no `command`, every group's subcommands with all their
    arguments; with one, that command's group only, the other commands declared by name and help
    (what `fidelity --help` and a mistyped command show is the same either way)."""
    parser = argparse.ArgumentParser(
        prog="fidelity",
        description="Per-GPU quality settings for mobile games: device profiles, a calibrated "
        "GPU/thermal/battery simulator with adaptive quality governors, and the quality service "
        "that serves settings and learns from analytics.",
    )
    parser.add_argument("--version", action=_Version)
    sub = parser.add_subparsers(dest="command", metavar="COMMAND", required=True)
    wanted = group_of(command) if command is not None else None
    for group, commands in COMMANDS:
        if command is None or group == wanted:
            _GROUPS[group](sub, command)
        else:
            for name, help_text in commands:
                sub.add_parser(name, help=help_text)
    return parser


def command_of(argv: Sequence[str]) -> str:
    """The subcommand named in `argv`: the first word that is no option (the top level takes no
    option with a value); '' when there is none (`fidelity`, `fidelity --help`)."""
    for word in argv:
        if not word.startswith("-") or word == "-":
            return word
    return ""


def main(argv: Sequence[str] | None = None) -> int:
    argv = sys.argv[1:] if argv is None else list(argv)
    parser = build_parser(command_of(argv))
    args = parser.parse_args(argv)
    try:
        return int(args.func(args) or 0)
    except UsageError as exc:
        print(f"fidelity {args.command}: error: {exc}", file=sys.stderr)
        return EXIT_USAGE
    except Unavailable as exc:  # no GL context, no shader tools, no browser
        print(f"fidelity {args.command}: {exc}", file=sys.stderr)
        return EXIT_UNAVAILABLE
    except BrokenPipeError:  # `fidelity fleet | head`
        return 0


if __name__ == "__main__":
    sys.exit(main())
