"""The `fidelity vfx` subcommands: `bake` (sheets + JSON) and `compare` (quality table, JSON, PNG strip).

`register(sub)` adds them to the main parser; bad input raises UsageError, which the dispatcher prints as
`fidelity vfx: error: ...` with exit status 2. Progress bars go to stderr, results to stdout.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

from contracts.cli import UsageError, check_output, progress, writable_dir


def _checked(frames: int, size: int) -> None:
    from renderer.vfx import bake

    try:
        bake.check_params(frames, size)
    except ValueError as exc:  # its message starts with the parameter's name
        raise UsageError(f"--{exc}") from exc


def cmd_bake(args: argparse.Namespace) -> int:
    from renderer.vfx import bake  # scipy and the simulation load only when a command runs

    _checked(args.frames, args.size)
    out = writable_dir(Path(args.out), "--out")
    with progress(f"baking {args.frames} frames of {args.size} px", bake.bake_steps(args.frames),
                  enabled=not args.json) as update:
        book = bake.bake(args.frames, args.size, args.seed, progress=update)
    try:
        paths = bake.write(book, out)
    except OSError as exc:
        raise UsageError(f"--out {out}: cannot write the sheets ({exc.strerror or exc})") from exc
    m = book.meta
    w, h = m.sheet_px
    if args.json:
        sys.stdout.write(json.dumps({"files": [str(p) for p in paths], **m.to_json()}, indent=2) + "\n")
        return 0
    for p in paths:
        print(p)
    print(f"{m.frames} frames of {m.size} px in a {m.cols}x{m.rows} sheet ({w}x{h} px), seed {m.seed}, "
          f"mv_scale {m.mv_scale:.6f} frame-UV per frame")
    return 0


def cmd_compare(args: argparse.Namespace) -> int:
    from renderer.vfx import bake, compare

    strip = Path(args.out) if args.out else None
    if strip is not None:
        if strip.suffix.lower() != ".png":
            raise UsageError(f"--out {strip}: the strip is a PNG, name it *.png")
        try:  # its folder must exist: a typo in it is an error, not a new folder
            check_output(str(strip))
        except UsageError as exc:
            raise UsageError(f"--out {exc}") from None
    book = None
    if args.sheet:
        try:
            book = bake.load(Path(args.sheet))
        except bake.SheetError as exc:
            raise UsageError(f"--sheet: {exc}") from exc
    else:
        _checked(args.frames, args.size)
    frames = book.meta.frames if book else args.frames
    total = (0 if book else bake.bake_steps(frames)) + compare.compare_steps()
    with progress("comparing", total, enabled=not args.json) as update:
        try:
            result = compare.compare(args.frames, args.size, args.seed, book=book, progress=update)
        except ValueError as exc:
            raise UsageError(str(exc)) from exc
        if strip is not None:
            try:
                compare.write_strip(result.book, strip)
            except OSError as exc:
                raise UsageError(f"--out {strip}: cannot write ({exc.strerror or exc})") from exc
    if args.json:
        doc = compare.to_json(result)
        if strip is not None:
            doc["strip"] = str(strip)
        sys.stdout.write(json.dumps(doc, indent=2) + "\n")
    else:
        print(compare.format_table(result))
        if strip is not None:
            print(f"strip: {strip}")
    return 0


def register(sub: argparse._SubParsersAction) -> argparse.ArgumentParser:  # type: ignore[type-arg]
    """Add `vfx bake` and `vfx compare` to the main parser's subcommands; returns the `vfx` parser."""
    p = sub.add_parser("vfx", help="flipbook VFX with motion vectors: bake sheets, measure the quality gain",
                       description="Bake a flipbook and its motion-vector sheet from a simulated source "
                       "effect, and compare step, cross-fade and motion-vector interpolation against it.")
    vsub = p.add_subparsers(dest="vfx_command", metavar="SUBCOMMAND", required=True)

    def common(q: argparse.ArgumentParser, size: int) -> None:
        q.add_argument("--frames", type=int, default=16, help="flipbook frames over the 1 s effect (16)")
        q.add_argument("--size", type=int, default=size, help=f"frame size in px, a power of two ({size})")
        q.add_argument("--seed", type=int, default=0, help="seed of the source effect (default 0)")

    b = vsub.add_parser("bake", help="write color.png, motion.png and flipbook.json")
    common(b, 256)
    b.add_argument("--out", default="out/vfx", help="output directory, created if missing (default out/vfx)")
    b.add_argument("--json", action="store_true", help="print the files and the sheet's metadata as JSON")
    b.set_defaults(func=cmd_bake)

    c = vsub.add_parser("compare", help="PSNR/SSIM of step, cross-fade and motion vectors vs the source")
    common(c, 128)
    c.add_argument("--sheet", metavar="DIR", help="score a baked flipbook (its seed re-simulates the source)")
    c.add_argument("--json", action="store_true", help="print the result as JSON")
    c.add_argument("--out", metavar="STRIP.png", help="also write a labelled PNG strip of one in-between frame")
    c.set_defaults(func=cmd_compare)
    return p
