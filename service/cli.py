"""Subcommands of the service: serve, db upgrade / maintain, analytics rebuild, settings seed, and
the end-to-end demo (the service on SQLite driven by the client-side fleet of `client.fleet`)."""

from __future__ import annotations

import argparse
import contextlib
import io
import json
import os
import secrets
import socket
import sys
import threading
import time
from dataclasses import asdict
from pathlib import Path
from typing import Any

from contracts.cli import UsageError, writable_dir

LOG_LEVELS = ("critical", "error", "warning", "info", "debug", "trace")


def fresh_demo_database(out: Path) -> tuple[Path, str]:
    """The demo's SQLite file in `out`, emptied (with its WAL files) and migrated to head."""
    from service.db import upgrade

    out.mkdir(parents=True, exist_ok=True)
    db = out / "demo.sqlite3"
    for suffix in ("", "-wal", "-shm"):
        Path(f"{db}{suffix}").unlink(missing_ok=True)
    url = f"sqlite:///{db}"
    upgrade(url)
    return db, url


def _database_url(args: argparse.Namespace) -> str:
    from service.config import ServiceSettings

    return args.database_url or ServiceSettings().database_url


def shown_url(url: str) -> str:
    """The URL with its password masked, for logs and terminals."""
    from sqlalchemy.engine import make_url
    from sqlalchemy.exc import ArgumentError

    try:
        return make_url(url).render_as_string(hide_password=True)
    except ArgumentError:
        return url


def _dump(doc: dict[str, Any]) -> None:
    sys.stdout.write(json.dumps(doc, indent=2) + "\n")


def cmd_serve(args: argparse.Namespace) -> int:
    import uvicorn

    from service.config import ServiceSettings
    from service.db import upgrade

    if not 0 <= args.port <= 65535:
        raise UsageError(f"--port {args.port}: expected 0..65535")
    if args.workers < 1:
        raise UsageError(f"--workers {args.workers}: expected at least 1")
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
    print(f"fidelity serve: http://{args.host}:{args.port}/docs  database {shown_url(cfg.database_url)}",
          file=sys.stderr)
    from service.http_protocol import IMPORT_PATH

    uvicorn.run("service.app:create_app", factory=True, host=args.host, port=args.port,
                workers=args.workers, log_level=args.log_level, http=IMPORT_PATH)
    return 0


def _revision(url: str) -> str | None:
    from alembic.runtime.migration import MigrationContext

    from service.db import make_engine

    engine = make_engine(url)
    try:
        with engine.connect() as c:
            return MigrationContext.configure(c).get_current_revision()
    finally:
        engine.dispose()


def cmd_db_upgrade(args: argparse.Namespace) -> int:
    from service.db import upgrade

    url = _database_url(args)
    upgrade(url)
    if args.json:
        _dump({"database": shown_url(url), "revision": _revision(url)})
    else:
        print(f"database at head ({_revision(url)}): {shown_url(url)}")
    return 0


def cmd_settings_seed(args: argparse.Namespace) -> int:
    from service.db import make_engine, session_factory, upgrade
    from service.seed import simulate_seeds, write_seeds

    if not 0 < args.minutes <= 24 * 60:
        raise UsageError("--minutes must be in (0, 1440]")
    workload = _seed_workload(args.workload)
    url = _database_url(args)
    upgrade(url)
    seeds = simulate_seeds(args.minutes, args.seed, workload)
    factory = session_factory(make_engine(url))
    with factory() as s, s.begin():
        n = write_seeds(s, seeds, force=args.force)
    if args.json:
        _dump({"database": shown_url(url), "written": n, "kept": len(seeds) - n, "force": args.force,
               "minutes": args.minutes, "seed": args.seed,
               "seeds": [{"profile": sd.profile_id, "tier": sd.tier, "target_fps": sd.target_fps}
                         for sd in seeds]})
    else:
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
            r = rebuild(s, TierLadder.from_workload(game_workload(cfg.workload)), cfg, chunk=args.chunk)
    finally:
        engine.dispose()
    took = time.monotonic() - t0
    if args.json:
        print(json.dumps({"days": r.days, "reports": r.reports, "seconds": round(took, 2)}))
    else:
        print(f"rollups and evidence rebuilt from {r.reports:,} raw reports over {r.days} days "
              f"in {took:.1f} s")
    return 0


def _seed_workload(name: str | None) -> str:
    """A workload the simulator can play whose tiers are the ones the service hands out."""
    from contracts.cli import UsageError
    from service.config import ServiceSettings
    from simulator.cli import check_workload
    from simulator.workload import game_workload

    # one way to choose the game: --workload, else the service's (FIDELITY_WORKLOAD, whose default
    # is the simulator's default game); the seeds must use the tiers the service hands out
    service_game = ServiceSettings().workload
    name = name or service_game
    check_workload(name)
    served = [t.name for t in game_workload(service_game).tiers]
    tiers = [t.name for t in game_workload(name).tiers]
    if tiers != served:
        raise UsageError(f"--workload {name!r}: tiers {', '.join(tiers)} are not the service's "
                         f"({', '.join(served)}); fit it on the arena (`workload fit --base arena`)")
    return name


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
    """The demo's narrative on stdout, or with --json only its figures as one JSON document.
    `--story rollouts` (issue 15): staged rollouts, one promoted, one reverted; `--story fleet`: every
    GPU through the closed loop, two mis-seeded ones corrected."""
    fleet = args.story == "fleet"
    if args.installs is None:
        args.installs = 4 if fleet else 60
    if args.minutes is None:
        args.minutes = 15.0 if fleet else 6.0
    if not args.pixel_work > 0:
        raise UsageError(f"--pixel-work {args.pixel_work}: expected a positive factor")
    for flag, value, low in (("--rounds", args.rounds, 1), ("--installs", args.installs, 1),
                             ("--misseed", args.misseed, 0)):
        if value < low:
            raise UsageError(f"{flag} {value}: expected at least {low}")
    if not 0 < args.minutes <= 24 * 60:
        raise UsageError("--minutes must be in (0, 1440]")
    writable_dir(Path(args.out), "--out")
    story = _run_demo if fleet else _run_rollouts_demo
    if not args.json:
        return 0 if story(args) is not None else 2
    with contextlib.redirect_stdout(io.StringIO()):
        doc = story(args)
    if doc is None:
        raise UsageError("fidelity demo: the rollout story could not be set up (see the output without --json)")
    _dump(doc)
    return 0


def _run_rollouts_demo(args: argparse.Namespace) -> dict[str, Any] | None:
    from service.rollouts.demo import run

    t0 = time.monotonic()
    if run(args) != 0:
        return None
    path = Path(args.out) / "dashboard.json"
    dash = json.loads(path.read_text())
    rollouts = [ro for g in dash["gpus"] for ro in g["rollouts"]]
    return {"story": "rollouts", "database": str(Path(args.out) / "demo.sqlite3"), "dashboard": str(path),
            "installs": args.installs, "rounds": args.rounds, "minutes": args.minutes,
            "pixel_work": args.pixel_work, "seed": args.seed, "totals": dash["totals"],
            "rollouts": [{"id": ro["id"], "profile": ro.get("profile"), "source": ro["source"],
                          "status": ro["status"], "decisions": [d["action"] for d in ro["decisions"]]}
                         for ro in rollouts],
            "seconds": round(time.monotonic() - t0, 1)}


def _played_release(gpu: dict[str, Any]) -> dict[str, Any]:
    """The settings of the release the simulated installs play: the dashboard's per-GPU `tier` is
    the every-release default, which the policy's per-release steps leave as it was."""
    from client.fleet import APP_VERSION

    return next((r for r in gpu["releases"] if r["app_version"] == APP_VERSION),
                next(r for r in gpu["releases"] if r["app_version"] == "*"))


def _run_demo(args: argparse.Namespace) -> dict[str, Any]:
    import httpx

    from client.fleet import format_table, run_loop
    from device_profiles import load_profiles
    from device_profiles.store import DEFAULT_ID
    from service import store
    from service.app import create_app
    from service.config import ServiceSettings
    from service.db import make_engine, session_factory
    from service.seed import simulate_seeds, write_seeds
    from service.tables import GpuSettings
    from simulator.workload import game_workload

    t0 = time.monotonic()
    out = Path(args.out)
    db, url = fresh_demo_database(out)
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
    # this story shows the policy correcting at once: no staged rollouts (the other story's subject)
    cfg = ServiceSettings(database_url=url, api_keys=[key], admin_token=token,
                          policy_min_installs=args.installs, policy_cooldown_s=0,
                          recompute_interval_s=0, rollouts=False)
    # every GPU that can run the game, and the installs whose GPU no profile knows: they get the
    # conservative default (seeded very-low) and show what the policy makes of it
    profiles = [p for p in load_profiles() if p.id != DEFAULT_ID and p.supported]
    profiles.append(next(p for p in load_profiles() if p.id == DEFAULT_ID))
    with BackgroundServer(create_app(cfg), _free_port()) as srv:
        print(f"3. server on {srv.url} (docs at {srv.url}/docs); {len(profiles)} GPUs x "
              f"{args.installs} installs x {args.rounds} rounds of {args.minutes:g} simulated min")
        table = run_loop(srv.url, profiles, args.rounds, args.installs, args.minutes, args.seed,
                         key, token)
        dash = httpx.get(f"{srv.url}/v1/dashboard", timeout=30,
                         headers={"Authorization": f"Bearer {token}"}).json()
    print("\n4. per GPU and round: tier served, on-target %, battery drain %/h")
    print(format_table(table))
    path = out / "dashboard.json"
    path.write_text(json.dumps(dash, indent=2))
    t = dash["totals"]
    changed = [g for g in dash["gpus"] if len(g["changes"]) > 1]
    print(f"\n5. dashboard: {t['sessions']} sessions ({t['install_days']} install-days) on {t['gpus']} GPUs, "
          f"{t['on_target_pct']} % on target; written to {path}")
    played = {g["profile"]: _played_release(g) for g in changed}
    for g in changed:
        rel = played[g["profile"]]
        print(f"   {g['profile']}: now {rel['tier']} (v{rel['settings_version']}, release "
              f"{rel['app_version']}); " + "; ".join(c["reason"] for c in g["changes"][1:]))
    print(f"done in {time.monotonic() - t0:.0f} s; server stopped")
    return {"story": "fleet", "database": str(db), "seeded": len(seeds),
            "misseeded": [{"profile": sd.profile_id, "simulated": sd.tier, "seeded": seeded[sd.profile_id]}
                          for sd in wrong],
            "gpus": len(profiles), "installs": args.installs, "rounds": args.rounds,
            "minutes": args.minutes, "seed": args.seed,
            "per_gpu": {gpu: [asdict(r) for r in rows] for gpu, rows in table.items()},
            "dashboard": str(path), "totals": t,
            "changed": [{"profile": g["profile"], "app_version": played[g["profile"]]["app_version"],
                         "tier": played[g["profile"]]["tier"],
                         "settings_version": played[g["profile"]]["settings_version"],
                         "reasons": [c["reason"] for c in g["changes"][1:]]} for g in changed],
            "seconds": round(time.monotonic() - t0, 1)}


def register(sub: argparse._SubParsersAction) -> None:  # type: ignore[type-arg]
    db_help = "SQLAlchemy URL of the database (default: $FIDELITY_DATABASE_URL, else sqlite:///fidelity.sqlite3)"
    json_help = "print the result as one JSON document"
    p = sub.add_parser("serve", help="run the quality service (uvicorn); migrates the database first")
    p.add_argument("--host", default="127.0.0.1",
                   help="interface to listen on (default 127.0.0.1; 0.0.0.0 for every interface)")
    p.add_argument("--port", type=int, default=8000, help="TCP port (default 8000)")
    p.add_argument("--database-url", default=None, help=db_help)
    p.add_argument("--workers", type=int, default=1,
                   help="uvicorn worker processes; the service is stateless, so scale with cores (default 1)")
    p.add_argument("--log-level", default="info", choices=LOG_LEVELS, help="uvicorn's log level (default info)")
    p.set_defaults(func=cmd_serve)

    p = sub.add_parser("db", help="database maintenance")
    dbsub = p.add_subparsers(dest="db_command", metavar="ACTION", required=True)
    up = dbsub.add_parser("upgrade", help="apply the schema migrations (Alembic) up to head")
    up.add_argument("--database-url", default=None, help=db_help)
    up.add_argument("--json", action="store_true", help=json_help)
    up.set_defaults(func=cmd_db_upgrade)

    mt = dbsub.add_parser("maintain", help="partitions ahead (PostgreSQL) and retention of raw reports "
                          "(FIDELITY_RAW_RETENTION_DAYS); the server also does it hourly")
    mt.add_argument("--database-url", default=None, help=db_help)
    mt.add_argument("--json", action="store_true", help=json_help)
    mt.set_defaults(func=cmd_db_maintain)

    p = sub.add_parser("analytics", help="analytics maintenance")
    asub = p.add_subparsers(dest="analytics_command", metavar="ACTION", required=True)
    rb = asub.add_parser("rebuild", help="recompute the rollups and the policy's evidence from the raw "
                         "reports kept (the ingest code path; rollups of older days are kept)")
    rb.add_argument("--database-url", default=None, help=db_help)
    rb.add_argument("--chunk", type=int, default=20000, help="raw rows read at a time (default 20000)")
    rb.add_argument("--json", action="store_true", help=json_help)
    rb.set_defaults(func=cmd_analytics_rebuild)

    p = sub.add_parser("settings", help="per-GPU settings")
    ssub = p.add_subparsers(dest="settings_command", metavar="ACTION", required=True)
    seed = ssub.add_parser("seed", help="initial settings for every known GPU, from the simulator")
    seed.add_argument("--database-url", default=None, help=db_help)
    seed.add_argument("--minutes", type=float, default=20.0,
                      help="simulated minutes of the first session that picks each GPU's seed (default 20)")
    seed.add_argument("--seed", type=int, default=0, help="seed of the simulation (default 0)")
    seed.add_argument("--workload", default=None,
                      help="the game simulated, or a workload .toml with the arena's tiers (e.g. from "
                      "`fidelity workload fit`) (default: $FIDELITY_WORKLOAD, else the simulator's "
                      "default game)")
    seed.add_argument("--force", action="store_true",
                      help="overwrite what the policy learned or an admin pinned (default: keep it)")
    seed.add_argument("--json", action="store_true", help=json_help)
    seed.set_defaults(func=cmd_settings_seed)

    p = sub.add_parser("demo", help="end-to-end: server, seeding, a closed-loop fleet, dashboard; the "
                       "rollouts story (staged rollouts, one promoted, one reverted, with their evidence) "
                       "or the fleet story (every GPU, two mis-seeded ones corrected)")
    p.add_argument("--story", choices=("rollouts", "fleet"), default="rollouts",
                   help="which story: rollouts (issue 15) or fleet (every GPU) (default rollouts)")
    p.add_argument("--rounds", type=int, default=4,
                   help="rounds of sessions, the policy recomputing between them (default 4)")
    p.add_argument("--installs", type=int, default=None,
                   help="installs per GPU, each playing every round (default 60 for rollouts, 4 for fleet)")
    p.add_argument("--minutes", type=float, default=None,
                   help="simulated minutes per session (default 6 for rollouts, 15 for fleet)")
    p.add_argument("--pixel-work", type=float, default=3.0,
                   help="rollouts story: the game is the arena with this many times its pixel work (default 3)")
    p.add_argument("--misseed", type=int, default=2,
                   help="fleet story: GPUs seeded two tiers off (too high, or too low at the top) (default 2)")
    p.add_argument("--seed", type=int, default=0, help="seed of the simulated fleet (default 0)")
    p.add_argument("--out", default="out",
                   help="folder for demo.sqlite3 and dashboard.json, created if missing (default out)")
    p.add_argument("--json", action="store_true", help="print only the figures, as one JSON document")
    p.set_defaults(func=cmd_demo)
