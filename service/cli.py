"""Subcommands of the service: serve, db upgrade, settings seed, demo, and `fleet --server`."""

from __future__ import annotations

import argparse
import json
import os
import secrets
import socket
import sys
import threading
import time
from pathlib import Path

from simulator.cli import UsageError, resolve_devices


def _database_url(args: argparse.Namespace) -> str:
    from service.config import ServiceSettings

    return args.database_url or ServiceSettings().database_url


def cmd_serve(args: argparse.Namespace) -> int:
    import uvicorn

    from service.config import ServiceSettings
    from service.db import upgrade

    if args.database_url:
        os.environ["FIDELITY_DATABASE_URL"] = args.database_url
    cfg = ServiceSettings()
    upgrade(cfg.database_url)
    if not cfg.api_keys:
        print("fidelity serve: ingest is disabled until keys are configured: "
              "export FIDELITY_API_KEYS=key1,key2", file=sys.stderr)
    if not cfg.admin_token:
        print("fidelity serve: admin endpoints are disabled: export FIDELITY_ADMIN_TOKEN=...",
              file=sys.stderr)
    print(f"fidelity serve: http://{args.host}:{args.port}/docs  database {cfg.database_url}",
          file=sys.stderr)
    uvicorn.run("service.app:create_app", factory=True, host=args.host, port=args.port,
                workers=args.workers, log_level=args.log_level)
    return 0


def cmd_db_upgrade(args: argparse.Namespace) -> int:
    from service.db import upgrade

    url = _database_url(args)
    upgrade(url)
    print(f"database at head: {url}")
    return 0


def cmd_settings_seed(args: argparse.Namespace) -> int:
    from service.db import make_engine, session_factory, upgrade
    from service.seed import simulate_seeds, write_seeds

    url = _database_url(args)
    upgrade(url)
    seeds = simulate_seeds(args.minutes, args.seed)
    factory = session_factory(make_engine(url))
    with factory() as s, s.begin():
        n = write_seeds(s, seeds, force=args.force)
    print(f"seeded {n} of {len(seeds)} GPUs ({len(seeds) - n} kept their current settings)")
    return 0


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


class BackgroundServer:
    """A real uvicorn server on loopback, in a thread of this process."""

    def __init__(self, app: object, port: int) -> None:
        import uvicorn

        self.server = uvicorn.Server(uvicorn.Config(app, host="127.0.0.1", port=port,  # type: ignore[arg-type]
                                                    log_level="warning", lifespan="on"))
        self.thread = threading.Thread(target=self.server.run, daemon=True)
        self.url = f"http://127.0.0.1:{port}"

    def __enter__(self) -> BackgroundServer:
        self.thread.start()
        deadline = time.monotonic() + 30
        while not self.server.started:
            if time.monotonic() > deadline or not self.thread.is_alive():
                raise RuntimeError("the background server did not start")
            time.sleep(0.05)
        return self

    def __exit__(self, *exc: object) -> None:
        self.server.should_exit = True
        self.thread.join(timeout=30)


def cmd_demo(args: argparse.Namespace) -> int:
    import httpx

    from device_profiles import load_profiles
    from device_profiles.store import DEFAULT_ID
    from service import store
    from service.app import create_app
    from service.config import ServiceSettings
    from service.db import make_engine, session_factory, upgrade
    from service.loop import format_table, run_loop
    from service.seed import simulate_seeds, write_seeds
    from service.tables import GpuSettings
    from simulator.workload import game_workload

    t0 = time.monotonic()
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    db = out / "demo.sqlite3"
    for suffix in ("", "-wal", "-shm"):
        Path(f"{db}{suffix}").unlink(missing_ok=True)
    url = f"sqlite:///{db}"
    upgrade(url)
    print(f"1. database {db} (SQLite, migrated to head)")
    seeds = simulate_seeds(minutes=20.0, seed=args.seed)
    factory = session_factory(make_engine(url))
    tiers = [t.name for t in game_workload().tiers]
    with factory() as s, s.begin():
        write_seeds(s, seeds, force=True)
        # two GPUs deliberately seeded two tiers off (too high where the ladder allows it, else too
        # low), to show the loop correcting them
        wrong = [sd for sd in seeds if sd.profile_id != DEFAULT_ID][: args.misseed]
        for sd in wrong:
            i = tiers.index(sd.tier)
            off = 2 if i + 2 < len(tiers) else -2
            store.change(s, sd.profile_id, tiers[i + off], sd.target_fps, "seed",
                         f"demo: deliberately seeded two tiers too {'high' if off > 0 else 'low'}")
        seeded = {r.profile_id: r.tier for r in s.query(GpuSettings)}
    print(f"2. seeded {len(seeds)} GPUs from the simulator; mis-seeded on purpose: "
          + ", ".join(f"{sd.profile_id} ({sd.tier} -> {seeded[sd.profile_id]})" for sd in wrong))

    key, token = secrets.token_urlsafe(24), secrets.token_urlsafe(24)
    cfg = ServiceSettings(database_url=url, api_keys=[key], admin_token=token,
                          policy_min_sessions=args.installs, policy_cooldown_s=0,
                          recompute_interval_s=0)
    # every GPU that can run the game, and the installs whose GPU no profile knows: they get the
    # conservative default (seeded very-low) and show what the policy makes of it
    profiles = [p for p in load_profiles() if p.id != DEFAULT_ID and p.supported]
    profiles.append(next(p for p in load_profiles() if p.id == DEFAULT_ID))
    with BackgroundServer(create_app(cfg), _free_port()) as srv:
        print(f"3. server on {srv.url} (docs at {srv.url}/docs); {len(profiles)} GPUs x "
              f"{args.installs} installs x {args.rounds} rounds of {args.minutes:g} simulated min")
        table = run_loop(srv.url, profiles, args.rounds, args.installs, args.minutes, args.seed,
                         key, token)
        dash = httpx.get(f"{srv.url}/v1/dashboard", timeout=30).json()
    print("\n4. per GPU and round: tier served, on-target %, battery drain %/h")
    print(format_table(table))
    path = out / "dashboard.json"
    path.write_text(json.dumps(dash, indent=2))
    t = dash["totals"]
    changed = [g for g in dash["gpus"] if len(g["changes"]) > 1]
    print(f"\n5. dashboard: {t['sessions']} sessions from {t['devices']} devices on {t['gpus']} GPUs, "
          f"{t['on_target_pct']} % on target; written to {path}")
    for g in changed:
        print(f"   {g['profile']}: now {g['tier']} (v{g['settings_version']}); "
              + "; ".join(c["reason"] for c in g["changes"][1:]))
    print(f"done in {time.monotonic() - t0:.0f} s; server stopped")
    return 0


def cmd_fleet_server(args: argparse.Namespace) -> int:
    from service.loop import format_table, run_loop

    key = args.api_key or os.environ.get("FIDELITY_API_KEY", "")
    if not key:
        raise UsageError("--server needs an ingest key: --api-key or FIDELITY_API_KEY")
    token = args.admin_token or os.environ.get("FIDELITY_ADMIN_TOKEN") or None
    profiles = resolve_devices(args.devices)
    if args.rounds < 1 or args.installs < 1:
        raise UsageError("--rounds and --installs must be at least 1")
    try:
        table = run_loop(args.server, profiles, args.rounds, args.installs, args.minutes,
                         args.seed, key, token)
    except Exception as exc:  # network or HTTP errors: one line, not a traceback
        import httpx

        if isinstance(exc, httpx.HTTPError):
            raise UsageError(f"server {args.server}: {exc}") from exc
        raise
    print(format_table(table))
    return 0


def register(sub: argparse._SubParsersAction, parsers: dict[str, argparse.ArgumentParser]) -> None:  # type: ignore[type-arg]
    p = sub.add_parser("serve", help="run the quality service (uvicorn)")
    p.add_argument("--host", default="127.0.0.1")
    p.add_argument("--port", type=int, default=8000)
    p.add_argument("--database-url", default=None, help="default: FIDELITY_DATABASE_URL or SQLite")
    p.add_argument("--workers", type=int, default=1)
    p.add_argument("--log-level", default="info")
    p.set_defaults(func=cmd_serve)

    p = sub.add_parser("db", help="database maintenance")
    dbsub = p.add_subparsers(dest="db_command", metavar="ACTION", required=True)
    up = dbsub.add_parser("upgrade", help="apply the schema migrations (Alembic) up to head")
    up.add_argument("--database-url", default=None)
    up.set_defaults(func=cmd_db_upgrade)

    p = sub.add_parser("settings", help="per-GPU settings")
    ssub = p.add_subparsers(dest="settings_command", metavar="ACTION", required=True)
    seed = ssub.add_parser("seed", help="initial settings for every known GPU, from the simulator")
    seed.add_argument("--database-url", default=None)
    seed.add_argument("--minutes", type=float, default=20.0)
    seed.add_argument("--seed", type=int, default=0)
    seed.add_argument("--force", action="store_true", help="overwrite what the policy learned")
    seed.set_defaults(func=cmd_settings_seed)

    p = sub.add_parser("demo", help="end-to-end: server, seeding, a closed-loop fleet, dashboard")
    p.add_argument("--rounds", type=int, default=4)
    p.add_argument("--installs", type=int, default=4, help="installs per GPU per round")
    p.add_argument("--minutes", type=float, default=15.0, help="simulated minutes per session")
    p.add_argument("--misseed", type=int, default=2,
                   help="GPUs seeded two tiers off (too high, or too low at the top)")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--out", default="out", help="folder for the database and dashboard.json")
    p.set_defaults(func=cmd_demo)

    fleet = parsers["fleet"]
    fleet.add_argument("--server", default=None,
                       help="closed loop: devices fetch settings from and report to this server")
    fleet.add_argument("--rounds", type=int, default=3)
    fleet.add_argument("--installs", type=int, default=4)
    fleet.add_argument("--api-key", default=None, help="ingest key (or FIDELITY_API_KEY)")
    fleet.add_argument("--admin-token", default=None,
                       help="admin token to recompute between rounds (or FIDELITY_ADMIN_TOKEN)")
    local = fleet.get_default("func")

    def dispatch(args: argparse.Namespace) -> int:
        return cmd_fleet_server(args) if args.server else int(local(args) or 0)

    fleet.set_defaults(func=dispatch)
