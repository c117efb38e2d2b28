"""`fidelity shader-stats`: per tier, program and stage, the instruction columns a mobile GPU profiler
shows (full and half ALU, texture, conversions, flow control, moves, total), from glslang's SPIR-V
before or after spirv-opt; `--diff A B` what a tier switch changes, `--lint` the precision lint,
`--noop-example` the talk's no-op example.

`register(sub)` adds the command to the main parser. Bad input raises UsageError (the dispatcher prints
`fidelity shader-stats: error: ...` and exits 2); missing tools raise tools.ShaderToolsMissing, a
RuntimeError that names the Debian packages (the dispatcher exits 1).
"""

from __future__ import annotations

import argparse
import json
from dataclasses import dataclass
from typing import Any

from contracts.cli import UsageError


@dataclass(frozen=True)
class _Row:
    program: str
    stage: str
    file: str
    stats: Any  # spirv_counts.StageStats (imported lazily: the CLI starts without loading the compiler glue)


_HEAD = ("full", "half", "tex", "conv", "flow", "moves", "other", "total", "loop")


def _tier_names(names: list[str], flag: str) -> list[str]:
    from renderer.tiers import tier_names

    known = tier_names()
    for n in names:
        if n not in known:
            raise UsageError(f"{flag} {n!r}: unknown tier; choose one of: {', '.join(known)}")
    return names


def _rows(tier_name: str, ggx: bool) -> list[_Row]:
    from renderer.shader_stats.compile import compile_variant
    from renderer.shader_stats.spirv_counts import stage_stats
    from renderer.tiers import get_tier
    from renderer.variants import tier_programs

    rows = []
    for prog in tier_programs(get_tier(tier_name), ggx):
        for stage, file in (("vert", prog.vertex), ("frag", prog.fragment)):
            rows.append(_Row(prog.name, stage, file, stage_stats(compile_variant(file, prog.defines))))
    return rows


def _cells(d: dict[str, int], loop: int | None, signed: bool = False) -> str:
    vals = [d["full"], d["relaxed"], d["tex"], d["conv"], d["flow"], d["moves"], d["other"], d["total"]]
    fmt = "{:>+7d}" if signed else "{:>7d}"
    out = "".join(fmt.format(v) for v in vals)
    return out + (fmt.format(loop) if loop is not None else f"{'-':>7}")


def _header(first: str, width: int) -> str:
    return f"{first:<10}{'stage':<6}{'file':<{width}}" + "".join(f"{h:>7}" for h in _HEAD)


def _file_width(files: list[str]) -> int:
    return max([len(f) for f in files] + [4]) + 2


def _stage_json(r: _Row) -> dict[str, Any]:
    return {"program": r.program, "stage": r.stage, "file": r.file,
            "spirv": r.stats.before.as_dict(), "spirv_opt": r.stats.after.as_dict()}


def _legend(optimized: bool) -> str:
    which = ("after spirv-opt -O" if optimized
             else "glslang's SPIR-V, unoptimised (--optimized: after spirv-opt -O)")
    return (f"instructions per stage, {which}; half = RelaxedPrecision (mediump) ALU, conv = precision "
            "conversions (explicit + implicit boundaries), loop = the point-light loop's total "
            "(scaled by lights per tile in the workload export)")


def cmd_table(args: argparse.Namespace, tiers: list[str]) -> int:
    data = {t: _rows(t, args.ggx) for t in tiers}
    if args.json:
        print(json.dumps({"optimized": args.optimized, "ggx": args.ggx,
                          "tiers": {t: [_stage_json(r) for r in rows] for t, rows in data.items()}}, indent=2))
        return 0
    print(_legend(args.optimized))
    for t, rows in data.items():
        print(f"\ntier {t}{' (GGX reference)' if args.ggx else ''}")
        width = _file_width([r.file for rows in data.values() for r in rows])
        print(_header("program", width))
        for r in rows:
            ms = r.stats.pick(args.optimized)
            loop = ms.light_loop.total if any(lp.is_light_loop for lp in ms.loops) else None
            print(f"{r.program:<10}{r.stage:<6}{r.file:<{width}}{_cells(ms.counts.as_dict(), loop)}")
    return 0


def cmd_diff(args: argparse.Namespace, a: str, b: str) -> int:
    from renderer.tiers import get_tier

    rows_a = {(r.program, r.stage): r for r in _rows(a, args.ggx)}
    rows_b = {(r.program, r.stage): r for r in _rows(b, args.ggx)}
    keys = list(rows_b) + [k for k in rows_a if k not in rows_b]
    da, db = get_tier(a).defines(args.ggx), get_tier(b).defines(args.ggx)
    knobs = {k: [da.get(k), db.get(k)] for k in sorted(set(da) | set(db)) if da.get(k) != db.get(k)}
    out: list[dict[str, Any]] = []
    for key in keys:
        ra, rb = rows_a.get(key), rows_b.get(key)
        ca = ra.stats.pick(args.optimized) if ra else None
        cb = rb.stats.pick(args.optimized) if rb else None
        za = ca.counts.as_dict() if ca else None
        zb = cb.counts.as_dict() if cb else None
        base = za or {k: 0 for k in (zb or {})}
        new = zb or {k: 0 for k in base}
        delta = {k: new[k] - base[k] for k in base}
        la = ca.light_loop.total if ca else 0
        lb = cb.light_loop.total if cb else 0
        status = "both" if ra and rb else (f"only in {b}" if rb else f"only in {a}")
        out.append({"program": key[0], "stage": key[1], "file": (rb or ra).file if (rb or ra) else "",
                    "status": status, "a": za, "b": zb, "delta": delta, "loop_delta": lb - la})
    if args.json:
        print(json.dumps({"a": a, "b": b, "optimized": args.optimized, "defines_changed": knobs, "stages": out},
                         indent=2))
        return 0
    print(f"{a} -> {b}: {b} minus {a}, {_legend(args.optimized)}")
    print("defines changed: " + (", ".join(f"{k} {v[0]} -> {v[1]}" for k, v in knobs.items()) or "none"))
    width = _file_width([d["file"] for d in out])
    print(_header("program", width))
    for d in out:
        note = "" if d["status"] == "both" else f"  ({d['status']})"
        cells = _cells(d["delta"], d["loop_delta"], True)
        print(f"{d['program']:<10}{d['stage']:<6}{d['file']:<{width}}{cells}{note}")
    return 0


def cmd_lint(args: argparse.Namespace, tiers: list[str]) -> int:
    from renderer.shader_stats.compile import compile_variant
    from renderer.shader_stats.lint import explain, lint_stage
    from renderer.tiers import get_tier
    from renderer.variants import tier_programs

    groups: dict[tuple[str, str, str], dict[str, Any]] = {}
    for t in tiers:
        for prog in tier_programs(get_tier(t), args.ggx):
            for file in (prog.vertex, prog.fragment):
                for f in lint_stage(compile_variant(file, prog.defines), prog.name, file):
                    g = groups.setdefault((f.kind, f.where, f.message), {
                        **f.as_dict(), "variants": [], "kept": explain(f, args.ggx)})
                    g["variants"].append(f"{t}/{prog.name}")
    findings = list(groups.values())
    for g in findings:
        del g["program"], g["line"]  # per variant; `variants` lists them
    unexplained = [g for g in findings if not g["kept"]]
    summary = {kind: sum(1 for g in findings if g["kind"] == kind)
               for kind in ("full-on-mediump", "promoted", "conversion")}
    if args.json:
        print(json.dumps({"tiers": tiers, "ggx": args.ggx, "summary": summary,
                          "unexplained": len(unexplained), "findings": findings}, indent=2))
        return 0
    kinds = ", ".join(f"{n} {k}" for k, n in summary.items())
    print(f"precision lint, tiers {', '.join(tiers)}{' (GGX reference)' if args.ggx else ''}: {kinds}; "
          f"{len(unexplained)} without a reason on record")
    for g in sorted(findings, key=lambda g: (g["kind"] == "conversion", g["where"], g["message"])):
        variants = g["variants"]
        shown = ", ".join(variants[:4]) + (f" +{len(variants) - 4}" if len(variants) > 4 else "")
        print(f"\n{g['kind']:<16}{g['where']}  [{g['stage']}: {shown}]\n    {g['code']}\n    {g['message']}")
        if g["kept"]:
            print(f"    kept: {g['kept']}")
    return 0


def cmd_noop(args: argparse.Namespace) -> int:
    from renderer.shader_stats.noop_example import report, run

    ex = run()
    print(json.dumps(ex.as_dict(), indent=2) if args.json else report(ex))
    return 0


def cmd_shader_stats(args: argparse.Namespace) -> int:
    modes = [m for m, on in (("--diff", args.diff is not None), ("--lint", args.lint),
                             ("--noop-example", args.noop_example)) if on]
    if len(modes) > 1:
        raise UsageError(f"{' and '.join(modes)} cannot be combined: choose one")
    if args.diff is not None:
        if args.tier is not None:
            raise UsageError("--diff names its two tiers; drop --tier")
        a, b = _tier_names(list(args.diff), "--diff")
        return cmd_diff(args, a, b)
    if args.noop_example:
        if args.tier is not None or args.ggx:
            raise UsageError("--noop-example compiles its own two shaders; drop --tier/--ggx")
        return cmd_noop(args)
    from renderer.tiers import tier_names

    tiers = _tier_names([args.tier], "--tier") if args.tier is not None else tier_names()
    return cmd_lint(args, tiers) if args.lint else cmd_table(args, tiers)


def register(sub: argparse._SubParsersAction) -> argparse.ArgumentParser:  # type: ignore[type-arg]
    p = sub.add_parser("shader-stats", help="per-tier shader instruction statistics from glslang/SPIRV-Tools",
                       description=__doc__.split("\n\n")[0] if __doc__ else None)
    p.add_argument("--tier", help="one tier (default: every tier)")
    p.add_argument("--json", action="store_true",
                   help="machine-readable output (before and after spirv-opt both)")
    p.add_argument("--optimized", action="store_true",
                   help="count after spirv-opt -O (default: glslang's output)")
    p.add_argument("--ggx", action="store_true", help="the GGX reference variants instead of the shipping ones")
    p.add_argument("--diff", nargs=2, metavar=("TIER_A", "TIER_B"), help="what switching from A to B changes")
    p.add_argument("--lint", action="store_true",
                   help="precision lint: highp work on mediump data, conversions")
    p.add_argument("--noop-example", action="store_true",
                   help="the talk's no-op example: bone matrices indexed in place vs copied to locals")
    p.set_defaults(func=cmd_shader_stats)
    return p
