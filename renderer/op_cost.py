"""What the cost model reads of a shader variant, and where the numbers come from.

`StageCost` (in `renderer.stage_cost`) holds one stage's operations: alu (scalar operations, weighted
like FLOPs), relaxed (the share the model runs at the profile's FP16 rate), tex (filtered fetches), and
loop_* the same for the point-light loop, which the caller scales by the measured lights per tile
(`alu_with_loop(n)`).

Two counters fill it, and every figure names the one it used (`count_program` returns the name):
- the compiler (the default where glslang + SPIRV-Tools are installed): the optimised SPIR-V of the
  variant (`renderer.shader_stats`), its instructions weighted here (`weight`, `module_cost`);
- the source estimate (`renderer.source_estimate`) without the tools, or with FIDELITY_OP_COUNTS=source
  (the before/after comparison).

How a SPIR-V instruction weighs: an arithmetic instruction its result's component count (a vec3
multiply is 3, a mat4 times a scalar 16), with these exceptions, chosen to match the usual lowering on
a GPU:

- OpDot of N-vectors: 2N - 1 (N multiplies, N - 1 adds); matrix x vector: rows x (2 columns - 1);
  vector x matrix: columns x (2 rows - 1); matrix x matrix: result components x (2 k - 1).
- GLSL.std.450 per component: Fma 2 (a multiply and an add, as the source-level count has it), FMix 2,
  clamps 2, SmoothStep 4, Pow 3 (log2, multiply, exp2), Exp/Log 2 (a scale and exp2/log2), Tan 3,
  inverse trigonometric and hyperbolic 4, Atan2 5, Modf/Frexp 2; Exp2, Log2, Sqrt, InverseSqrt, Sin,
  Cos and the rest 1 (one special-function-unit instruction).
- GLSL.std.450 on whole vectors (N = operand size): Length 2N, Distance 3N, Normalize 3N (dot,
  inversesqrt, N multiplies), Cross 9, Reflect 4N, FaceForward 3N, Refract 5N + 6, Determinant and
  MatrixInverse by size (mat2 3/8, mat3 14/45, mat4 60/180).
- OpAny/OpAll: N - 1 (at least 1); explicit precision conversions: their components, at full rate.

Moves, flow control, interface loads and implicit precision boundaries weigh 0: they are not FLOPs (the
roofline charges bandwidth and draw overhead separately, and drivers fold most boundary conversions into
operand modifiers). relaxed = the weighted operations whose instruction counts as relaxed
(`spirv_counts.is_relaxed`: mediump floats, and comparisons of mediump values). tex = texture samples
and fetches, one each. The loop is the point-light loop construct (`spirv_counts.light_loops`).
"""

from __future__ import annotations

import os
from collections.abc import Iterable, Mapping

from renderer.shader_source import DefineValue, assemble
from renderer.shader_stats.compile import Stage, compile_source, compile_variant
from renderer.shader_stats.spirv import Instruction, Module
from renderer.shader_stats.spirv_counts import (
    ARITHMETIC,
    COMPARISONS,
    PRECISION_CONVERSIONS,
    category,
    is_relaxed,
    light_loops,
    load,
)
from renderer.shader_stats.tools import ShaderToolsMissing, find_tools
from renderer.source_estimate import estimate_stage
from renderer.stage_cost import StageCost
from renderer.tiers import get_tier, tier_names
from renderer.variants import tier_programs

COMPILER = "spirv-opt -O (glslang)"
SOURCE = "source estimate"


def counter() -> str:
    """FIDELITY_OP_COUNTS=source forces the estimate (the before/after comparison); default compiler."""
    if os.environ.get("FIDELITY_OP_COUNTS", "compiler") == "source":
        return SOURCE
    try:
        find_tools()
    except ShaderToolsMissing:
        return SOURCE
    return COMPILER


def count_program(vertex: str, fragment: str) -> tuple[StageCost, StageCost, str]:
    """StageCosts of an assembled program (vertex, fragment) and the name of the counter that made them."""
    if counter() == COMPILER:
        return spirv_cost(vertex, "vert"), spirv_cost(fragment, "frag"), COMPILER

    return estimate_stage(vertex), estimate_stage(fragment), SOURCE

_EXT_PER_COMPONENT: dict[str, float] = {
    "Fma": 2, "FMix": 2, "IMix": 2, "FClamp": 2, "UClamp": 2, "SClamp": 2, "NClamp": 2, "SmoothStep": 4,
    "Pow": 3, "Exp": 2, "Log": 2, "Tan": 3, "Asin": 4, "Acos": 4, "Atan": 4, "Sinh": 4, "Cosh": 4,
    "Tanh": 4, "Asinh": 4, "Acosh": 4, "Atanh": 4, "Atan2": 5, "Modf": 2, "ModfStruct": 2, "Frexp": 2,
    "FrexpStruct": 2,
}
_DETERMINANT = {2: 3.0, 3: 14.0, 4: 60.0}
_INVERSE = {2: 8.0, 3: 45.0, 4: 180.0}


def _width(m: Module, value: str) -> int:
    t = m.type_of(value)
    return t.width if t is not None else 1


def weight(m: Module, inst: Instruction) -> float:
    """Scalar operations of one arithmetic instruction (0 for anything that is not arithmetic)."""
    op = inst.opcode
    if op not in ARITHMETIC and op not in COMPARISONS and op not in PRECISION_CONVERSIONS:
        return 0.0
    result = m.types.get(inst.type_id or "")
    n = result.width if result is not None else 1
    ids = m.ext_args(inst)
    if op == "OpDot":
        return 2.0 * _width(m, ids[0]) - 1.0
    if op == "OpMatrixTimesVector":
        mat = m.type_of(ids[0])
        return float(mat.rows * (2 * mat.columns - 1)) if mat is not None else float(n)
    if op == "OpVectorTimesMatrix":
        mat = m.type_of(ids[1])
        return float(mat.columns * (2 * mat.rows - 1)) if mat is not None else float(n)
    if op == "OpMatrixTimesMatrix":
        left = m.type_of(ids[0])
        return float(n * (2 * left.columns - 1)) if left is not None else float(n)
    if op in ("OpAny", "OpAll"):
        return max(_width(m, ids[0]) - 1.0, 1.0)
    if op == "OpExtInst":
        name = m.ext_name(inst)
        size = _width(m, ids[0]) if ids else n
        vector_ops = {"Length": 2.0 * size, "Distance": 3.0 * size, "Normalize": 3.0 * size, "Cross": 9.0,
                      "Reflect": 4.0 * size, "FaceForward": 3.0 * size, "Refract": 5.0 * size + 6.0}
        if name in vector_ops:
            return vector_ops[name]
        if name in ("Determinant", "MatrixInverse"):
            t = m.type_of(ids[0])
            cols = t.columns if t is not None else 4
            return (_DETERMINANT if name == "Determinant" else _INVERSE).get(cols, 60.0)
        return _EXT_PER_COMPONENT.get(name, 1.0) * n
    return float(n)


def _weighted(m: Module, insts: list[Instruction], memo: dict[str, StageCost],
              stack: tuple[str, ...] = ()) -> StageCost:
    alu = relaxed = tex = 0.0
    called = StageCost()
    for inst in insts:
        if category(m, inst) == "tex":
            tex += 1.0
            continue
        w = weight(m, inst)
        alu += w
        if w and is_relaxed(m, inst):
            relaxed += w
        if inst.opcode == "OpFunctionCall":
            fid = inst.operands[0]
            if fid not in memo and fid not in stack:
                fn = m.function(fid)
                memo[fid] = (_weighted(m, fn.instructions(), memo, (*stack, fid)) if fn is not None
                             else StageCost())
            called = called + memo.get(fid, StageCost())
    return StageCost(alu=alu, relaxed=relaxed, tex=tex) + called


def module_cost(m: Module) -> StageCost:
    """StageCost of a parsed module: calls expanded at each site (unoptimised modules keep functions)."""
    memo: dict[str, StageCost] = {}
    total = _weighted(m, m.entry_point().instructions(), memo)
    loop = StageCost()
    for _, insts in light_loops(m):
        loop = loop + _weighted(m, insts, memo)
    return StageCost(total.alu, total.relaxed, total.tex, loop.alu, loop.relaxed, loop.tex)


def spirv_cost(source: str, stage: Stage, optimized: bool = True) -> StageCost:
    """StageCost of an assembled ES 3.00 source (what the arena renderer builds), from its SPIR-V."""
    compiled = compile_source(source, stage)
    return module_cost(load(compiled.optimized if optimized else compiled.spirv))


def variant_cost(stage_file: str, defines: Mapping[str, DefineValue] | None = None,
                 optimized: bool = True) -> StageCost:
    """StageCost of one stage file with a variant's defines, from its optimised SPIR-V by default."""
    compiled = compile_variant(stage_file, defines)
    return module_cost(load(compiled.optimized if optimized else compiled.spirv))


def before_after(tiers: Iterable[str] | None = None,
                 shading_ggx: bool = False) -> dict[str, dict[str, dict[str, dict[str, dict[str, float]]]]]:
    """Per tier, program and stage: the source-level estimate (`source`), the unoptimised SPIR-V
    (`spirv`) and the optimised one (`spirv_opt`, what the export uses), as dicts."""
    from renderer.source_estimate import estimate_stage  # see count_program

    out: dict[str, dict[str, dict[str, dict[str, dict[str, float]]]]] = {}
    for name in tiers if tiers is not None else tier_names():
        per: dict[str, dict[str, dict[str, dict[str, float]]]] = {}
        for prog in tier_programs(get_tier(name), shading_ggx):
            per[prog.name] = {}
            for stage, file in (("vertex", prog.vertex), ("fragment", prog.fragment)):
                per[prog.name][stage] = {
                    "source": estimate_stage(assemble(file, prog.defines)).as_dict(),
                    "spirv": variant_cost(file, prog.defines, optimized=False).as_dict(),
                    "spirv_opt": variant_cost(file, prog.defines, optimized=True).as_dict(),
                }
        out[name] = per
    return out
