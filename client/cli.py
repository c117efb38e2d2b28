"""`fidelity fleet --server URL`: the simulated fleet as HTTP clients of a running service."""

from __future__ import annotations

import argparse
import json
import os
from dataclasses import asdict

from contracts.cli import UsageError


def add_server_options(fleet: argparse.ArgumentParser) -> None:
    fleet.add_argument("--server", default=None,
                       help="closed loop: devices fetch settings from and report to this server")
    fleet.add_argument("--rounds", type=int, default=3, help="with --server: rounds of sessions (default 3)")
    fleet.add_argument("--installs", type=int, default=4, help="with --server: installs per GPU (default 4)")
    fleet.add_argument("--api-key", default=None, help="ingest key (or FIDELITY_API_KEY)")
    fleet.add_argument("--admin-token", default=None,
                       help="admin token to recompute between rounds (or FIDELITY_ADMIN_TOKEN)")


def _quiet(_: str) -> None:
    """--json: the rounds' narrative is left out, stdout carries the one document."""


def cmd_fleet_server(args: argparse.Namespace) -> int:
    import httpx

    from client.fleet import format_table, run_loop
    from simulator.cli import resolve_devices

    key = args.api_key or os.environ.get("FIDELITY_API_KEY", "")
    if not key:
        raise UsageError("--server needs an ingest key: --api-key or FIDELITY_API_KEY")
    token = args.admin_token or os.environ.get("FIDELITY_ADMIN_TOKEN") or None
    profiles = resolve_devices(args.devices)
    if args.rounds < 1 or args.installs < 1:
        raise UsageError("--rounds and --installs must be at least 1")
    try:
        table = run_loop(args.server, profiles, args.rounds, args.installs, args.minutes,
                         args.seed, key, token, log=_quiet if args.json else print)
    except httpx.HTTPError as exc:  # network or HTTP errors: one line, not a traceback
        raise UsageError(f"server {args.server}: {exc}") from exc
    if args.json:
        print(json.dumps({gpu: [asdict(r) for r in rows] for gpu, rows in table.items()}, indent=2))
    else:
        print(format_table(table))
    return 0
