"""The `fidelity skin` subcommands: `bake` (animation textures, their sizes and errors, the accuracy
report) and `models` (what model names resolve here).

`register(sub)` adds them to the main parser; bad input raises UsageError, which the dispatcher prints
as `fidelity skin: error: ...` with exit status 2. Progress bars go to stderr, results to stdout.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np

from contracts.cli import UsageError, progress_bar, writable_dir
from renderer.skinning import accuracy, models
from renderer.skinning import bake as bakes
from renderer.skinning.gltf import GltfError, SkinnedModel


def resolve_model(args: argparse.Namespace) -> SkinnedModel:
    if args.model and args.model_opt and args.model != args.model_opt:
        raise UsageError(f"two models given: {args.model!r} and --model {args.model_opt!r}")
    name = args.model or args.model_opt
    try:
        return models.resolve(name) if name else models.arena_unit()
    except GltfError as exc:
        raise UsageError(str(exc)) from exc


def bake_params(args: argparse.Namespace) -> tuple[str, int]:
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
    method, rate = bake_params(args)
    out = writable_dir(Path(args.out), "--out") if args.out else None
    model = resolve_model(args)
    try:
        b = bakes.bake(model, method, rate, half=not args.float32)
    except bakes.BakeError as exc:
        raise UsageError(str(exc)) from exc
    ref = accuracy.reference_at(model, args.samples, args.seed)
    row = accuracy.measure(ref, b, filtered=method == "dq")
    rows: list[accuracy.Row] = []
    if args.report:
        with progress_bar("accuracy", sum(1 for _ in accuracy.combos()), "bake", enabled=not args.json) as bar:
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


def cmd_models(args: argparse.Namespace) -> int:
    names = models.available()
    if args.json:
        print(json.dumps({"assets": str(models.assets_dir()), "models": names}))
    else:
        print(f"assets folder {models.assets_dir()}")
        for n in names:
            print(f"  {n}{'' if n in models.GENERATED else ' (shared asset)'}")
    return 0


def register(sub: argparse._SubParsersAction) -> argparse._SubParsersAction:  # type: ignore[type-arg]
    """Add `skin bake` and `skin models` to the main parser's subcommands; returns the `skin` group's
    subcommands, to which `renderer.crowd_cli` adds `skin render` (it needs the arena renderer, which
    sits above this package)."""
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
    b.add_argument("--float32", action="store_true",
                   help="RGBA32F textures instead of RGBA16F (filtering them needs OES_texture_float_linear "
                   "on GLES 3.0)")
    b.add_argument("--report", action="store_true",
                   help="also the accuracy table of every method, rate and format, with texture sizes")
    b.add_argument("--samples", type=int, default=24, help="random times of the error measurement (24)")
    b.add_argument("--seed", type=int, default=0, help="seed of the random times (0)")
    b.add_argument("--json", action="store_true", help="print the result as JSON")
    b.add_argument("--out", metavar="DIR", help="write the textures (.bin) and their manifest (.json)")
    b.set_defaults(func=cmd_bake)
    m = ssub.add_parser("models", help="model names that resolve here")
    m.add_argument("--json", action="store_true", help="print the result as JSON")
    m.set_defaults(func=cmd_models)
    return ssub
