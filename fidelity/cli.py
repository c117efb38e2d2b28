"""Entry point of the `fidelity` console script; each package registers its own subcommands.

The conventions every group follows (one-line errors, exit status 2 on bad input) live in
`contracts.cli`; the dispatcher here is where they are applied."""

from __future__ import annotations

import argparse
import sys
from collections.abc import Sequence
from importlib import metadata

from client import cli as client_cli
from contracts.cli import EXIT_UNAVAILABLE, EXIT_USAGE, UsageError
from fidelity import demo
from renderer import cli as renderer_cli
from renderer import crowd_cli
from renderer.context import RendererUnavailable
from renderer.shader_stats import cli as stats_cli
from renderer.shader_stats.tools import ShaderToolsMissing
from renderer.skinning import cli as skin_cli
from renderer.vfx import cli as vfx_cli
from service import cli as service_cli
from service.web import cli as dashboard_cli
from service.web.browser import BrowserUnavailable
from simulator import cli as simulator_cli
from simulator.fit import cli as fit_cli


def _wire_fleet(fleet: argparse.ArgumentParser) -> None:
    """`fidelity fleet` runs the simulator's open-loop fleet, or with `--server` the closed loop of
    simulated installs as HTTP clients of a running service (`client/`)."""
    client_cli.add_server_options(fleet)
    local = fleet.get_default("func")

    def cmd_fleet(args: argparse.Namespace) -> int:
        return client_cli.cmd_fleet_server(args) if args.server else int(local(args) or 0)

    fleet.set_defaults(func=cmd_fleet)


def version() -> str:
    """The installed distribution's version (pyproject.toml is its one source)."""
    try:
        return metadata.version("fidelity")
    except metadata.PackageNotFoundError:  # run from a source tree that was never installed
        return "unknown (not installed)"


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="fidelity",
        description="Per-GPU quality settings for mobile games: device profiles, a calibrated "
        "GPU/thermal/battery simulator with adaptive quality governors, and the quality service "
        "that serves settings and learns from analytics.",
    )
    parser.add_argument("--version", action="version", version=f"fidelity {version()}")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND", required=True)
    parsers = simulator_cli.register(sub)
    _wire_fleet(parsers["fleet"])
    service_cli.register(sub)
    demo.register(sub)
    dashboard_cli.register(sub)
    fit_cli.register(renderer_cli.register(sub))  # `workload export` and `workload fit`
    vfx_cli.register(sub)
    crowd_cli.register(skin_cli.register(sub))
    stats_cli.register(sub)
    client_cli.register(sub)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        return int(args.func(args) or 0)
    except UsageError as exc:
        print(f"fidelity {args.command}: error: {exc}", file=sys.stderr)
        return EXIT_USAGE
    except (RendererUnavailable, ShaderToolsMissing, BrowserUnavailable) as exc:
        print(f"fidelity {args.command}: {exc}", file=sys.stderr)
        return EXIT_UNAVAILABLE
    except BrokenPipeError:  # `fidelity fleet | head`
        return 0


if __name__ == "__main__":
    sys.exit(main())
