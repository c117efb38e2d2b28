"""`fidelity demo --story rollouts`: the closed loop with staged rollouts, end to end in about a minute.

The service on SQLite in a background uvicorn, every GPU seeded from the simulator, and a fleet of
simulated installs as real HTTP clients (`client.fleet`: each install asks for its settings with
its install id, plays with the `fidelity` governor starting from them, reports). Two stories:
- a GPU seeded one tier *below* what it holds: the policy's step up becomes a rollout, its canary
  shows no harm, it is ramped and promoted;
- a weak GPU gets an admin-started rollout two tiers *above* what it holds: its canary installs
  cannot keep the tier, and the rollout is reverted at its first look.

The game is the measured arena with `--pixel-work` times its pixel work (default 3): on the arena
itself nearly every GPU holds its top tier, and nothing can be "too high". The plan is the
service's, scaled to a demo fleet of tens of installs (printed)."""

from __future__ import annotations

import argparse
import json
import secrets
import tempfile
import time
from pathlib import Path

from contracts.cli import UsageError
from service.rollouts.plan import RolloutPlan

# the service's plan scaled to a demo fleet of 60 installs per GPU (a real one has thousands): a 20 %
# canary, a horizon of 24 balanced-equivalent installs, two looks, a wider margin for ramping early;
# and no minimum days per stage: the demo's rounds are minutes of wall time, not days
DEMO_PLAN = RolloutPlan(ramp=(0.2, 0.5, 1.0), horizon_installs=24, min_installs_per_arm=4,
                        looks=(0.5, 1.0), on_target_margin=0.25, max_days=30.0, min_days=0.0)


def _fmt(x: float | None, nd: int = 3) -> str:
    return "-" if x is None else f"{x:.{nd}g}"


def format_decision(d: dict) -> list[str]:
    """A decision's statistics, one line per metric (the JSON of `RolloutDecision.to_json`)."""
    lines = []
    look = d.get("look")
    if look:
        lines.append(f"      look {look['index']}: information {look['info_fraction']:.2f}"
                     f"{' (final)' if look['final'] else ''}, {look['installs_control']} control / "
                     f"{look['installs_canary']} canary installs")
    for m in d.get("metrics", []):
        ci = f"[{_fmt(m['ci_low'])}, {_fmt(m['ci_high'])}]"
        z, b = m["z_harm"], m["boundary_harm"]
        promote = ("no promote test" if m["z_promote"] is None else
                   f"promote z {_fmt(m['z_promote'])} vs {_fmt(m['boundary_promote'])}, "
                   f"p {_fmt(m.get('p_promote'), 2)}")
        lines.append(f"      {m['name']:17} control {_fmt(m['control']):>7}  canary {_fmt(m['canary']):>7}  "
                     f"effect {_fmt(m['effect']):>7} {ci:20} harm z {_fmt(z)} vs {_fmt(b)}, "
                     f"p {_fmt(m['p_harm'], 2)}; {promote}: {m['verdict']}")
    for name in d.get("missing") or []:
        lines.append(f"      {name:17} no evidence: too few installs with a value in one arm")
    p90 = d.get("frame_time_p90_ms")
    if p90 and any(x is not None for x in p90):
        lines.append(f"      frame time p90 (installs weighted equally): control {_fmt(p90[0])} ms, "
                     f"canary {_fmt(p90[1])} ms")
    return lines


def format_rollout(ro: dict) -> str:
    """One rollout and the evidence of each decision it took (a `RolloutOut` as JSON)."""
    head = (f"rollout {ro['id']} on {ro['profile']} ({ro['source']}, release {ro['app_version']}): "
            f"{ro['control']['tier']} -> {ro['canary']['tier']} at {ro['canary']['target_fps']} FPS, "
            f"step {ro['direction']}: {ro['status'].upper()}")
    lines = [head, f"    why: {ro['reason']}"]
    for d in ro["decisions"]:
        if d["action"] == "start" or (d["action"] == "collect" and not d.get("statistics")):
            continue
        lines.append(f"    {d['action']} ({d['by']}) {d['share_from']:.0%} -> {d['share_to']:.0%}: "
                     f"{d['reason']}")
        if d.get("statistics"):
            lines += format_decision(d["statistics"])
    return "\n".join(lines)


def run(args: argparse.Namespace) -> int:
    import httpx

    from client.fleet import APP_VERSION, format_table, run_loop
    from device_profiles import get_profile
    from device_profiles.store import DEFAULT_ID
    from service import store
    from service.app import create_app
    from service.background import BackgroundServer, free_port, fresh_demo_database
    from service.config import ServiceSettings
    from service.db import make_engine, session_factory
    from service.seed import simulate_seeds, write_seeds
    from simulator.workload import game_workload, save_workload, with_pixel_work

    t0 = time.monotonic()
    out = Path(args.out)
    db, url = fresh_demo_database(out)
    print(f"1. database {db} (SQLite, migrated to head)")
    tmp = tempfile.TemporaryDirectory()
    workload = str(save_workload(with_pixel_work(game_workload(), args.pixel_work),
                                 Path(tmp.name) / f"arena-x{args.pixel_work:g}.toml"))
    tiers = [t.name for t in game_workload(workload).tiers]
    seeds = {sd.profile_id: sd for sd in simulate_seeds(seed=args.seed, workload=workload)}
    ordered = [sd for pid, sd in seeds.items() if pid != DEFAULT_ID]
    policy = ServiceSettings()
    weak = next((sd for sd in ordered if tiers.index(sd.tier) + 2 < len(tiers)), None)
    # the GPU seeded one tier low must clear the step-up bar from there: the tier rule's settled
    # FPS on its own tier over margin x slack x target, with 5 % to spare (a GPU on the margin
    # rightly stays)
    room = next((sd for sd in ordered if sd is not weak and 0 < tiers.index(sd.tier)
                 and (sd.settled_fps or 0.0) >= 1.05 * policy.policy_margin * policy.policy_up_slack
                 * sd.target_fps), None)
    steady = next((sd for sd in ordered if sd not in (weak, room)), None)
    if weak is None or room is None or steady is None:
        raise UsageError(f"--pixel-work {args.pixel_work:g}: no GPU has two tiers above its own on this "
                         "game, or none has room on a tier above the lowest; change it")
    factory = session_factory(make_engine(url))
    low = tiers[tiers.index(room.tier) - 1]
    with factory() as s, s.begin():
        write_seeds(s, list(seeds.values()), force=True)
        store.change(s, room.profile_id, low, room.target_fps, "seed",
                     "demo: deliberately seeded one tier below what it holds")
    print(f"2. seeded {len(seeds)} GPUs by the tier rule on the arena x{args.pixel_work:g} pixel work; "
          f"{room.profile_id} seeded one tier low on purpose ({room.tier} -> {low})")

    key, token = secrets.token_urlsafe(24), secrets.token_urlsafe(24)
    cfg = ServiceSettings(
        database_url=url, api_keys=[key], admin_token=token, recompute_interval_s=0, workload=workload,
        policy_min_installs=min(10, args.installs), policy_cooldown_s=0,
        policy_up_min_session_s=args.minutes * 60.0, rollout_plan=DEMO_PLAN.model_dump_json(),
        rate_install_per_h=1e9, rate_install_burst=1e9,
        rate_source_per_s=0,  # one address plays the whole simulated fleet
        # the rollouts' arms from the seed, not drawn at random: the same seed, the same canary
        # installs and the same numbers (at random, the arms, and so every figure, moved run to run)
        arm_secret=f"fidelity demo, seed {args.seed}")
    profiles = [get_profile(sd.profile_id) for sd in (room, weak, steady)]
    admin = {"Authorization": f"Bearer {token}"}
    with BackgroundServer(create_app(cfg), free_port()) as srv:
        print(f"3. server on {srv.url} (docs at {srv.url}/docs); rollout plan: {DEMO_PLAN.model_dump_json()}")
        high = tiers[tiers.index(weak.tier) + 2]
        # the game's release, registered: its reports are then its own evidence (an unregistered
        # release counts toward every release's settings, and a rollout of this one would see none)
        httpx.put(f"{srv.url}/v1/admin/releases/{APP_VERSION}", headers=admin, timeout=30,
                  json={"note": "the demo's game"}).raise_for_status()
        # a rollout's canary goes only to installs the service knew when it started: the fleet
        # plays its first round before the admin's rollout
        print(f"4. {len(profiles)} GPUs x {args.installs} installs play round 1 of {args.rounds} "
              f"({args.minutes:g} simulated min): the service now knows them")
        first = run_loop(srv.url, profiles, 1, args.installs, args.minutes, args.seed,
                         key, token, workload=workload, rollouts=True)
        r = httpx.post(f"{srv.url}/v1/admin/gpus/{weak.profile_id}/rollouts", headers=admin, timeout=30,
                       json={"tier": high, "app_version": APP_VERSION,
                             "reason": f"demo: two tiers above what {weak.profile_id} holds"})
        r.raise_for_status()
        print(f"5. admin: rollout {r.json()['id']} of {high} on {weak.profile_id} (it holds {weak.tier}) "
              f"to {r.json()['share']:.0%} of its installs; rounds 2-{args.rounds}, each install "
              "asking for its own settings")
        rest = run_loop(srv.url, profiles, args.rounds, args.installs, args.minutes, args.seed,
                        key, token, workload=workload, rollouts=True, first_round=1)
        table = {pid: first[pid] + rest[pid] for pid in first}
        rollouts = httpx.get(f"{srv.url}/v1/admin/rollouts", headers=admin, timeout=30).json()
        dash = httpx.get(f"{srv.url}/v1/dashboard", params={"app_version": APP_VERSION},
                         headers=admin, timeout=30).json()
    tmp.cleanup()
    print("\n6. per GPU and round: tier most installs were served (+n canary installs), on-target %, "
          "drain %/h")
    print(format_table(table))
    print("\n7. rollouts and their evidence (effect = canary - control; interval: repeated CI at the "
          "look's level; z against its group-sequential boundary; p nominal)")
    for ro in sorted(rollouts, key=lambda x: x["id"]):
        print(format_rollout(ro))
    path = out / "dashboard.json"
    path.write_text(json.dumps(dash, indent=2))
    from fidelity.final_state import format_final_state

    shown = [g for g in dash["gpus"] if g["profile"] in {p.id for p in profiles}]
    print(f"\n8. final state: what a player of {APP_VERSION} gets now")
    print("\n".join(format_final_state(shown, APP_VERSION)))
    t = dash["totals"]
    print(f"   dashboard ({APP_VERSION}): {t['sessions']} sessions on {t['gpus']} GPUs, "
          f"{t['on_target_pct']} % on target, {t['held_tier_pct']} % held the tier served, "
          f"{t['slow_session_pct']} % slow sessions; rollouts and history written to {path}")
    promoted = sum(1 for r in rollouts if r["status"] == "promoted")
    reverted = sum(1 for r in rollouts if r["status"] == "reverted")
    print(f"done in {time.monotonic() - t0:.0f} s: {promoted} rollout(s) promoted, {reverted} reverted; "
          "server stopped")
    return 0
