"""`fidelity skin render`: the crowd of N skinned units in the arena, one instanced draw (or the CPU
baseline), timed. It lives above the arena renderer (which draws the crowd with `renderer.skinning`),
so the skinning package never imports the arena renderer."""

from __future__ import annotations

import argparse
import json

from contracts.cli import UsageError, check_output
from renderer.cli import parse_size
from renderer.skinning.cli import bake_params, resolve_model


def cmd_render(args: argparse.Namespace) -> int:
    """The crowd in the arena: N units of MODEL, one instanced draw (or the CPU baseline), timed."""

    size = parse_size(args.size)
    out = check_output(args.out) if args.out else None
    if args.method not in ("dq", "matrix", "cpu"):
        raise UsageError(f"--method {args.method!r}: expected dq, matrix or cpu")
    if not 1 <= args.units <= 1024:
        raise UsageError(f"--units {args.units}: expected 1..1024")
    if not 1 <= args.frames <= 1000:
        raise UsageError(f"--frames {args.frames}: expected 1..1000")
    bake_method = "matrix" if args.method == "cpu" else args.method  # the CPU path skins from the palette
    _, rate = bake_params(argparse.Namespace(rate=args.rate, method=bake_method, samples=24))
    model = resolve_model(args)
    from renderer.arena_renderer import ArenaRenderer
    from renderer.context import shared_context
    from renderer.credits import arena_credit, save_png
    from renderer.scene import load_arena
    from renderer.tiers import get_tier

    tier = get_tier(args.tier).model_copy(update={"skinning": args.method, "anim_sample_rate": rate,
                                                  "skin_influences": args.influences})
    arena = load_arena().model_copy(update={"units": args.units})
    name = args.model or args.model_opt or None
    r = ArenaRenderer(shared_context(), tier, size, arena=arena, unit_model=name)
    try:
        frame, timing = r.render_timed(args.frames, 1.0, args.camera)
    finally:
        r.release()
    if out:
        save_png(frame.image, out, arena_credit(frame.unit_model))
    units = next(p for p in frame.passes if p.name == "units")
    doc = {"model": model.name, "units": args.units, "method": args.method, "fps": rate,
           "influences": args.influences, **timing.to_dict(),
           "bytes_uploaded_per_frame": frame.bytes_uploaded, "units_pass": {
               "draw_calls": units.draw_calls, "instances": units.instances, "vertices": units.vertices,
               "triangles": units.primitives, "fragments": units.fragments,
               "alu_per_vertex": units.alu_per_vertex}}
    if args.json:
        print(json.dumps(doc, indent=2))
    else:
        print(f"{args.units} x {model.name} ({args.method}, {rate}/s, {args.influences} influences) at "
              f"{size[0]}x{size[1]}: {_gpu(timing.gpu_ms)}, read-back {timing.readback_ms:.2f} ms (medians of "
              f"{args.frames}), "
              f"{units.draw_calls} draw call, {units.primitives} triangles, "
              f"{frame.bytes_uploaded} bytes uploaded per frame")
        if out:
            print(f"frame written to {out}")
    return 0


def _gpu(ms: float | None) -> str:
    return "no GPU timer reading" if ms is None else f"GPU {ms:.2f} ms/frame (timer query)"


def register(skin_sub: argparse._SubParsersAction) -> None:  # type: ignore[type-arg]
    r = skin_sub.add_parser("render", help="render the crowd in the arena: N units, one instanced draw")
    r.add_argument("model", nargs="?", help="model name or .glb/.gltf path (default: the arena's unit)")
    r.add_argument("--model", dest="model_opt", metavar="NAME_OR_PATH", help="the same as MODEL")
    r.add_argument("--units", type=int, default=40, help="units in the crowd (default 40)")
    r.add_argument("--method", default="dq", help="dq, matrix or cpu (default dq)")
    r.add_argument("--rate", "--fps", default="15", help="samples per second: 15, 30 or 60 (default 15)")
    r.add_argument("--influences", type=int, choices=(1, 2, 4), default=4, help="bones per vertex (4)")
    r.add_argument("--tier", default="ultra", help="the rest of the arena's settings (default ultra)")
    r.add_argument("--size", default="1280x720", help="output WIDTHxHEIGHT (default 1280x720)")
    r.add_argument("--camera", default="close", help="battle, flank, close (default) or glint")
    r.add_argument("--frames", type=int, default=5, help="frames to time (default 5)")
    r.add_argument("--out", metavar="PNG", help="write the last frame")
    r.add_argument("--json", action="store_true", help="print the timing and the units pass as JSON")
    r.set_defaults(func=cmd_render)
