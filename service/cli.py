"""Subcommands of the service: serve, db upgrade, settings seed, and the end-to-end demo (the service
on SQLite driven by the client-side fleet of `client.fleet`)."""

from __future__ import annotations

import argparse
import json
import os
import socket
import sys
import threading
import time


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
    from service.http_protocol import IMPORT_PATH

    uvicorn.run("service.app:create_app", factory=True, host=args.host, port=args.port,
                workers=args.workers, log_level=args.log_level, http=IMPORT_PATH)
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


def cmd_db_maintain(args: argparse.Namespace) -> int:
    from service.config import ServiceSettings
    from service.db import make_engine, session_factory, upgrade
    from service.retention import maintain

    url = _database_url(args)
    upgrade(url)
    cfg = ServiceSettings(database_url=url)
    engine = make_engine(url)
    try:
        r = maintain(engine, session_factory(engine), cfg)
    finally:
        engine.dispose()
    out = {"created_partitions": [str(d) for d in r.created], "dropped_partitions": [str(d) for d in r.dropped],
           "deleted_rows": r.deleted_rows, "expired_installs": r.expired_installs,
           "kept_from": str(r.cutoff)}
    if args.json:
        print(json.dumps(out))
    else:
        print(f"raw reports kept from {r.cutoff} ({cfg.raw_retention_days} days); partitions created: "
              f"{len(r.created)}, dropped: {len(r.dropped)}; rows deleted: {r.deleted_rows}; "
              f"installs withdrawn from the evidence: {r.expired_installs}")
    return 0


def cmd_analytics_rebuild(args: argparse.Namespace) -> int:
    from service.config import ServiceSettings
    from service.db import make_engine, session_factory, upgrade
    from service.ladder import TierLadder
    from service.rollups import rebuild
    from simulator.workload import game_workload

    url = _database_url(args)
    upgrade(url)
    cfg = ServiceSettings(database_url=url)
    engine = make_engine(url)
    t0 = time.monotonic()
    try:
        with session_factory(engine)() as s, s.begin():
            r = rebuild(s, TierLadder.from_workload(game_workload()), cfg, chunk=args.chunk)
    finally:
        engine.dispose()
    took = time.monotonic() - t0
    if args.json:
        print(json.dumps({"days": r.days, "reports": r.reports, "seconds": round(took, 2)}))
    else:
        print(f"rollups and evidence rebuilt from {r.reports:,} raw reports over {r.days} days "
              f"in {took:.1f} s")
    return 0


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


class BackgroundServer:
    """A real uvicorn server on loopback, in a thread of this process."""

    def __init__(self, app: object, port: int) -> None:
        import uvicorn

        from service.http_protocol import GuardedHttpToolsProtocol

        self.server = uvicorn.Server(uvicorn.Config(app, host="127.0.0.1", port=port,  # type: ignore[arg-type]
                                                    log_level="warning", lifespan="on",
                                                    http=GuardedHttpToolsProtocol))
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
    from service.rollouts.demo import run

    return run(args)


def register(sub: argparse._SubParsersAction) -> None:  # type: ignore[type-arg]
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

    mt = dbsub.add_parser("maintain", help="partitions ahead (PostgreSQL) and retention of raw reports "
                          "(FIDELITY_RAW_RETENTION_DAYS); the server also does it hourly")
    mt.add_argument("--database-url", default=None, help="default: FIDELITY_DATABASE_URL or SQLite")
    mt.add_argument("--json", action="store_true", help="print the result as JSON")
    mt.set_defaults(func=cmd_db_maintain)

    p = sub.add_parser("analytics", help="analytics maintenance")
    asub = p.add_subparsers(dest="analytics_command", metavar="ACTION", required=True)
    rb = asub.add_parser("rebuild", help="recompute the rollups and the policy's evidence from the raw "
                         "reports kept (the ingest code path; rollups of older days are kept)")
    rb.add_argument("--database-url", default=None, help="default: FIDELITY_DATABASE_URL or SQLite")
    rb.add_argument("--chunk", type=int, default=20000, help="raw rows read at a time (default 20000)")
    rb.add_argument("--json", action="store_true", help="print the result as JSON")
    rb.set_defaults(func=cmd_analytics_rebuild)

    p = sub.add_parser("settings", help="per-GPU settings")
    ssub = p.add_subparsers(dest="settings_command", metavar="ACTION", required=True)
    seed = ssub.add_parser("seed", help="initial settings for every known GPU, from the simulator")
    seed.add_argument("--database-url", default=None)
    seed.add_argument("--minutes", type=float, default=20.0)
    seed.add_argument("--seed", type=int, default=0)
    seed.add_argument("--force", action="store_true", help="overwrite what the policy learned")
    seed.set_defaults(func=cmd_settings_seed)

    p = sub.add_parser("demo", help="end-to-end: server, seeding, a closed-loop fleet, staged rollouts "
                       "(one promoted, one reverted) with their evidence, dashboard")
    p.add_argument("--rounds", type=int, default=4)
    p.add_argument("--installs", type=int, default=60, help="installs per GPU (each plays every round)")
    p.add_argument("--minutes", type=float, default=6.0, help="simulated minutes per session")
    p.add_argument("--pixel-work", type=float, default=3.0,
                   help="the game: the arena with this many times its pixel work (default 3)")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--out", default="out", help="folder for the database and dashboard.json")
    p.set_defaults(func=cmd_demo)
