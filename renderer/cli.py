"""The renderer's subcommands: `tiers`, `render` (frames, JSON figures, contact sheet), `workload export`."""

from __future__ import annotations

import argparse
import json
import os
from pathlib import Path

from contracts import cli
from contracts.cli import UsageError, check_output
from renderer.frame_size import MAX_SIZE


def parse_size(text: str) -> tuple[int, int]:
    return cli.parse_size(text, max_side=MAX_SIZE)


def measured_size(text: str) -> tuple[int, int]:
    """A size for commands that score frames by SSIM (the contact sheet, --compare, the export):
    scikit-image's definition crops the window's border, so a side of 2 x BORDER px or less has
    nothing left to score; refused up front, not after rendering every tier."""
    from renderer.image_metrics import BORDER

    size = parse_size(text)
    if min(size) <= 2 * BORDER:
        raise UsageError(f"--size {text}: each side must be over {2 * BORDER} px "
                         f"(SSIM crops {BORDER} px at each border)")
    return size


def _tier(name: str):  # type: ignore[no-untyped-def]
    from renderer.tiers import UnknownTier, get_tier

    try:
        return get_tier(name)
    except UnknownTier as exc:
        raise UsageError(str(exc)) from exc


def _context():  # type: ignore[no-untyped-def]
    from renderer.context import shared_context

    return shared_context()


# -- tiers ------------------------------------------------------------------------------------
def cmd_tiers(args: argparse.Namespace) -> int:
    from renderer.tiers import load_tiers

    tiers = load_tiers().tiers
    if args.json:
        print(json.dumps([{"name": t.name, **t.knobs(), "defines": t.defines()} for t in tiers], indent=2))
        return 0
    keys = list(tiers[0].knobs())
    width = max(len(k) for k in keys)
    print(f"{'knob':{width}}  " + "  ".join(f"{t.name:>14}" for t in tiers))
    for k in keys:
        print(f"{k:{width}}  " + "  ".join(f"{t.knobs()[k]!s:>14}" for t in tiers))
    return 0


# -- render -----------------------------------------------------------------------------------
def cmd_render(args: argparse.Namespace) -> int:
    size = measured_size(args.size) if args.compare or args.contact_sheet else parse_size(args.size)
    if args.frames < 1 or args.frames > 10_000:
        raise UsageError("--frames must be 1..10000")
    if args.compare:
        from renderer.comparisons import report

        rows = [c.to_dict() for c in report(_context(), size)]
        if args.json:
            print(json.dumps(rows, indent=2))
        else:
            print(f"ultra at {size[0]}x{size[1]} (render scale 1), views battle@1s and close@4s")
            print(f"{'comparison':44} {'PSNR dB':>8} {'SSIM':>7}  per-fragment ALU")
            for r in rows:
                alu = (f"{r['alu_blinn_phong']:.0f} vs {r['alu_ggx']:.0f} (ratio {r['alu_ratio']:.2f})"
                       if "alu_ggx" in r else f"{r['alu']:.0f} vs {r['alu_srgb']:.0f}")
                print(f"{r['name']:44} {r['psnr_db']:8.2f} {r['ssim']:7.4f}  {alu}")
        return 0
    if args.contact_sheet:
        out = check_output(args.contact_sheet)
        from renderer.contact_sheet import contact_sheet

        info = contact_sheet(_context(), out, size, camera=args.camera, t=args.time, progress=not args.json)
        if args.json:
            print(json.dumps(info, indent=2))
        else:
            print(f"contact sheet written to {out}")
        return 0
    tier = _tier(args.tier)
    out = check_output(args.out) if args.out else None
    from renderer.scene import load_arena

    cameras = [c.name for c in load_arena().cameras]
    if args.camera not in cameras:
        raise UsageError(f"unknown camera {args.camera!r}; choose one of: {', '.join(cameras)}")
    from renderer.arena_renderer import ArenaRenderer
    from renderer.context import describe

    ctx = _context()
    r = ArenaRenderer(ctx, tier, size, shading_ggx=args.ggx)
    try:
        frame, timing = r.render_timed(args.frames, args.time, args.camera)
    finally:
        r.release()
    if out:
        from renderer.credits import arena_credit, save_png

        save_png(frame.image, out, arena_credit(frame.unit_model))
    doc = {"tier": tier.name, "camera": args.camera, "time_s": args.time, "frames": args.frames,
           "shading": "ggx" if args.ggx else "blinn-phong",
           **timing.to_dict(), **frame.to_dict()}
    if args.json:
        print(json.dumps(doc, indent=2))
    else:
        tot = doc["totals"]
        assert isinstance(tot, dict)
        gpu = "no timer reading" if timing.gpu_ms is None else f"GPU {timing.gpu_ms:.2f} ms/frame"
        print(f"{tier.name} at {size[0]}x{size[1]} (render {frame.render_size[0]}x{frame.render_size[1]}), "
              f"camera {args.camera}, t={args.time}s, median of {args.frames} on {describe(ctx)['renderer']}: "
              f"{gpu} (timer query: the frame's passes and resolve), read-back and upsample "
              f"{timing.readback_ms:.2f} ms, wall {timing.wall_ms:.2f} ms")
        print(f"{'pass':8} {'draws':>5} {'inst':>5} {'verts':>7} {'frags':>9} {'cover':>6} {'alu/frag':>8} "
              f"{'fp16':>5} {'tex/frag':>8} {'written':>10} {'read':>10}")
        for p in frame.passes:
            print(f"{p.name:8} {p.draw_calls:5} {p.instances:5} {p.vertices:7} {p.fragments:9} "
                  f"{p.coverage:6.3f} {p.alu_per_fragment:8.1f} {p.fp16_fraction:5.2f} "
                  f"{p.tex_per_fragment:8.2f} {p.bytes_written:10} {p.bytes_read:10}")
        print(f"lights per tile {frame.lights_per_tile:.2f}; totals {tot}")
        if out:
            print(f"frame written to {out}")
    return 0


# -- workload export ----------------------------------------------------------------------------
def cmd_workload_export(args: argparse.Namespace) -> int:
    from renderer.tiers import load_tiers
    from renderer.workload_export import WORKLOAD_FILE, export

    size = measured_size(args.size)
    out = Path(args.out) if args.out else WORKLOAD_FILE
    if not out.parent.is_dir() or not os.access(out.parent, os.W_OK):
        raise UsageError(f"{str(out)!r}: directory does not exist or is not writable")
    bar = cli.progress_bar("rendering tiers", len(load_tiers().tiers), "tier", enabled=not args.json)

    def step(name: str) -> None:
        bar.set_postfix_str(name)
        bar.update(1)

    doc = export(_context(), out, size, progress=step)
    bar.close()
    if args.json:
        print(json.dumps({**doc, "written_to": str(out)}, indent=2))
    else:
        for t in doc["tiers"]:  # type: ignore[attr-defined]
            print(f"{t['name']:9} quality {t['quality']:.4f}  " + "  ".join(
                f"{p['name']}: cover {p['coverage']:.3f} alu {p['alu_flops']:.0f}" for p in t["passes"]))
        print(f"written to {out}")
    return 0


def register(sub: argparse._SubParsersAction) -> argparse._SubParsersAction:  # type: ignore[type-arg]
    """Returns the `workload` group's subparsers (other packages add their actions to it)."""
    from renderer.tiers import tier_names

    p = sub.add_parser("tiers", help="the renderer's quality tiers and their knobs")
    p.add_argument("--json", action="store_true", help="print the tiers, their knobs and #defines as JSON")
    p.set_defaults(func=cmd_tiers)

    p = sub.add_parser("render",
                       help="render the arena headless (EGL): a PNG, per-pass figures, a contact sheet")
    p.add_argument("--tier", default="ultra", help=f"one of {', '.join(tier_names())} (default ultra)")
    p.add_argument("--size", default="1280x720", help="output WIDTHxHEIGHT (default 1280x720)")
    p.add_argument("--frames", type=int, default=1,
                   help="frames to time, 1/30 s apart, after one untimed warm-up frame (default 1)")
    p.add_argument("--time", type=float, default=1.0, help="scene time of the first frame, s")
    p.add_argument("--camera", default="battle",
                   help="battle (default), flank, close, or glint (the sun's highlight on a wet patch)")
    p.add_argument("--ggx", action="store_true", help="GGX reference shading instead of Blinn-Phong")
    p.add_argument("--out", metavar="PNG", help="write the last frame")
    p.add_argument("--contact-sheet", metavar="PNG",
                   help="all tiers side by side plus GGX/Blinn-Phong and gamma/sRGB crops")
    p.add_argument("--compare", action="store_true",
                   help="image error of Blinn-Phong vs GGX and of gamma 2.0 vs true sRGB, with ALU counts")
    p.add_argument("--json", action="store_true", help="print the frame's workload figures as JSON")
    p.set_defaults(func=cmd_render)

    p = sub.add_parser("workload", help="the measured tier workload the simulator reads")
    wsub = p.add_subparsers(dest="workload_command", metavar="ACTION", required=True)
    e = wsub.add_parser("export", help="render every tier, measure it, write the workload file")
    e.add_argument("--out", help="output TOML (default: contracts/data/arena_workload.toml)")
    e.add_argument("--size", default="960x540", help="output size of the measurement (default 960x540)")
    e.add_argument("--json", action="store_true", help="print the exported workload as JSON")
    e.set_defaults(func=cmd_workload_export)
    return wsub
