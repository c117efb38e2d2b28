"""The `fidelity skin` subcommands: `bake` (animation textures, their sizes and errors, the accuracy
report) and `models` (what model names resolve here).

`register(sub)` adds them to the main parser; bad input raises UsageError, which the dispatcher prints
as `fidelity skin: error: ...` with exit status 2. Progress bars go to stderr, results to stdout.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
from pathlib import Path

import numpy as np

from renderer.skinning import accuracy, models
from renderer.skinning import bake as bakes
from renderer.skinning.gltf import GltfError, SkinnedModel


class UsageError(Exception):
    """Bad input from the user: reported as one line and exit status 2."""


def _model(args: argparse.Namespace) -> SkinnedModel:
    if args.model and args.model_opt and args.model != args.model_opt:
        raise UsageError(f"two models given: {args.model!r} and --model {args.model_opt!r}")
    name = args.model or args.model_opt
    try:
        return models.resolve(name) if name else models.arena_unit()
    except GltfError as exc:
        raise UsageError(str(exc)) from exc


def _params(args: argparse.Namespace) -> tuple[str, int]:
    try:
        rate = int(args.rate)
    except ValueError:
        raise UsageError(f"--rate {args.rate!r}: expected one of {', '.join(map(str, bakes.RATES))}") from None
    try:
        bakes.check(args.method, rate)
    except bakes.BakeError as exc:
        flag = "--method" if str(exc).startswith("method") else "--rate"
        raise UsageError(f"{flag}: {exc}") from exc
    if not 1 <= args.samples <= 4096:
        raise UsageError(f"--samples {args.samples}: expected 1..4096 random times")
    return args.method, rate


def _writable_dir(path: str) -> Path:
    p = Path(path)
    if p.exists() and not p.is_dir():
        raise UsageError(f"--out {path!r}: exists and is not a directory")
    try:
        p.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise UsageError(f"--out {path!r}: cannot create it ({exc.strerror})") from exc
    if not os.access(p, os.W_OK):
        raise UsageError(f"--out {path!r}: not writable")
    return p


def write_bake(b: bakes.Bake, model: SkinnedModel, out: Path) -> list[Path]:
    """Raw little-endian textures (rows = joints, RGBA per texel) plus a JSON manifest of the layout."""
    stem = f"{model.name}_{b.method}_{b.rate}{'_f16' if b.half else ''}"
    files = []
    for i, tex in enumerate(b.textures):
        path = out / f"{stem}.tex{i}.bin"
        path.write_bytes(np.ascontiguousarray(tex).astype(tex.dtype.newbyteorder("<")).tobytes())
        files.append(path)
    manifest = out / f"{stem}.json"
    manifest.write_text(json.dumps({"model": model.name, **b.describe(),
                                    "files": [f.name for f in files]}, indent=2) + "\n")
    return [manifest, *files]


def _progress(total: int):  # type: ignore[no-untyped-def]
    from tqdm import tqdm

    return tqdm(total=total, desc="accuracy", file=sys.stderr, unit="bake", leave=False, disable=None)


def _summary(model: SkinnedModel, b: bakes.Bake, row: accuracy.Row) -> list[str]:
    mesh = model.mesh
    lines = [
        f"model {model.name}: {model.joint_count} joints, {mesh.vertex_count} vertices, "
        f"{len(model.primitives)} primitive(s), {len(model.clips)} clip(s); "
        f"bbox diagonal {mesh.bbox_diagonal:.3f}",
        f"bake {b.method} {b.rate}/s {b.format}: {len(b.textures)} textures of {b.width} x {b.height} texels, "
        f"{b.texture_bytes} bytes each, {b.total_bytes} bytes",
    ]
    for c in b.clips:
        lines.append(f"  clip {c.name}: U = {c.start} + tau * {c.rate} (tau 0..{c.duration:.3f} s), "
                     f"{c.samples} samples")
    if b.scaled:
        lines.append(f"  stretch texture: off-diagonal residual {b.stretch_residual:.2e}")
    lines.append(f"error ({row.variant}, {row.reads} reads/influence) vs exact {b.method}: "
                 f"max {100 * row.max:.4f} %, rms {100 * row.rms:.4f} % of the diagonal; "
                 f"vs glTF LBS: max {100 * row.lbs_max:.4f} %, rms {100 * row.lbs_rms:.4f} %")
    return lines


def cmd_bake(args: argparse.Namespace) -> int:
    method, rate = _params(args)
    out = _writable_dir(args.out) if args.out else None
    model = _model(args)
    try:
        b = bakes.bake(model, method, rate, half=args.half)
    except bakes.BakeError as exc:
        raise UsageError(str(exc)) from exc
    ref = accuracy.reference_at(model, args.samples, args.seed)
    row = accuracy.measure(ref, b, filtered=method == "dq")
    rows: list[accuracy.Row] = []
    if args.report:
        with _progress(sum(1 for _ in accuracy.combos())) as bar:
            rows = accuracy.table(model, samples=args.samples, seed=args.seed, progress=bar.update)
    files = write_bake(b, model, out) if out else []
    if args.json:
        doc: dict[str, object] = {"model": model.name, "joints": model.joint_count,
                                  "vertices": model.mesh.vertex_count, "bake": b.describe(),
                                  "error": row.as_dict(), "files": [str(f) for f in files]}
        if args.report:
            doc["report"] = [r.as_dict() for r in rows]
        print(json.dumps(doc, indent=2))
        return 0
    print("\n".join(_summary(model, b, row)))
    if args.report:
        print(f"\naccuracy at {args.samples} random times (seed {args.seed}); filtered reads with "
              f"{accuracy.HARDWARE_FILTER_BITS}-bit weights; % of the bbox diagonal")
        print(accuracy.format_table(rows))
    for f in files:
        print(f"written {f}")
    if model.name in models.ASSET_MODELS:
        print(f"model credit: {models.CREDIT}")
    return 0


def cmd_render(args: argparse.Namespace) -> int:
    """The crowd in the arena: N units of MODEL, one instanced draw (or the CPU baseline), timed."""

    from renderer.cli import UsageError as RenderUsage
    from renderer.cli import check_output, parse_size

    try:
        size = parse_size(args.size)
        out = check_output(args.out) if args.out else None
    except RenderUsage as exc:
        raise UsageError(str(exc)) from exc
    if args.method not in ("dq", "matrix", "cpu"):
        raise UsageError(f"--method {args.method!r}: expected dq, matrix or cpu")
    if not 1 <= args.units <= 1024:
        raise UsageError(f"--units {args.units}: expected 1..1024")
    if not 1 <= args.frames <= 1000:
        raise UsageError(f"--frames {args.frames}: expected 1..1000")
    bake_method = "matrix" if args.method == "cpu" else args.method  # the CPU path skins from the palette
    _, rate = _params(argparse.Namespace(rate=args.rate, method=bake_method, samples=24))
    model = _model(args)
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
        frame, ms = r.render_timed(args.frames, 1.0, args.camera)
    finally:
        r.release()
    if out:
        save_png(frame.image, out, arena_credit(frame.unit_model))
    units = next(p for p in frame.passes if p.name == "units")
    doc = {"model": model.name, "units": args.units, "method": args.method, "fps": rate,
           "influences": args.influences, "ms_per_frame_median": round(ms, 3),
           "bytes_uploaded_per_frame": frame.bytes_uploaded, "units_pass": {
               "draw_calls": units.draw_calls, "instances": units.instances, "vertices": units.vertices,
               "triangles": units.primitives, "fragments": units.fragments,
               "alu_per_vertex": units.alu_per_vertex}}
    if args.json:
        print(json.dumps(doc, indent=2))
    else:
        print(f"{args.units} x {model.name} ({args.method}, {rate}/s, {args.influences} influences) at "
              f"{size[0]}x{size[1]}: {doc['ms_per_frame_median']} ms/frame (median of {args.frames}), "
              f"{units.draw_calls} draw call, {units.primitives} triangles, "
              f"{frame.bytes_uploaded} bytes uploaded per frame")
        if out:
            print(f"frame written to {out}")
    return 0


def cmd_models(args: argparse.Namespace) -> int:
    names = models.available()
    if args.json:
        print(json.dumps({"assets": str(models.assets_dir()), "models": names}))
    else:
        print(f"assets folder {models.assets_dir()}")
        for n in names:
            print(f"  {n}{'' if n in models.GENERATED else ' (shared asset)'}")
    return 0


def register(sub: argparse._SubParsersAction) -> argparse.ArgumentParser:  # type: ignore[type-arg]
    """Add `skin bake` and `skin models` to the main parser's subcommands; returns the `skin` parser."""
    p = sub.add_parser("skin", help="GPU skinning: bake animation textures, their sizes and accuracy",
                       description="Bake a skinned glTF character's clips into matrix-palette or dual-"
                       "quaternion animation textures and measure the vertex error against the exact "
                       "reference.")
    ssub = p.add_subparsers(dest="skin_command", metavar="SUBCOMMAND", required=True)
    b = ssub.add_parser("bake", help="bake animation textures; sizes, clip U layout and errors")
    b.add_argument("model", nargs="?", help="model name (see `skin models`) or .glb/.gltf path "
                   "(default: CesiumMan when the assets exist, else the generated unit)")
    b.add_argument("--model", dest="model_opt", metavar="NAME_OR_PATH", help="the same as MODEL")
    b.add_argument("--rate", "--fps", default="15", help="samples per second: 15, 30 or 60 (default 15)")
    b.add_argument("--method", default="dq", help="dq or matrix (default dq)")
    b.add_argument("--half", action="store_true", help="RGBA16F textures instead of RGBA32F")
    b.add_argument("--report", action="store_true",
                   help="also the accuracy table of every method, rate and format, with texture sizes")
    b.add_argument("--samples", type=int, default=24, help="random times of the error measurement (24)")
    b.add_argument("--seed", type=int, default=0, help="seed of the random times (0)")
    b.add_argument("--json", action="store_true", help="print the result as JSON")
    b.add_argument("--out", metavar="DIR", help="write the textures (.bin) and their manifest (.json)")
    b.set_defaults(func=cmd_bake)
    r = ssub.add_parser("render", help="render the crowd in the arena: N units, one instanced draw")
    r.add_argument("model", nargs="?", help="model name or .glb/.gltf path (default: the arena's unit)")
    r.add_argument("--model", dest="model_opt", metavar="NAME_OR_PATH", help="the same as MODEL")
    r.add_argument("--units", type=int, default=40, help="units in the crowd (default 40)")
    r.add_argument("--method", default="dq", help="dq, matrix or cpu (default dq)")
    r.add_argument("--rate", "--fps", default="15", help="samples per second: 15, 30 or 60 (default 15)")
    r.add_argument("--influences", type=int, choices=(1, 2, 4), default=4, help="bones per vertex (4)")
    r.add_argument("--tier", default="ultra", help="the rest of the arena's settings (default ultra)")
    r.add_argument("--size", default="1280x720", help="output WIDTHxHEIGHT (default 1280x720)")
    r.add_argument("--camera", default="close", help="battle, flank or close (default close)")
    r.add_argument("--frames", type=int, default=5, help="frames to time (default 5)")
    r.add_argument("--out", metavar="PNG", help="write the last frame")
    r.add_argument("--json", action="store_true")
    r.set_defaults(func=cmd_render)

    m = ssub.add_parser("models", help="model names that resolve here")
    m.add_argument("--json", action="store_true")
    m.set_defaults(func=cmd_models)
    return p
