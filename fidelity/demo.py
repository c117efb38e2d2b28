"""`fidelity demo`: the end-to-end story on the embedded defaults: the service on SQLite in a
background uvicorn, seeded from the simulator, driven by the client-side fleet (`client.fleet`, real
HTTP clients) through rounds of sessions and policy runs; the rollouts story is
`fidelity.demo_rollouts`. It lives here, above the service and the client, because it wires both:
the service never imports the client."""

from __future__ import annotations

import argparse
import contextlib
import io
import json
import secrets
import time
from dataclasses import asdict
from pathlib import Path
from typing import Any

from contracts.cli import UsageError, print_json, writable_dir
from fidelity.final_state import format_final_state


def cmd_demo(args: argparse.Namespace) -> int:
    """The demo's narrative on stdout, or with --json only its figures as one JSON document.
    `--story rollouts`: staged rollouts, one promoted, one reverted; `--story fleet`: every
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
    print_json(doc)
    return 0


def _run_rollouts_demo(args: argparse.Namespace) -> dict[str, Any] | None:
    from fidelity.demo_rollouts import run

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
    """What a player of the release the simulated installs play gets now: the dashboard's `served`
    entry of that release (its own settings, else every release's; the per-GPU `tier` is the
    every-release default, which the policy's per-release steps leave as it was)."""
    from client.fleet import APP_VERSION

    return next(r for r in gpu["served"] if r["app_version"] == APP_VERSION)


def _run_demo(args: argparse.Namespace) -> dict[str, Any]:
    import httpx

    from client.fleet import APP_VERSION, format_table, run_loop
    from device_profiles import load_profiles
    from device_profiles.store import DEFAULT_ID
    from service import store
    from service.app import create_app
    from service.background import BackgroundServer, free_port, fresh_demo_database
    from service.config import ServiceSettings
    from service.db import make_engine, session_factory
    from service.seed import simulate_seeds, write_seeds
    from service.tables import GpuSettings
    from simulator.workload import game_workload

    t0 = time.monotonic()
    out = Path(args.out)
    db, url = fresh_demo_database(out)
    print(f"1. database {db} (SQLite, migrated to head)")
    seeds = simulate_seeds(seed=args.seed)
    factory = session_factory(make_engine(url))
    tiers = [t.name for t in game_workload().tiers]
    with factory() as s, s.begin():
        write_seeds(s, seeds, force=True)
        store.register_release(s, APP_VERSION, "demo: the simulated fleet's release")  # steps of its own
        # two GPUs deliberately seeded two tiers off (too high where the ladder allows it, else too
        # low), to show the loop correcting them
        wrong = [sd for sd in seeds if sd.profile_id != DEFAULT_ID][: args.misseed]
        for sd in wrong:
            i = tiers.index(sd.tier)
            off = 2 if i + 2 < len(tiers) else -2
            store.change(s, sd.profile_id, tiers[i + off], sd.target_fps, "seed",
                         f"demo: deliberately seeded two tiers too {'high' if off > 0 else 'low'}")
        seeded = {r.profile_id: r.tier for r in s.query(GpuSettings)}
    print(f"2. seeded {len(seeds)} GPUs by the tier rule; mis-seeded on purpose: "
          + ", ".join(f"{sd.profile_id} ({sd.tier} -> {seeded[sd.profile_id]})" for sd in wrong))

    key, token = secrets.token_urlsafe(24), secrets.token_urlsafe(24)
    # this story shows the policy correcting at once: no staged rollouts (the other story's subject)
    cfg = ServiceSettings(database_url=url, api_keys=[key], admin_token=token,
                          policy_min_installs=args.installs, policy_cooldown_s=0,
                          recompute_interval_s=0, rollouts=False,
                          rate_source_per_s=0)  # one address plays the whole simulated fleet
    # every GPU that can run the game, and the installs whose GPU no profile knows: they get the
    # conservative default (seeded very-low) and show what the policy makes of it
    profiles = [p for p in load_profiles() if p.id != DEFAULT_ID and p.supported]
    profiles.append(next(p for p in load_profiles() if p.id == DEFAULT_ID))
    with BackgroundServer(create_app(cfg), free_port()) as srv:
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
          f"{t['on_target_pct']} % on target, {t['held_tier_pct']} % held the tier served, "
          f"{t['slow_session_pct']} % slow sessions; written to {path}")
    played = {g["profile"]: _played_release(g) for g in changed}
    for g in changed:
        rel = played[g["profile"]]
        print(f"   {g['profile']}: now {rel['tier']} (v{rel['settings_version']}, release "
              f"{rel['app_version']}); " + "; ".join(c["reason"] for c in g["changes"][1:]))
    print(f"6. final state: what a player of {APP_VERSION} gets now, every GPU")
    print("\n".join(format_final_state(dash["gpus"], APP_VERSION)))
    print(f"done in {time.monotonic() - t0:.0f} s; server stopped")
    return {"story": "fleet", "database": str(db), "seeded": len(seeds),
            "misseeded": [{"profile": sd.profile_id, "simulated": sd.tier, "seeded": seeded[sd.profile_id]}
                          for sd in wrong],
            "gpus": len(profiles), "installs": args.installs, "rounds": args.rounds,
            "minutes": args.minutes, "seed": args.seed,
            "per_gpu": {gpu: [asdict(r) for r in rows] for gpu, rows in table.items()},
            "dashboard": str(path), "totals": t,
            "final": {g["profile"]: _played_release(g) for g in dash["gpus"]},
            "changed": [{"profile": g["profile"], "app_version": played[g["profile"]]["app_version"],
                         "tier": played[g["profile"]]["tier"],
                         "settings_version": played[g["profile"]]["settings_version"],
                         "reasons": [c["reason"] for c in g["changes"][1:]]} for g in changed],
            "seconds": round(time.monotonic() - t0, 1)}


def register(sub: argparse._SubParsersAction) -> None:  # type: ignore[type-arg]
    p = sub.add_parser("demo", help="end-to-end: server, seeding, a closed-loop fleet, dashboard; the "
                       "rollouts story (staged rollouts, one promoted, one reverted, with their evidence) "
                       "or the fleet story (every GPU, two mis-seeded ones corrected)")
    p.add_argument("--story", choices=("rollouts", "fleet"), default="rollouts",
                   help="which story: rollouts (staged rollouts: one promoted, one reverted) or fleet "
                   "(every GPU) (default rollouts)")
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
