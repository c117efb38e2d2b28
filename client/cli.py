"""The client's subcommands: `fidelity fleet --server URL` (the simulated fleet as HTTP clients of
a running service) and `fidelity play` (the arena renderer as a game, the governor live)."""

from __future__ import annotations

import argparse
import json
import os
import re
import sys
from dataclasses import asdict
from pathlib import Path

from contracts.cli import UsageError, parse_size, progress_bar, writable_dir

# llvmpipe on this project's 2-core machine: the tier ladder spans the 30 FPS target at this size
# (README "fidelity play"; bench/play_ladder.py measures it)
PLAY_SIZE = "320x180"
PLAY_SECONDS = 150.0
PLAY_MODEL = "unit"
PLAY_GOVERNORS = ("fidelity", "talk")
EXIT_INTERRUPTED = 130  # the shell's 128 + SIGINT: the player quit with Ctrl-C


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


# -- play -------------------------------------------------------------------------------------
def register(sub: argparse._SubParsersAction) -> argparse.ArgumentParser:  # type: ignore[type-arg]
    p = sub.add_parser(
        "play", help="the arena as a game on this machine's GL, the quality governor live",
        description="Render the arena continuously as a game would: fetch this GPU's settings at start "
        "(or the offline fallback), run the governor on the real frame times (stabilise, target, 30 % "
        "headroom, cap), switch tiers live, post one session report at the end through the on-disk "
        "queue. Prints a timeline and writes a plot of frame time and tier.")
    p.add_argument("--server", default=None, help="the quality service (default: offline, bundled settings)")
    p.add_argument("--gpu", default=None, metavar="STRING",
                   help="ask the service as this GL_RENDERER string (e.g. \"Adreno (TM) 640\"); the frames "
                   "are still this machine's, so this shows what that GPU is served and how the governor "
                   "reacts here, not that GPU's frame rate (default: this machine's renderer)")
    p.add_argument("--seconds", type=float, default=PLAY_SECONDS,
                   help=f"session length (default {PLAY_SECONDS:g}: the talk's stabilisation alone takes 90 s)")
    p.add_argument("--size", default=PLAY_SIZE,
                   help=f"output size WxH (default {PLAY_SIZE}: where the tier ladder spans 30 FPS on "
                   "llvmpipe with 2 cores)")
    p.add_argument("--governor", choices=PLAY_GOVERNORS, default="fidelity", help="default fidelity")
    p.add_argument("--out", default="out/play", help="folder for play.png and play.json (default out/play)")
    p.add_argument("--api-key", default=None, help="ingest key (or FIDELITY_API_KEY)")
    p.add_argument("--state-dir", default=None,
                   help="install id, settings cache, report queue (default $FIDELITY_CLIENT_DIR or "
                   "~/.local/state/fidelity-client)")
    p.add_argument("--model", default=PLAY_MODEL,
                   help=f"the units' skinned model (default {PLAY_MODEL!r}, the generated unit: 40 CesiumMan "
                   "are vertex-bound on llvmpipe, under 30 FPS at any size; CesiumMan on a GPU)")
    p.add_argument("--stable-window", type=int, default=60, metavar="S",
                   help="the stability test's window in s (default 60, the simulator's; its 90 s and 600 s "
                   "waits and slope limit scale with it): shorter to see the whole algorithm sooner")
    p.add_argument("--stable-max", type=float, default=None, metavar="S",
                   help="the longest the governor waits for stability, s (default 10 x --stable-window, "
                   "the simulator's 600 s at 60): a device that never settles is declared stable then")
    p.add_argument("--slow", action="append", default=[], metavar="TIER:MS",
                   help="frames at TIER take at least MS of work (a stall inside the frame): a tier "
                   "made too slow on purpose, to watch the governor leave it; repeatable")
    p.add_argument("--json", action="store_true", help="print the session summary as JSON")
    p.set_defaults(func=cmd_play)
    return p


def _slow(values: list[str], tier_names: list[str]) -> dict[str, float]:
    out: dict[str, float] = {}
    for v in values:
        m = re.fullmatch(r"\s*([A-Za-z0-9_-]+)\s*:\s*([0-9]+(?:\.[0-9]*)?)\s*", v)
        if not m:
            raise UsageError(f"--slow {v!r}: expected TIER:MS, e.g. ultra:80")
        if m.group(1) not in tier_names:
            raise UsageError(f"--slow {v!r}: unknown tier; choose one of: {', '.join(tier_names)}")
        ms = float(m.group(2))
        if not 0 < ms <= 10_000:
            raise UsageError(f"--slow {v!r}: MS must be in (0, 10000]")
        out[m.group(1)] = ms
    return out


def format_timeline(summary: dict) -> str:
    s = summary
    st = s["settings"]
    lines = [
        f"GL: {s['gl'].get('renderer', '?')} ({s['gl'].get('version', '')})"
        + (f"; asked the service as {s['asked_as']!r} (the frames are this machine's)"
           if s.get("asked_as") else ""),
        f"settings: {st['tier']} at {st['target_fps']} FPS, version {st['settings_version']}, "
        f"from {st['source']}" + (f" (profile {st['profile']})" if st["profile"] else "")
        + (f", rollout {st['rollout']['id']} arm {st['rollout']['arm']}" if st.get("rollout") else "")
        + (f"; {st['error']}" if st["error"] else ""),
        f"governor: {s['governor']}, starting at {s['start_tier']}",
        "",
        f"{'time (s)':>15}  {'phase':10} {'tier':9} {'cap':>4} {'frames':>7} {'FPS':>7} {'work ms':>8}",
    ]
    for r in s["timeline"]:
        cap = str(r["cap_fps"]) if r["cap_fps"] else "-"
        lines.append(f"{r['start_s']:6.1f} - {r['end_s']:6.1f}  {r['phase']:10} {r['tier']:9} {cap:>4} "
                     f"{r['frames']:7d} {r['fps']:7.1f} {r['work_ms']:8.1f}")
    lines.append("")
    for w in s["switches"]:
        lines.append(f"tier switch at {w['t_s']:6.1f} s: {w['from_tier']} -> {w['to_tier']} "
                     f"(renderer rebuilt in {w['build_ms']:.0f} ms)")
    ph = ", ".join(f"{p['name']} {p['start_s']:.1f}-{p['end_s']:.1f} s" for p in s["phases"])
    lines.append(f"phases: {ph}")
    ended = " (interrupted)" if s.get("interrupted") else ""
    un = s["uncapped"]
    apart = (f" ({un['frames']} frames uncapped while the governor measured, {un['seconds']:.1f} s at "
             f"{un['fps']:.1f} FPS, apart)" if un["frames"] and un["frames"] < s["frames"] else "")
    lines.append(f"session{ended}: {s['frames']} frames in {s['duration_s']:.1f} s, {s['avg_fps'] or 0:.1f} FPS"
                 f"{apart}, frame p50 {s['p50_frame_ms']} ms, p99 {s['p99_frame_ms']} ms, work p50 "
                 f"{s['p50_work_ms']} ms; target {s['target_fps']} FPS, final tier {s['final_tier']}")
    up = s["upload"]
    sid = s["report"]["session_id"]
    if sid in up["delivered"]:
        state = "delivered" + (" (the service had it already)" if sid in up["duplicates"] else "")
    elif sid in up["rejected"]:
        state = "rejected by the service (kept under the queue's rejected/)"
    else:
        state = f"queued for the next start ({up['error'] or 'no server'})"
    lines.append(f"report {sid}: {state}")
    return "\n".join(lines)


def cmd_play(args: argparse.Namespace) -> int:
    from renderer.frame_size import MAX_SIZE
    from renderer.tiers import tier_names

    size = parse_size(args.size, max_side=MAX_SIZE)
    if not 0 < args.seconds <= 3600:
        raise UsageError("--seconds must be in (0, 3600]")
    if args.stable_window < 3:
        raise UsageError("--stable-window must be at least 3 (a slope needs three samples)")
    if args.stable_max is not None and not 0 < args.stable_max <= 3600:
        raise UsageError("--stable-max must be in (0, 3600]")
    slow = _slow(args.slow, tier_names())
    key = args.api_key or os.environ.get("FIDELITY_API_KEY", "")
    if args.server and not key:
        raise UsageError("--server needs an ingest key to post the report: --api-key or FIDELITY_API_KEY")
    if args.server and not re.match(r"^https?://", args.server):
        raise UsageError(f"--server {args.server!r}: expected an http:// or https:// URL")
    if args.gpu is not None and not args.gpu.strip():
        raise UsageError("--gpu: give a GL_RENDERER string, e.g. \"Adreno (TM) 640\"")
    if args.model != PLAY_MODEL:
        from renderer.skinning.gltf import GltfError
        from renderer.skinning.models import resolve

        try:
            resolve(args.model)
        except GltfError as exc:
            raise UsageError(f"--model: {exc}") from exc
    from client.state_dir import default_state_dir

    out = writable_dir(Path(args.out), "--out")
    state = writable_dir(Path(args.state_dir) if args.state_dir else default_state_dir(), "--state-dir")

    from client.play import PlayConfig, UnsupportedGPU, play
    from client.play_plot import plot_play

    cfg = PlayConfig(server=args.server, seconds=args.seconds, size=size, governor=args.governor,
                     state_dir=state, api_key=key, model=args.model, stable_window_s=args.stable_window,
                     stable_max_s=args.stable_max, slow_ms=slow, gpu=args.gpu)
    with progress_bar("play", args.seconds, unit="s", enabled=not args.json,
                      bar_format="{desc}: {percentage:3.0f}%|{bar}| {elapsed}<{remaining} {postfix}") as bar:
        def update(frac: float, status: str) -> None:
            bar.n = round(frac * args.seconds, 1)
            bar.set_postfix_str(status)

        log = (lambda _m: None) if args.json else bar.write
        try:
            res = play(cfg, progress=update, log=log)
        except UnsupportedGPU as exc:
            raise UsageError(f"this GPU cannot run the game: {exc}") from exc
        except KeyboardInterrupt:
            print("fidelity play: interrupted before the first frame: no session to report", file=sys.stderr)
            return EXIT_INTERRUPTED
    summary = res.summary()
    try:
        (out / "play.json").write_text(json.dumps(summary, indent=2))
        if args.json:
            print(json.dumps(summary, indent=2))
        else:
            print(format_timeline(summary))
        plot_play(res, out / "play.png")
        if not args.json:
            print(f"wrote {out / 'play.png'} and {out / 'play.json'}")
    except KeyboardInterrupt:  # the report is queued already; only the plot is lost
        return EXIT_INTERRUPTED
    return EXIT_INTERRUPTED if res.interrupted else 0
