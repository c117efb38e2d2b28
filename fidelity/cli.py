"""Entry point of the `fidelity` console script; each package registers its own subcommands."""

from __future__ import annotations

import argparse
import sys
from collections.abc import Sequence

from renderer import cli as renderer_cli
from renderer.context import RendererUnavailable
from renderer.shader_stats import cli as stats_cli
from renderer.shader_stats.tools import ShaderToolsMissing
from renderer.skinning import cli as skin_cli
from renderer.vfx import cli as vfx_cli
from service import cli as service_cli
from simulator import cli as simulator_cli


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="fidelity",
        description="Per-GPU quality settings for mobile games: device profiles, a calibrated "
        "GPU/thermal/battery simulator with adaptive quality governors, and the quality service "
        "that serves settings and learns from analytics.",
    )
    sub = parser.add_subparsers(dest="command", metavar="COMMAND", required=True)
    parsers = simulator_cli.register(sub)
    service_cli.register(sub, parsers)
    renderer_cli.register(sub)
    vfx_cli.register(sub)
    skin_cli.register(sub)
    stats_cli.register(sub)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        return int(args.func(args) or 0)
    except (simulator_cli.UsageError, renderer_cli.UsageError, vfx_cli.UsageError, skin_cli.UsageError,
            stats_cli.UsageError) as exc:
        print(f"fidelity {args.command}: error: {exc}", file=sys.stderr)
        return 2
    except (RendererUnavailable, ShaderToolsMissing) as exc:
        print(f"fidelity {args.command}: {exc}", file=sys.stderr)
        return 1
    except BrokenPipeError:  # `fidelity fleet | head`
        return 0


if __name__ == "__main__":
    sys.exit(main())
