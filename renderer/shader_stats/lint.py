"""Precision lint over the optimised SPIR-V of a stage: the talk's rules "convert between precisions
sparingly" and "mediump where it suffices", checked on what the compiler produced.

It runs after spirv-opt because inlining and mem2reg turn every value flow into plain SSA def-use edges.
Findings, each with the GLSL line it came from (OpLine, kept through inlining by spirv-opt) mapped back
to its technique file, and the source-level names (OpName of inputs and uniforms, the variable a
line assigns in the unoptimised module) of the values involved:

- `full-on-mediump`: a full-precision arithmetic operation whose operands all come from mediump values
  (directly, or through other full-precision operations that do) and whose result flows only into
  mediump results. It costs FP32 rate and two conversions for nothing a mediump output can keep. In
  GLSL this happens when mediump values meet in a highp-declared function or variable.
- `promoted`: a full-precision operation that mixes mediump operands with a highp one and whose
  result is only used at mediump: the mediump operands are converted up and the result down again;
  converting the highp operand down once (if its range allows) would keep the whole operation at FP16.
- `conversion`: every precision conversion: an explicit OpFConvert-like instruction, or a value whose
  precision differs from its consumer's (spirv_counts.boundaries), with the direction.

A finding is not automatically a bug: the GGX reference stays highp on purpose (fp16 overflows at grazing
angles), and positions/UVs must be highp before they meet mediump data. `explain()` says why for the
known cases that the project keeps.
"""

from __future__ import annotations

import re
from collections.abc import Callable
from dataclasses import asdict, dataclass
from functools import lru_cache

from renderer.shader_source import SHADER_DIR
from renderer.shader_stats.compile import CompiledStage
from renderer.shader_stats.spirv import Instruction, Module
from renderer.shader_stats.spirv_counts import ARITHMETIC, MOVES, PRECISION_CONVERSIONS, boundaries, load

# full-precision sources by construction: their result is highp whatever the operands
_NOT_FROM_OPERANDS = frozenset({"OpConvertSToF", "OpConvertUToF", "OpBitcast", "OpLoad", "OpFunctionParameter"})
_VALUE_OPS = (ARITHMETIC | MOVES | {"OpPhi"}) - _NOT_FROM_OPERANDS
_SWIZZLE = "xyzw"
_INCLUDE = re.compile(r'^\s*#\s*include\s+"([^"]+)"', re.M)


@dataclass(frozen=True)
class Finding:
    kind: str  # full-on-mediump | promoted | conversion
    stage: str
    opcode: str
    line: int | None  # line of the assembled source
    where: str  # technique file:line when the line is found there
    code: str  # the GLSL line
    operands: tuple[str, ...]  # source-level names of the values involved
    message: str
    program: str = ""

    def as_dict(self) -> dict[str, object]:
        return asdict(self)


class _Flow:
    """Origins and sinks of the float values of one SSA module (greatest fixed points, so loop-carried
    phis do not make a value look highp-fed just because it feeds itself)."""

    def __init__(self, m: Module) -> None:
        self.m = m
        self.defs = {i.result: i for f in m.functions for i in f.instructions() if i.result}
        self.origin_relaxed = self._origins()
        self.sink_relaxed = self._sinks()

    def operands(self, inst: Instruction) -> list[str]:
        m = self.m
        ids = m.ext_args(inst) if inst.opcode == "OpExtInst" else inst.ids()
        return [o for o in ids if m.is_float(o) and not m.is_constant(o)]

    def _full_values(self) -> list[Instruction]:
        m = self.m
        return [i for i in self.defs.values()
                if i.result and m.is_float(i.result) and not m.relaxed(i.result)]

    def _fixpoint(self, start: Callable[[Instruction], bool],
                  keep: Callable[[Instruction, dict[str, bool]], bool]) -> dict[str, bool]:
        """Every full-precision value starts as `start` says and is cleared while `keep` fails, until
        nothing changes (a greatest fixpoint over the value graph, cycles through phis included)."""
        full = self._full_values()
        state = {i.result: start(i) for i in full if i.result}
        changed = True
        while changed:
            changed = False
            for inst in full:
                rid = inst.result
                if rid is None or not state[rid]:
                    continue
                if not keep(inst, state):
                    state[rid] = False
                    changed = True
        return state

    def _origins(self) -> dict[str, bool]:
        """Values computed only from relaxed values (or other such values)."""
        m = self.m
        return self._fixpoint(lambda i: i.opcode in _VALUE_OPS,
                              lambda i, st: all(m.relaxed(o) or st.get(o, False) for o in self.operands(i)))

    def _sinks(self) -> dict[str, bool]:
        """Values used only by relaxed results (or other such values)."""
        m = self.m
        uses = lambda i: m.uses.get(i.result or "", [])  # noqa: E731
        return self._fixpoint(lambda i: bool(uses(i)),
                              lambda i, st: all(self._use_relaxed(u, st) for u in uses(i)))

    def _use_relaxed(self, use: Instruction, state: dict[str, bool]) -> bool:
        m = self.m
        if use.opcode == "OpStore":
            return m.pointer_relaxed(use.operands[0])
        if use.result is None or not m.is_float(use.result) or use.opcode not in _VALUE_OPS:
            return False  # a comparison, a texture coordinate, an int conversion, a call: needs the bits
        return m.relaxed(use.result) or state.get(use.result, False)


class _Names:
    def __init__(self, m: Module, before: Module, compiled: CompiledStage,
                 files: frozenset[str] | None) -> None:
        self.m = m
        self.compiled = compiled
        self.files = files
        # the variables each source line stores to, from the unoptimised module (where locals still exist)
        self.assigned: dict[int, list[str]] = {}
        for fn in before.functions:
            for inst in fn.instructions():
                if inst.opcode == "OpStore" and inst.line is not None:
                    root = before.root_variable(inst.operands[0])
                    name = before.names.get(root, "")
                    if name and not name.startswith("param") and name not in self.assigned.get(inst.line, []):
                        self.assigned.setdefault(inst.line, []).append(name)

    def where(self, inst: Instruction) -> str:
        return _where(self.compiled.source_line(inst.line), inst.line, self.files)

    def op(self, inst: Instruction) -> str:
        return self.m.ext_name(inst) or inst.opcode[2:]

    def describe(self, value: str, depth: int = 0) -> str:
        m = self.m
        if value in m.names:
            return m.names[value]
        inst = m.by_id.get(value)
        if inst is None or depth > 4:
            return value
        if inst.opcode == "OpLoad":
            root = m.root_variable(inst.operands[0])
            return m.names.get(root, value)
        if inst.opcode == "OpCompositeExtract" and len(inst.operands) == 2:
            base = self.describe(inst.operands[0], depth + 1)
            t = m.type_of(inst.operands[0])
            idx = int(inst.operands[1])
            vector = t is not None and t.kind == "vector" and idx < 4
            return f"{base}.{_SWIZZLE[idx]}" if vector else f"{base}[{idx}]"
        if inst.opcode == "OpVectorShuffle" and len(inst.operands) > 2 and inst.operands[0] == inst.operands[1]:
            comps = inst.operands[2:]
            if all(c.isdigit() and int(c) < 4 for c in comps):
                swizzle = "".join(_SWIZZLE[int(c)] for c in comps)
                return f"{self.describe(inst.operands[0], depth + 1)}.{swizzle}"
        names = self.assigned.get(inst.line or -1, [])
        if names:
            return f"{self.op(inst)} for {'/'.join(names)}"
        return f"{self.op(inst)} at {self.where(inst)}" if inst.line else self.op(inst)


@lru_cache(maxsize=1)
def _technique_lines() -> dict[str, list[tuple[str, int]]]:
    """Stripped GLSL line -> the (file, line)s where it is written."""
    out: dict[str, list[tuple[str, int]]] = {}
    for path in sorted(SHADER_DIR.rglob("*.glsl")):
        rel = path.relative_to(SHADER_DIR).as_posix()
        for n, line in enumerate(path.read_text().splitlines(), 1):
            text = line.strip()
            if text and not text.startswith("//"):
                out.setdefault(text, []).append((rel, n))
    return out


@lru_cache(maxsize=64)
def include_closure(stage_file: str) -> frozenset[str]:
    """The stage file and every file it may include (all #if branches: a superset is enough to pick
    the right one among identical lines in different techniques)."""
    seen: set[str] = set()
    todo = [stage_file]
    while todo:
        name = todo.pop()
        path = SHADER_DIR / name
        if name in seen or not path.is_file():
            continue
        seen.add(name)
        todo.extend(_INCLUDE.findall(path.read_text()))
    return frozenset(seen)


def _where(code: str, line: int | None, files: frozenset[str] | None = None) -> str:
    hits = _technique_lines().get(code, [])
    if files:
        hits = [h for h in hits if h[0] in files] or hits
    if not hits:
        return f"line {line} of the assembled source" if line else "?"
    first = hits[0][0]
    if all(f == first for f, _ in hits):
        return f"{first}:{'/'.join(str(n) for _, n in hits)}"
    return ", ".join(f"{f}:{n}" for f, n in hits)


def _precision(m: Module, value: str) -> str:
    return "mediump" if m.relaxed(value) else "highp"


def lint_stage(compiled: CompiledStage, program: str = "", stage_file: str | None = None) -> list[Finding]:
    """Findings of one compiled stage; `stage_file` (e.g. lit.frag.glsl) picks the technique file of a
    line written identically in several."""
    m = load(compiled.optimized)
    flow = _Flow(m)
    files = include_closure(stage_file) if stage_file else None
    names = _Names(m, load(compiled.spirv), compiled, files)
    found: list[Finding] = []

    def add(kind: str, inst: Instruction, operands: list[str], message: str) -> None:
        code = compiled.source_line(inst.line)
        opcode = inst.opcode if inst.opcode != "OpExtInst" else m.ext_name(inst)
        found.append(Finding(kind, compiled.stage, opcode, inst.line, _where(code, inst.line, files), code,
                             tuple(names.describe(o) for o in operands), message, program))

    entry = m.entry_point()
    insts = entry.instructions()
    for inst in insts:
        rid = inst.result
        if rid is None or inst.opcode not in ARITHMETIC or inst.opcode in _NOT_FROM_OPERANDS:
            continue
        if not m.is_float(rid) or m.relaxed(rid) or not flow.sink_relaxed.get(rid, False):
            continue
        ops = flow.operands(inst)
        if not ops:
            continue
        from_relaxed = [o for o in ops if m.relaxed(o) or flow.origin_relaxed.get(o, False)]
        highp = [o for o in ops if o not in from_relaxed]
        op = m.ext_name(inst) or inst.opcode[2:]
        if not highp:
            add("full-on-mediump", inst, ops,
                f"{op} runs at highp on mediump values ({', '.join(names.describe(o) for o in ops)}) "
                "and its result is only used at mediump")
        elif from_relaxed:
            add("promoted", inst, ops,
                f"{op} promotes mediump {', '.join(names.describe(o) for o in from_relaxed)} to highp for "
                f"highp {', '.join(names.describe(o) for o in highp)}, and its result is only used at mediump")
    for inst in insts:
        if inst.opcode in PRECISION_CONVERSIONS:
            add("conversion", inst, inst.ids(), f"explicit {inst.opcode[2:]}")
    seen: set[tuple[str, bool]] = set()
    for inst in insts:
        for value, to_relaxed in sorted(boundaries(m, [inst], entry)):
            if (value, to_relaxed) in seen:
                continue
            seen.add((value, to_relaxed))
            src = m.by_id.get(value, inst)
            direction = "highp -> mediump" if to_relaxed else "mediump -> highp"
            used = f"{names.op(inst)} at {names.where(inst)}" if inst.line else names.op(inst)
            add("conversion", src if src.line is not None else inst, [value],
                f"{direction}: {_precision(m, value)} {names.describe(value)} used by {used}")
    return found


# Findings in the shipping variants that the project keeps: (technique file, a piece of the line, why).
# What the lint found and was fixed is in flipbook.glsl (the highp blend weight mixed two mediump colours
# at highp; the motion vector was decoded at highp: two conversions where one suffices).
KEPT: tuple[tuple[str, str, str], ...] = (
    ("instancing.glsl", "(inst.z)", "the highp cos/sin of the yaw place the position (placeUnit) and are "
     "reused, converted, for the mediump normal: cheaper than a second cos/sin"),
    ("floor.frag.glsl", "normalize(uCameraPos - vWorldPos)", "world positions are highp and the view vector "
     "is normalised before it is converted once: an fp16 normalise of a 50 m vector is off by ~1e-3 rad, "
     "visible in a 512-exponent lobe"),
    ("lit.frag.glsl", "normalize(uCameraPos - vWorldPos)",
     "as on the floor: normalised at highp, converted once"),
    ("point_lights.glsl", "", "the distance to the light comes from highp world positions; falloff and "
     "direction are converted once each, after the highp part"),
    ("shadow_map.glsl", "texture(uShadowMap", "the shadow sampler stays highp so that no driver compares "
     "depth at fp16 (acne on a 2048 map); one scalar result is converted"),
    ("flipbook.glsl", "highp float b = t - f", "the frame phase must be highp for the UV warp; the blend "
     "weight is converted once (mediumpWeight) instead of both colours and the result"),
    ("flipbook.glsl", "mediump vec2 dir", "the decoded direction joins the highp UV arithmetic once"),
    ("blinn_phong.glsl", "pow(max(1.0 - oneMinusNdotH", "the lobe's argument 1 - x and its power of n run "
     "at highp on purpose: in fp16, N.H near 1 rounds to steps of 2^-11 that pow(N.H, n) turns into 14 % "
     "rings at roughness 0.08 (tests/test_renderer_mobile.py counts the levels); x and n arrive mediump and "
     "the lobe leaves as one mediump scalar"),
    ("blinn_phong.glsl", "mediump float n = exp2", "the exponent is converted once, for the highp lobe"),
    ("surface.glsl", "return dot(c, c) / max(1.0 + dot(N, H)", "1 - N.H from |N x H|^2 keeps its relative "
     "precision at mediump and is converted once, for the highp lobe"),
    ("skinning.glsl", "outNrm = normalize", "the skinned normal comes from highp bone data (shared with the "
     "position) and is converted once, normalised, for the mediump rotation and varying"),
)
GGX_KEPT = ("the GGX reference is highp on purpose until N.L (its visibility term overflows fp16 at grazing "
            "angles, the bug the pictures found); no tier ships it")


def explain(finding: Finding, shading_ggx: bool = False) -> str:
    """Why the project keeps a finding ('' when it has no reason on record: a finding to fix)."""
    for file, piece, why in KEPT:
        if any(w.split(":", 1)[0] == file for w in finding.where.split(", ")) and piece in finding.code:
            return why
    return GGX_KEPT if shading_ggx else ""
