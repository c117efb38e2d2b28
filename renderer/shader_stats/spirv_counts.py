"""Instruction statistics of one compiled stage, the columns a mobile GPU profiler shows, read from SPIR-V
before and after `spirv-opt -O`.

Classification (every instruction inside a function body lands in exactly one column; OpLabel, OpVariable,
OpFunction/OpFunctionParameter/OpFunctionEnd and debug instructions are declarations, not work, and are
not counted):

- full / relaxed ALU: arithmetic (OpFAdd ... OpDot, matrix products), comparisons, logic, bit operations,
  derivatives, int<->float conversions (a real ALU instruction on every GPU) and every GLSL.std.450
  built-in. Relaxed = the result id is decorated RelaxedPrecision (mediump) and is a float; a comparison
  (bool result, never decorated) is relaxed when all its non-constant operands are. Integer arithmetic is
  full: mediump int does not select an FP16 ALU.
- tex: samples and fetches (OpImageSample*, OpImageFetch, OpImageGather, OpImageRead, sparse variants).
- conversions: explicit precision conversions (OpFConvert, OpSConvert, OpUConvert, OpQuantizeToF16; with
  32-bit types only, as here, glslang emits none) plus the implicit relaxed<->full boundaries: a value
  whose precision differs from its consumer's (a mediump value into a highp operation or variable, or
  the other way round); a driver converts there. Counted once per value and direction.
- flow: OpBranch, OpBranchConditional, OpSwitch, OpLoopMerge, OpSelectionMerge, OpReturn(Value), OpKill,
  OpTerminateInvocation, OpUnreachable, OpFunctionCall, OpPhi (a phi is the register copy a branch join
  costs).
- moves: copies that do no arithmetic: OpCopyObject, OpCompositeExtract/Insert/Construct,
  OpVectorShuffle, dynamic vector extract/insert, OpTranspose, OpBitcast, OpUndef, and OpLoad/OpStore/
  access chains of function-local (and private) variables. This is the talk's "no-op" column.
- other: interface traffic and handles: loads/stores/access chains of inputs, outputs and uniforms,
  OpSampledImage/OpImage and image queries (textureSize), and anything not listed above.

total = the sum of the columns (the implicit conversions included, since a driver must issue them).

spirv-opt drops RelaxedPrecision on instructions it creates itself (2023.1: the OpFNegate it splits out
of a fused multiply-add; it has no OpLine). `load()` gives such an instruction the precision GLSL's rule
gives an operation (mediump when every non-constant operand is mediump), so an optimiser artefact is
not counted, or linted, as a highp operation the source never wrote.

Calls are expanded at each call site, as if inlined, so the unoptimised counts (glslang keeps every GLSL
function) compare like for like with the optimised ones (spirv-opt inlines everything into main). Both
count every instruction of the code once, both sides of a branch and a loop body once: static counts,
like a profiler's. The point-light loop is reported separately (`light_loop`) so the cost model can
scale it by the measured lights per tile: it is the loop construct (the header with OpLoopMerge, every
block reachable from it before its merge block, the continue block included) whose body reads one of
`LIGHT_LOOP_GLOBALS`; every loop is also listed in `loops`.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass, field, fields

from renderer.shader_stats.compile import CompiledStage
from renderer.shader_stats.spirv import Block, Function, Instruction, Module

# the point-light loop reads these (renderer/shaders/point_lights.glsl); a loop that reads none of them
# (a bone-influence loop, say) is listed in `loops` but not scaled by lights per tile
LIGHT_LOOP_GLOBALS = frozenset({"uPointLight", "uPointColor"})

ARITHMETIC = frozenset({
    "OpFAdd", "OpFSub", "OpFMul", "OpFDiv", "OpFRem", "OpFMod", "OpFNegate", "OpIAdd", "OpISub", "OpIMul",
    "OpSDiv", "OpUDiv", "OpSRem", "OpSMod", "OpUMod", "OpSNegate", "OpVectorTimesScalar",
    "OpMatrixTimesScalar", "OpVectorTimesMatrix", "OpMatrixTimesVector", "OpMatrixTimesMatrix",
    "OpOuterProduct", "OpDot", "OpIAddCarry", "OpISubBorrow", "OpUMulExtended", "OpSMulExtended",
    "OpShiftRightLogical", "OpShiftRightArithmetic", "OpShiftLeftLogical", "OpBitwiseOr", "OpBitwiseXor",
    "OpBitwiseAnd", "OpNot", "OpBitFieldInsert", "OpBitFieldSExtract", "OpBitFieldUExtract",
    "OpBitReverse", "OpBitCount", "OpDPdx", "OpDPdy", "OpFwidth", "OpDPdxFine", "OpDPdyFine",
    "OpFwidthFine", "OpDPdxCoarse", "OpDPdyCoarse", "OpFwidthCoarse", "OpConvertFToU", "OpConvertFToS",
    "OpConvertSToF", "OpConvertUToF", "OpSelect", "OpExtInst",
})
COMPARISONS = frozenset({
    "OpFOrdEqual", "OpFUnordEqual", "OpFOrdNotEqual", "OpFUnordNotEqual", "OpFOrdLessThan",
    "OpFUnordLessThan", "OpFOrdGreaterThan", "OpFUnordGreaterThan", "OpFOrdLessThanEqual",
    "OpFUnordLessThanEqual", "OpFOrdGreaterThanEqual", "OpFUnordGreaterThanEqual", "OpIEqual",
    "OpINotEqual", "OpUGreaterThan", "OpSGreaterThan", "OpUGreaterThanEqual", "OpSGreaterThanEqual",
    "OpULessThan", "OpSLessThan", "OpULessThanEqual", "OpSLessThanEqual", "OpIsNan", "OpIsInf",
    "OpIsFinite", "OpIsNormal", "OpSignBitSet", "OpLessOrGreater", "OpOrdered", "OpUnordered",
    "OpLogicalEqual", "OpLogicalNotEqual", "OpLogicalOr", "OpLogicalAnd", "OpLogicalNot", "OpAny", "OpAll",
})
TEXTURE = frozenset({
    "OpImageSampleImplicitLod", "OpImageSampleExplicitLod", "OpImageSampleDrefImplicitLod",
    "OpImageSampleDrefExplicitLod", "OpImageSampleProjImplicitLod", "OpImageSampleProjExplicitLod",
    "OpImageSampleProjDrefImplicitLod", "OpImageSampleProjDrefExplicitLod", "OpImageFetch",
    "OpImageGather", "OpImageDrefGather", "OpImageRead",
})
PRECISION_CONVERSIONS = frozenset({"OpFConvert", "OpSConvert", "OpUConvert", "OpQuantizeToF16"})
FLOW = frozenset({
    "OpBranch", "OpBranchConditional", "OpSwitch", "OpLoopMerge", "OpSelectionMerge", "OpReturn",
    "OpReturnValue", "OpKill", "OpTerminateInvocation", "OpDemoteToHelperInvocation", "OpUnreachable",
    "OpFunctionCall", "OpPhi",
})
MOVES = frozenset({
    "OpCopyObject", "OpCopyLogical", "OpCompositeExtract", "OpCompositeConstruct", "OpCompositeInsert",
    "OpVectorShuffle", "OpVectorExtractDynamic", "OpVectorInsertDynamic", "OpTranspose", "OpBitcast",
    "OpUndef",
})
MEMORY = frozenset({"OpLoad", "OpStore", "OpCopyMemory", "OpAccessChain", "OpInBoundsAccessChain",
                    "OpPtrAccessChain"})
LOCAL_STORAGE = frozenset({"Function", "Private"})
DECLARATIONS = frozenset({"OpLabel", "OpVariable", "OpFunction", "OpFunctionParameter", "OpFunctionEnd"})
COLUMNS = ("full", "relaxed", "tex", "conv", "flow", "moves", "other")  # the table's, before total


@dataclass(frozen=True)
class Counts:
    full: int = 0
    relaxed: int = 0
    tex: int = 0
    conversions: int = 0  # explicit conversion instructions
    boundaries: int = 0  # implicit relaxed<->full conversions
    flow: int = 0
    moves: int = 0
    other: int = 0

    @property
    def alu(self) -> int:
        return self.full + self.relaxed

    @property
    def conv(self) -> int:
        return self.conversions + self.boundaries

    @property
    def total(self) -> int:
        return self.alu + self.tex + self.conv + self.flow + self.moves + self.other

    def __add__(self, o: Counts) -> Counts:
        return Counts(*(getattr(self, f.name) + getattr(o, f.name) for f in fields(Counts)))

    def as_dict(self) -> dict[str, int]:
        return {**asdict(self), "conv": self.conv, "total": self.total}


@dataclass(frozen=True)
class LoopStats:
    header: str
    counts: Counts
    globals_read: tuple[str, ...]
    lines: tuple[int, ...]  # source lines of its instructions

    @property
    def is_light_loop(self) -> bool:
        return bool(LIGHT_LOOP_GLOBALS & set(self.globals_read))


@dataclass(frozen=True)
class ModuleStats:
    counts: Counts
    light_loop: Counts
    loops: tuple[LoopStats, ...] = ()

    def as_dict(self) -> dict[str, object]:
        return {"counts": self.counts.as_dict(), "light_loop": self.light_loop.as_dict(),
                "loops": [{"header": lp.header, "globals": list(lp.globals_read),
                           "light_loop": lp.is_light_loop, "counts": lp.counts.as_dict()} for lp in self.loops]}


@dataclass(frozen=True)
class StageStats:
    stage: str
    before: ModuleStats  # glslang's SPIR-V as is
    after: ModuleStats  # after spirv-opt -O
    compiled: CompiledStage = field(repr=False, compare=False)

    def pick(self, optimized: bool) -> ModuleStats:
        return self.after if optimized else self.before


def load(text: str) -> Module:
    """Parse a disassembly and restore the precision spirv-opt dropped on the instructions it made."""
    m = Module(text)
    if not any(i.line is not None for i in m.instructions):
        return m  # no line information: cannot tell the optimiser's instructions from glslang's
    for fn in m.functions:
        for inst in fn.instructions():
            rid = inst.result
            if (rid is None or inst.line is not None or m.relaxed(rid) or not m.is_float(rid)
                    or inst.opcode not in ARITHMETIC | MOVES):
                continue
            operands = value_operands(m, inst)
            if operands and all(m.relaxed(o) for o in operands):
                m.decorations.setdefault(rid, set()).add("RelaxedPrecision")
    return m


# -- classification ------------------------------------------------------------------------------
def is_relaxed(m: Module, inst: Instruction) -> bool:
    t = m.types.get(inst.type_id or "")
    if t is None:
        return False
    if t.scalar == "float":
        return inst.result is not None and m.relaxed(inst.result)
    if t.scalar == "bool" and inst.opcode in COMPARISONS:
        operands = [o for o in inst.ids() if m.is_float(o) and not m.is_constant(o)]
        return bool(operands) and all(m.relaxed(o) for o in operands)
    return False


def category(m: Module, inst: Instruction) -> str | None:
    """The column an instruction counts in; None for declarations."""
    op = inst.opcode
    if op in DECLARATIONS:
        return None
    if op in TEXTURE or op.startswith(("OpImageSparseSample", "OpImageSparseFetch", "OpImageSparseGather",
                                       "OpImageSparseDrefGather", "OpImageSparseRead")):
        return "tex"
    if op in PRECISION_CONVERSIONS:
        return "conversions"
    if op in FLOW:
        return "flow"
    if op in ARITHMETIC or op in COMPARISONS:
        return "relaxed" if is_relaxed(m, inst) else "full"
    if op in MOVES:
        return "moves"
    if op in MEMORY:
        return "moves" if m.storage_class(inst.operands[0]) in LOCAL_STORAGE else "other"
    return "other"


def consumer_precision(m: Module, inst: Instruction, fn: Function | None) -> bool | None:
    """True = the consumer works at mediump, False = highp, None = precision-neutral (texture
    coordinates, int conversions, pointers: no conversion happens there)."""
    op = inst.opcode
    if op == "OpStore":
        return m.pointer_relaxed(inst.operands[0]) if m.is_float(inst.operands[1]) else None
    if op == "OpReturnValue":
        return m.relaxed(fn.id) if fn is not None else None
    if op in COMPARISONS:
        operands = [o for o in inst.ids() if m.is_float(o) and not m.is_constant(o)]
        return all(m.relaxed(o) for o in operands) if operands else None
    t = m.types.get(inst.type_id or "")
    if t is None or t.scalar != "float" or op in TEXTURE or op in MEMORY:
        return None
    if op in ARITHMETIC or op in MOVES or op == "OpPhi" or op in PRECISION_CONVERSIONS:
        return inst.result is not None and m.relaxed(inst.result)
    return None


def value_operands(m: Module, inst: Instruction) -> list[str]:
    """The float values an instruction consumes (its result type and OpExtInst's set excluded)."""
    ids = m.ext_args(inst) if inst.opcode == "OpExtInst" else inst.ids()
    if inst.opcode == "OpStore":
        ids = ids[1:]
    return [o for o in ids if m.is_float(o) and not m.is_constant(o)]


def boundaries(m: Module, insts: list[Instruction], fn: Function | None) -> set[tuple[str, bool]]:
    """(value, consumer precision) pairs where a value's precision differs from its consumer's."""
    out: set[tuple[str, bool]] = set()
    for inst in insts:
        if inst.opcode in PRECISION_CONVERSIONS:
            continue  # an explicit conversion is counted as itself
        want = consumer_precision(m, inst, fn)
        if want is None:
            continue
        for v in value_operands(m, inst):
            if m.relaxed(v) != want:
                out.add((v, want))
    return out


def _count(m: Module, insts: list[Instruction], fn: Function | None, memo: dict[str, Counts],
           stack: tuple[str, ...]) -> Counts:
    tally = dict.fromkeys(("full", "relaxed", "tex", "conversions", "flow", "moves", "other"), 0)
    called = Counts()
    for inst in insts:
        col = category(m, inst)
        if col is not None:
            tally[col] += 1
        if inst.opcode == "OpFunctionCall":
            called = called + _function_counts(m, inst.operands[0], memo, stack)
    return Counts(boundaries=len(boundaries(m, insts, fn)), **tally) + called


def _function_counts(m: Module, fid: str, memo: dict[str, Counts], stack: tuple[str, ...] = ()) -> Counts:
    if fid in memo:
        return memo[fid]
    fn = m.function(fid)
    if fn is None or fid in stack:  # recursion is not legal GLSL; never loop on a malformed module
        return Counts()
    memo[fid] = _count(m, fn.instructions(), fn, memo, (*stack, fid))
    return memo[fid]


def loop_blocks(fn: Function, header: Block) -> list[Block]:
    """The loop construct of a header: blocks reachable from it without passing its merge block."""
    merge = header.merge()
    assert merge is not None and merge.opcode == "OpLoopMerge"
    stop = merge.operands[0]
    seen: dict[str, Block] = {}
    todo = [header.label]
    while todo:
        label = todo.pop()
        if label in seen or label == stop:
            continue
        block = fn.block_map.get(label)
        if block is None:
            continue
        seen[label] = block
        todo.extend(block.successors())
    return [b for b in fn.blocks if b.label in seen]


def _globals_read(m: Module, insts: list[Instruction], memo: dict[str, set[str]]) -> set[str]:
    out: set[str] = set()
    for inst in insts:
        if inst.opcode in MEMORY:
            root = m.root_variable(inst.operands[0])
            if m.storage_class(root) not in LOCAL_STORAGE and root in m.names:
                out.add(m.names[root])
        elif inst.opcode == "OpFunctionCall":
            fid = inst.operands[0]
            if fid not in memo:
                memo[fid] = set()  # guards a malformed recursive module
                fn = m.function(fid)
                memo[fid] = _globals_read(m, fn.instructions(), memo) if fn is not None else set()
            out |= memo[fid]
    return out


def _loops(m: Module, memo: dict[str, Counts]) -> list[tuple[LoopStats, list[Instruction]]]:
    out: list[tuple[LoopStats, list[Instruction]]] = []
    gmemo: dict[str, set[str]] = {}
    for fn in m.functions:
        for block in fn.blocks:
            merge = block.merge()
            if merge is None or merge.opcode != "OpLoopMerge":
                continue
            blocks = loop_blocks(fn, block)
            insts = [i for b in blocks for i in b.instructions]
            counts = _count(m, insts, fn, memo, (fn.id,))
            lines = tuple(sorted({i.line for i in insts if i.line is not None}))
            stats = LoopStats(block.label, counts, tuple(sorted(_globals_read(m, insts, gmemo))), lines)
            out.append((stats, insts))
    return out


def light_loops(m: Module) -> list[tuple[LoopStats, list[Instruction]]]:
    """The outermost loops that read the point lights, with their instructions (callees not expanded)."""
    loops = [(lp, insts) for lp, insts in _loops(m, {}) if lp.is_light_loop]
    ids = [{i.index for i in insts} for _, insts in loops]
    # a nested light loop lies inside its parent's construct: keep only loops no other one contains
    return [loops[k] for k in range(len(loops))
            if not any(j != k and ids[k] < ids[j] for j in range(len(loops)))]


def module_stats(m: Module) -> ModuleStats:
    memo: dict[str, Counts] = {}
    total = _function_counts(m, m.entry_point().id, memo)
    loops = _loops(m, memo)
    light_total = Counts()
    for lp, _ in light_loops(m):
        light_total = light_total + lp.counts
    return ModuleStats(total, light_total, tuple(lp for lp, _ in loops))


def stage_stats(compiled: CompiledStage) -> StageStats:
    before, after = module_stats(load(compiled.spirv)), module_stats(load(compiled.optimized))
    return StageStats(compiled.stage, before, after, compiled)
