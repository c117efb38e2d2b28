"""Subcommands of the service: serve, db upgrade / maintain, analytics rebuild, settings seed, and
the end-to-end demo (the service on SQLite driven by the client-side fleet of `client.fleet`)."""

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
    import httpx

    from client.fleet import APP_VERSION, format_table, run_loop
    from device_profiles import load_profiles
    from device_profiles.store import DEFAULT_ID
    from service import store
    from service.app import create_app
    from service.config import ServiceSettings
    from service.db import make_engine, session_factory, upgrade
    from service.seed import simulate_seeds, write_seeds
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
        seeded = {pid: c.tier for pid, c in store.all_current(s).items()}
    print(f"2. seeded {len(seeds)} GPUs from the simulator; mis-seeded on purpose: "
          + ", ".join(f"{sd.profile_id} ({sd.tier} -> {seeded[sd.profile_id]})" for sd in wrong))

    key, token = secrets.token_urlsafe(24), secrets.token_urlsafe(24)
    cfg = ServiceSettings(database_url=url, api_keys=[key], admin_token=token,
                          policy_min_installs=args.installs, policy_cooldown_s=0,
                          recompute_interval_s=0)
    profiles = [p for p in load_profiles() if p.id != DEFAULT_ID]
    with BackgroundServer(create_app(cfg), _free_port()) as srv:
        print(f"3. server on {srv.url} (docs at {srv.url}/docs); {len(profiles)} GPUs x "
              f"{args.installs} installs x {args.rounds} rounds of {args.minutes:g} simulated min")
        table = run_loop(srv.url, profiles, args.rounds, args.installs, args.minutes, args.seed,
                         key, token)
        dash = httpx.get(f"{srv.url}/v1/dashboard", params={"app_version": APP_VERSION},
                         headers={"Authorization": f"Bearer {token}"}, timeout=30).json()
    print("\n4. per GPU and round: tier served, on-target %, battery drain %/h")
    print(format_table(table))
    path = out / "dashboard.json"
    path.write_text(json.dumps(dash, indent=2))
    t = dash["totals"]
    changed = [g for g in dash["gpus"] if len(g["changes"]) > 1]
    print(f"\n5. dashboard ({APP_VERSION}): {t['sessions']} sessions, {t['install_days']} install-days on "
          f"{t['gpus']} GPUs, {t['on_target_pct']} % on target, {t['slow_frame_pct']} % slow frames; "
          f"written to {path}")
    for g in changed:
        print(f"   {g['profile']}: now {g['tier']} (v{g['settings_version']}); "
              + "; ".join(c["reason"] for c in g["changes"][1:]))
    print(f"done in {time.monotonic() - t0:.0f} s; server stopped")
    return 0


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

    p = sub.add_parser("demo", help="end-to-end: server, seeding, a closed-loop fleet, dashboard")
    p.add_argument("--rounds", type=int, default=4)
    p.add_argument("--installs", type=int, default=4, help="installs per GPU per round")
    p.add_argument("--minutes", type=float, default=15.0, help="simulated minutes per session")
    p.add_argument("--misseed", type=int, default=2,
                   help="GPUs seeded two tiers off (too high, or too low at the top)")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--out", default="out", help="folder for the database and dashboard.json")
    p.set_defaults(func=cmd_demo)
