"""A reader for `spirv-dis` text: instructions, types, decorations, names, functions and their blocks.

It only reads what the statistics and the lint need: every instruction with its result id, opcode and
operands; the type of every id; RelaxedPrecision decorations; OpName; pointer storage classes; the
source line each instruction came from (glslang's `-g` emits OpLine, and spirv-opt keeps it through
inlining, so an optimised instruction still points at the GLSL line it was written on); functions
split into basic blocks with their successors.
"""

from __future__ import annotations

import re
from dataclasses import dataclass, field
from functools import cached_property

# a quoted string may span lines (OpSource carries the whole source); `;` starts a comment
_TOKEN = re.compile(r'"(?:[^"\\]|\\.)*"|;[^\n]*|\n|[^\s"]+', re.S)
_TERMINATORS = frozenset({"OpBranch", "OpBranchConditional", "OpSwitch", "OpReturn", "OpReturnValue",
                          "OpKill", "OpUnreachable", "OpTerminateInvocation"})
# result-producing instructions whose first operand is NOT a result type
_UNTYPED_RESULTS = frozenset({"OpLabel", "OpString", "OpExtInstImport", "OpDecorationGroup"})


@dataclass(frozen=True)
class Type:
    # float, int, bool, vector, matrix, array, struct, pointer, image, sampled_image, sampler, void, function
    kind: str
    width: int = 1  # components: vector N, matrix columns * rows, else 1
    scalar: str = ""  # float/int/bool for numeric types
    storage: str = ""  # pointers: storage class
    pointee: str = ""  # pointers: pointee type id
    columns: int = 1  # matrices
    rows: int = 1  # matrices: the column vector's size; vectors: their size
    members: tuple[str, ...] = ()  # structs: member type ids; arrays: (element type id,)


@dataclass
class Instruction:
    opcode: str
    operands: list[str]
    result: str | None = None
    type_id: str | None = None
    line: int | None = None
    index: int = 0  # position in the module, for stable ordering

    def ids(self) -> list[str]:
        """Id operands (result type excluded)."""
        return [o for o in self.operands if o.startswith("%")]


@dataclass
class Block:
    label: str
    instructions: list[Instruction] = field(default_factory=list)

    @property
    def terminator(self) -> Instruction | None:
        return self.instructions[-1] if self.instructions else None

    def successors(self) -> list[str]:
        t = self.terminator
        if t is None:
            return []
        if t.opcode == "OpBranch":
            return [t.operands[0]]
        if t.opcode == "OpBranchConditional":
            return [t.operands[1], t.operands[2]]
        if t.opcode == "OpSwitch":  # selector default (literal target)*
            return [t.operands[1], *t.operands[3::2]]
        return []

    def merge(self) -> Instruction | None:
        for inst in self.instructions:
            if inst.opcode in ("OpLoopMerge", "OpSelectionMerge"):
                return inst
        return None


@dataclass
class Function:
    id: str
    name: str
    blocks: list[Block] = field(default_factory=list)
    parameters: list[Instruction] = field(default_factory=list)

    @cached_property
    def block_map(self) -> dict[str, Block]:
        return {b.label: b for b in self.blocks}

    def instructions(self) -> list[Instruction]:
        return [i for b in self.blocks for i in b.instructions]


class Module:
    def __init__(self, text: str) -> None:
        self.instructions: list[Instruction] = []
        self.names: dict[str, str] = {}
        self.decorations: dict[str, set[str]] = {}
        self.member_decorations: dict[tuple[str, int], set[str]] = {}
        self.types: dict[str, Type] = {}
        self.constants: set[str] = set()
        self.constant_values: dict[str, str] = {}  # scalar OpConstant literals (struct access-chain indices)
        self.ext_sets: dict[str, str] = {}
        self.functions: list[Function] = []
        self.by_id: dict[str, Instruction] = {}
        self._parse(text)

    # -- parsing -------------------------------------------------------------------------------
    def _parse(self, text: str) -> None:
        line: int | None = None
        fn: Function | None = None
        block: Block | None = None
        tokens: list[str] = []
        for tok in (*_TOKEN.findall(text), "\n"):
            if tok.startswith(";"):
                continue
            if tok != "\n":
                tokens.append(tok)
                continue
            if not tokens:
                continue
            inst = self._instruction(tokens)
            tokens = []
            if inst is None:
                continue
            op = inst.opcode
            if op == "OpLine":
                line = int(inst.operands[1])
                continue
            if op == "OpNoLine":
                line = None
                continue
            inst.line = line
            inst.index = len(self.instructions)
            self.instructions.append(inst)
            if inst.result:
                self.by_id[inst.result] = inst
            self._declare(inst)
            if op == "OpFunction":
                assert inst.result is not None
                fn = Function(inst.result, self.names.get(inst.result, inst.result))
                self.functions.append(fn)
            elif op == "OpFunctionParameter" and fn is not None:
                fn.parameters.append(inst)
            elif op == "OpFunctionEnd":
                fn, block = None, None
            elif op == "OpLabel" and fn is not None:
                assert inst.result is not None
                block = Block(inst.result)
                fn.blocks.append(block)
            elif block is not None:
                block.instructions.append(inst)
                if op in _TERMINATORS:
                    # OpLine applies up to the end of its block
                    block, line = None, None

    @staticmethod
    def _instruction(tokens: list[str]) -> Instruction | None:
        result = None
        if len(tokens) >= 3 and tokens[1] == "=":
            result, tokens = tokens[0], tokens[2:]
        if not tokens or not tokens[0].startswith("Op"):
            return None
        opcode, operands = tokens[0], [_unquote(t) for t in tokens[1:]]
        type_id = None
        typed = result is not None and not opcode.startswith("OpType") and opcode not in _UNTYPED_RESULTS
        if typed and operands:
            type_id, operands = operands[0], operands[1:]
        return Instruction(opcode, operands, result, type_id)

    def _declare(self, inst: Instruction) -> None:
        op, ops, rid = inst.opcode, inst.operands, inst.result
        if op == "OpName":
            self.names[ops[0]] = ops[1]
        elif op == "OpDecorate":
            self.decorations.setdefault(ops[0], set()).add(" ".join(ops[1:]))
        elif op == "OpMemberDecorate":
            self.member_decorations.setdefault((ops[0], int(ops[1])), set()).add(" ".join(ops[2:]))
        elif op == "OpExtInstImport" and rid:
            self.ext_sets[rid] = ops[0]
        elif op.startswith("OpType") and rid:
            self.types[rid] = self._type(op, ops)
        elif op.startswith(("OpConstant", "OpSpecConstant")) or op == "OpUndef":
            if rid:
                self.constants.add(rid)
                if op == "OpConstant" and ops:
                    self.constant_values[rid] = ops[0]

    def _type(self, op: str, ops: list[str]) -> Type:
        if op == "OpTypeFloat":
            return Type("float", scalar="float")
        if op == "OpTypeInt":
            return Type("int", scalar="int")
        if op == "OpTypeBool":
            return Type("bool", scalar="bool")
        if op == "OpTypeVector":
            comp = self.types[ops[0]]
            n = int(ops[1])
            return Type("vector", width=n, scalar=comp.scalar, rows=n, members=(ops[0],))
        if op == "OpTypeMatrix":
            col = self.types[ops[0]]
            n = int(ops[1])
            return Type("matrix", width=col.width * n, scalar=col.scalar, columns=n, rows=col.width,
                        members=(ops[0],))
        if op == "OpTypePointer":
            return Type("pointer", storage=ops[0], pointee=ops[1])
        if op == "OpTypeStruct":
            return Type("struct", members=tuple(ops))
        if op in ("OpTypeArray", "OpTypeRuntimeArray"):
            return Type("array", members=(ops[0],))
        kinds = {"OpTypeArray": "array", "OpTypeRuntimeArray": "array", "OpTypeStruct": "struct",
                 "OpTypeImage": "image", "OpTypeSampledImage": "sampled_image", "OpTypeSampler": "sampler",
                 "OpTypeVoid": "void", "OpTypeFunction": "function"}
        return Type(kinds.get(op, op[6:].lower()))

    # -- queries -------------------------------------------------------------------------------
    def type_of(self, value: str) -> Type | None:
        inst = self.by_id.get(value)
        if inst is None or inst.type_id is None:
            return None
        return self.types.get(inst.type_id)

    def is_float(self, value: str) -> bool:
        t = self.type_of(value)
        return t is not None and t.scalar == "float"

    def is_constant(self, value: str) -> bool:
        return value in self.constants

    def relaxed(self, value: str) -> bool:
        return "RelaxedPrecision" in self.decorations.get(value, ())

    def storage_class(self, pointer: str) -> str:
        t = self.type_of(pointer)
        return t.storage if t is not None and t.kind == "pointer" else ""

    def pointer_relaxed(self, pointer: str) -> bool:
        """Whether what a pointer points at is mediump: the variable's decoration, or a struct member's
        (glslang decorates `Surface.diffuse` with OpMemberDecorate, not the variable)."""
        chain: list[Instruction] = []
        inst = self.by_id.get(pointer)
        while inst is not None and inst.opcode in ("OpAccessChain", "OpInBoundsAccessChain"):
            chain.append(inst)
            inst = self.by_id.get(inst.operands[0])
        root = chain[-1].operands[0] if chain else pointer
        if self.relaxed(root):
            return True
        t = self.type_of(root)
        tid = t.pointee if t is not None and t.kind == "pointer" else ""
        for link in reversed(chain):
            for index in link.operands[1:]:
                ty = self.types.get(tid)
                if ty is None:
                    return False
                if ty.kind == "struct":
                    member = int(self.constant_values.get(index, "-1"))
                    if not 0 <= member < len(ty.members):
                        return False
                    if "RelaxedPrecision" in self.member_decorations.get((tid, member), ()):
                        return True
                    tid = ty.members[member]
                elif ty.kind in ("array", "vector", "matrix"):
                    tid = ty.members[0] if ty.members else ""
                else:
                    return False
        return False

    def root_variable(self, pointer: str) -> str:
        """The OpVariable (or parameter) an access chain starts from."""
        inst = self.by_id.get(pointer)
        while inst is not None and inst.opcode in ("OpAccessChain", "OpInBoundsAccessChain",
                                                    "OpPtrAccessChain", "OpCopyObject"):
            pointer = inst.operands[0]
            inst = self.by_id.get(pointer)
        return pointer

    def ext_name(self, inst: Instruction) -> str:
        """`GLSL.std.450 Normalize` -> `Normalize` (OpExtInst operands: set, instruction, args)."""
        return inst.operands[1] if inst.opcode == "OpExtInst" and len(inst.operands) > 1 else ""

    def ext_args(self, inst: Instruction) -> list[str]:
        return inst.operands[2:] if inst.opcode == "OpExtInst" else inst.ids()

    @cached_property
    def uses(self) -> dict[str, list[Instruction]]:
        out: dict[str, list[Instruction]] = {}
        for fn in self.functions:
            for inst in fn.instructions():
                for o in inst.ids():
                    out.setdefault(o, []).append(inst)
        return out

    def function(self, fid: str) -> Function | None:
        return next((f for f in self.functions if f.id == fid), None)

    def entry_point(self) -> Function:
        entry = next((i for i in self.instructions if i.opcode == "OpEntryPoint"), None)
        fn = self.function(entry.operands[1]) if entry is not None else None
        if fn is None:
            raise ValueError("SPIR-V module without an entry point")
        return fn


def _unquote(tok: str) -> str:
    if len(tok) >= 2 and tok[0] == '"' and tok[-1] == '"':
        return re.sub(r"\\(.)", r"\1", tok[1:-1])
    return tok
