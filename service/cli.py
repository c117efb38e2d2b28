"""Subcommands of the service: serve, db upgrade / maintain, analytics rebuild, settings seed (the
end-to-end demo, which drives the service with the client-side fleet, is `fidelity.demo`)."""

from __future__ import annotations

import argparse
import json
import os
import sys
import time
from typing import TYPE_CHECKING, Any

from contracts.cli import UsageError, print_json

if TYPE_CHECKING:
    from service.config import ServiceSettings

LOG_LEVELS = ("critical", "error", "warning", "info", "debug", "trace")


def service_settings() -> ServiceSettings:
    """The service's settings from the environment; a bad value is one line naming its variable
    (exit 2), not a pydantic traceback: `FIDELITY_MAX_BATCH=abc fidelity serve`."""
    from pydantic import ValidationError

    from service.config import ServiceSettings

    def line(e: Any) -> str:
        var, msg = f"FIDELITY_{'_'.join(map(str, e['loc'])).upper()}", e["msg"].removeprefix("Value error, ")
        return msg if msg.startswith(var) else f"{var}: {msg}"

    try:
        return ServiceSettings()
    except ValidationError as exc:
        raise UsageError("; ".join(line(e) for e in exc.errors())) from None


def _database_url(args: argparse.Namespace) -> str:
    return args.database_url or service_settings().database_url


def shown_url(url: str) -> str:
    """The URL with its password masked, for logs and terminals."""
    from sqlalchemy.engine import make_url
    from sqlalchemy.exc import ArgumentError

    try:
        return make_url(url).render_as_string(hide_password=True)
    except ArgumentError:
        return url


def cmd_serve(args: argparse.Namespace) -> int:
    import uvicorn

    from service.db import upgrade

    if not 0 <= args.port <= 65535:
        raise UsageError(f"--port {args.port}: expected 0..65535")
    if args.workers < 1:
        raise UsageError(f"--workers {args.workers}: expected at least 1")
    if args.database_url:
        os.environ["FIDELITY_DATABASE_URL"] = args.database_url
    # each worker keeps its share of the in-memory limits (ServiceSettings.limit_shares)
    os.environ["FIDELITY_WORKERS"] = str(args.workers)
    cfg = service_settings()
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
        print_json({"database": shown_url(url), "revision": _revision(url)})
    else:
        print(f"database at head ({_revision(url)}): {shown_url(url)}")
    return 0


def cmd_settings_seed(args: argparse.Namespace) -> int:
    from service import store
    from service.db import make_engine, session_factory, upgrade
    from service.seed import SeedReport, simulate_seeds, simulate_soc_seeds, write_seeds
    from service.soc_settings import SEP
    from simulator.workload import game_workload, workload_label

    workload = _seed_workload(args.workload)
    url = _database_url(args)
    upgrade(url)
    seeds = simulate_seeds(args.seed, workload)
    label = workload_label(game_workload(workload))
    factory = session_factory(make_engine(url))
    with factory() as s, s.begin():
        stored = [pid for pid in store.all_current(s) if SEP in pid]
        soc_seeds = simulate_soc_seeds(seeds, args.seed, workload, stored)
        # the GPUs' rows first: a SoC's row takes its version numbers from its GPU's sequence
        rep = write_seeds(s, seeds, force=args.force)
        soc_rep = write_seeds(s, soc_seeds, force=args.force)
    by_id = {sd.profile_id: sd for sd in seeds + soc_seeds}

    def as_json(rep: SeedReport, seeds: list) -> dict[str, object]:  # type: ignore[type-arg]
        return {"written": rep.written, "kept": len(seeds) - rep.written, "new": rep.new,
                "replaced": [{"profile": r.profile_id, "from": {"tier": r.from_tier,
                              "target_fps": r.from_target_fps, "workload": r.from_workload},
                              "to": {"tier": r.to_tier, "target_fps": r.to_target_fps}}
                             for r in rep.replaced],
                "unchanged": rep.unchanged,
                "kept_learned": [{"profile": p, "why": why} for p, why in rep.kept],
                "seeds": [{"profile": sd.profile_id, "tier": sd.tier, "target_fps": sd.target_fps}
                          for sd in seeds]}

    if args.json:
        print_json({"database": shown_url(url), "workload": label, "force": args.force,
                    "seed": args.seed, **as_json(rep, seeds),
                    "socs": as_json(soc_rep, soc_seeds)})
        return 0
    print(f"seeded {rep.written} of {len(seeds)} GPUs from {label} ({len(rep.new)} new, "
          f"{len(rep.replaced)} replaced; {len(rep.unchanged)} already on these settings, "
          f"{len(rep.kept)} kept what the policy learned or an admin pinned"
          + (": --force replaces them" if rep.kept else "") + ")")
    print(f"per SoC: {len(soc_seeds)} rows <gpu>@<soc>, where the tier rule answers otherwise for the "
          f"GPU in that SoC (its GPU clock, its CPU) than for the GPU's profile; {soc_rep.written} "
          f"written ({len(soc_rep.new)} new, {len(soc_rep.replaced)} replaced), "
          f"{len(soc_rep.unchanged)} already on these settings, {len(soc_rep.kept)} kept")
    for r in rep.replaced + soc_rep.replaced:
        was = f"seeded from {r.from_workload}" if r.from_workload else "no workload named"
        print(f"  replaced {r.profile_id}: {r.from_tier} at {r.from_target_fps} FPS ({was}) -> "
              f"{r.to_tier} at {r.to_target_fps} FPS")
    for pid, why in rep.kept + soc_rep.kept:
        sd = by_id[pid]
        print(f"  kept {pid}: {why} (the seed would be {sd.tier} at {sd.target_fps} FPS)")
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
    from simulator.cli import check_workload
    from simulator.workload import game_workload

    # one way to choose the game: --workload, else the service's (FIDELITY_WORKLOAD, whose default
    # is the simulator's default game); the seeds must use the tiers the service hands out
    service_game = service_settings().workload
    name = name or service_game
    check_workload(name)
    served = [t.name for t in game_workload(service_game).tiers]
    tiers = [t.name for t in game_workload(name).tiers]
    if tiers != served:
        raise UsageError(f"--workload {name!r}: tiers {', '.join(tiers)} are not the service's "
                         f"({', '.join(served)}); fit it on the arena (`workload fit --base arena`)")
    return name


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
    rebuild_help = ("recompute the rollups and the policy's evidence from the raw reports kept (the "
                    "ingest code path; rollups of older days are kept)")
    rb = asub.add_parser("rebuild", help=rebuild_help, description=(
        f"{rebuild_help[0].upper()}{rebuild_help[1:]}. One transaction that locks the rollup tables: "
        "ingest waits until the rebuild ends (requests queue or time out), so run it when ingest is "
        "quiet. It takes about 45 s per million raw reports (428 s for 10 million on the "
        "benchmark's machine, bench/analytics_scale.py; twice that on a loaded one)."))
    rb.add_argument("--database-url", default=None, help=db_help)
    rb.add_argument("--chunk", type=int, default=20000, help="raw rows read at a time (default 20000)")
    rb.add_argument("--json", action="store_true", help=json_help)
    rb.set_defaults(func=cmd_analytics_rebuild)

    p = sub.add_parser("settings", help="per-GPU settings")
    ssub = p.add_subparsers(dest="settings_command", metavar="ACTION", required=True)
    seed = ssub.add_parser(
        "seed", help="initial settings for every known GPU, from the tier rule",
        description="Give every GPU that can run the game the tier and target the tier rule gives it "
        "(`fidelity predict --device all --workload GAME` prints the same table): the talk's 30 % "
        "margin on the FPS the simulator settles at once the device is hot. Seeds already stored are "
        "replaced where the rule now says otherwise (seeded from another game, or an older model), and "
        "each one replaced is printed; what the policy learned, a running rollout and an admin's pin "
        "are kept unless --force. A seed's history names the game by name and content hash.")
    seed.add_argument("--database-url", default=None, help=db_help)
    seed.add_argument("--seed", type=int, default=0, help="seed of the settling simulation (default 0)")
    seed.add_argument("--workload", default=None,
                      help="the game, or a workload .toml with the arena's tiers (e.g. from "
                      "`fidelity workload fit`) (default: $FIDELITY_WORKLOAD, else the simulator's "
                      "default game)")
    seed.add_argument("--force", action="store_true",
                      help="also replace what the policy learned or a rollout is testing (aborted) and "
                      "an admin's pin (removed); without it they are kept and listed")
    seed.add_argument("--json", action="store_true", help=json_help)
    seed.set_defaults(func=cmd_settings_seed)
