"""The source estimate: per-fragment and per-vertex operation counts of an assembled shader variant, read
from its GLSL text (`renderer.op_cost` uses it where glslang and SPIRV-Tools are missing).

Each statement is typed by what it assigns (a declaration's type, the assigned variable or member, a
swizzle's length, the function's return type) and every arithmetic operator in it counts one scalar
operation per component of that type; built-ins count their scalar expansion (dot of vec3 = 5,
normalize = 9, pow = 3 per component: log2, mul, exp2), constructors and swizzles count nothing
(register moves), texture built-ins count one filtered fetch each, calls count the callee. Operations
of mediump/lowp float statements are "relaxed" (the FP16 share). A `for` body is counted once and also
reported as `loop_*`, so a caller can scale it by the iterations that run (the tile's point lights).
"""

from __future__ import annotations

import re
from dataclasses import dataclass

from renderer.stage_cost import StageCost

_TYPES = {
    "float": 1, "vec2": 2, "vec3": 3, "vec4": 4, "int": 1, "ivec2": 2, "ivec3": 3, "ivec4": 4,
    "uint": 1, "uvec2": 2, "uvec3": 3, "uvec4": 4, "bool": 1, "bvec2": 2, "bvec3": 3, "bvec4": 4,
    "mat3": 9, "mat4": 16, "void": 0,
}
_SAMPLERS = ("sampler2D", "samplerCube", "sampler2DShadow", "usampler2D", "isampler2D", "sampler3D")
_PRECISIONS = ("highp", "mediump", "lowp")
_PER_COMPONENT = {
    "abs": 1, "sign": 1, "floor": 1, "ceil": 1, "fract": 1, "mod": 2, "min": 1, "max": 1, "clamp": 2,
    "mix": 2, "step": 1, "smoothstep": 4, "sqrt": 1, "inversesqrt": 1, "exp": 1, "exp2": 1, "log": 1,
    "log2": 1, "pow": 3, "sin": 1, "cos": 1, "tan": 1, "radians": 1, "greaterThan": 1, "lessThan": 1,
    "uint": 0, "int": 0, "float": 0,
}
_FIXED = {"dot": 5, "length": 6, "distance": 9, "normalize": 9, "cross": 6, "reflect": 11, "any": 1, "all": 1}
_TEXTURE = ("texture", "textureLod", "texelFetch", "textureProj", "textureGrad", "textureOffset")
_TOKEN = re.compile(r"\d+\.\d*(?:e[+-]?\d+)?u?|\.\d+(?:e[+-]?\d+)?|\d+(?:e[+-]?\d+)?u?|[A-Za-z_]\w*|"
                    r"<<=|>>=|<<|>>|<=|>=|==|!=|&&|\|\||\+=|-=|\*=|/=|\+\+|--|\S")
_ASSIGN = {"=", "+=", "-=", "*=", "/="}
_ARITH = {"+", "-", "*", "/"}
_SCALAR_OPS = {"<", ">", "<=", ">=", "==", "!=", "&&", "||", "&", "|", "^", "<<", ">>", "!"}


@dataclass(frozen=True)
class _Var:
    width: int
    relaxed: bool
    struct: str | None = None


def _strip(src: str) -> str:
    src = re.sub(r"/\*.*?\*/", " ", src, flags=re.S)
    src = re.sub(r"//[^\n]*", "", src)
    return "\n".join(line for line in src.splitlines() if not line.lstrip().startswith("#"))


def _match_brace(text: str, start: int) -> int:
    depth = 0
    for i in range(start, len(text)):
        if text[i] == "{":
            depth += 1
        elif text[i] == "}":
            depth -= 1
            if depth == 0:
                return i
    raise ValueError("unbalanced braces in shader source")


class _Counter:
    def __init__(self, src: str) -> None:
        text = _strip(src)
        self.default_relaxed = {"float": False, "int": False}
        for prec, typ in re.findall(r"\bprecision\s+(highp|mediump|lowp)\s+(float|int)\s*;", text):
            self.default_relaxed[typ] = prec != "highp"
        self.structs: dict[str, dict[str, _Var]] = {}
        for name, body in re.findall(r"\bstruct\s+(\w+)\s*\{(.*?)\}\s*;", text, flags=re.S):
            self.structs[name] = self._decls(body)
        text = re.sub(r"\bstruct\s+\w+\s*\{.*?\}\s*;", "", text, flags=re.S)
        self.functions: dict[str, tuple[_Var, dict[str, _Var], str]] = {}
        header = re.compile(r"\b(?:(highp|mediump|lowp)\s+)?(\w+)\s+(\w+)\s*\(([^)]*)\)\s*\{")
        rest, pos = [], 0
        for m in header.finditer(text):
            if m.start() < pos:
                continue
            end = _match_brace(text, m.end() - 1)
            rest.append(text[pos:m.start()])
            ret = self._var(m.group(1), m.group(2))
            params = self._decls(m.group(4).replace(",", ";"))
            self.functions[m.group(3)] = (ret, params, text[m.end():end])
            pos = end + 1
        rest.append(text[pos:])
        self.globals = self._decls("".join(rest))
        self._memo: dict[str, StageCost] = {}

    def _var(self, prec: str | None, typ: str) -> _Var:
        if typ in self.structs:
            return _Var(0, False, typ)
        base = "int" if typ.startswith(("i", "u")) and typ not in ("inversesqrt",) else "float"
        if typ.startswith("b"):
            base = "int"
        relaxed = (prec in ("mediump", "lowp")) if prec else self.default_relaxed[base]
        return _Var(_TYPES.get(typ, 1), relaxed and base == "float")

    def _decls(self, text: str) -> dict[str, _Var]:
        out: dict[str, _Var] = {}
        pat = (r"(?:\b(?:uniform|in|out|inout|const|flat)\s+)*(?:\b(highp|mediump|lowp)\s+)?"
               r"\b(\w+)\s+(\w+)\s*(?:\[\s*\w+\s*\])?\s*(?=[;=,)]|$)")
        for prec, typ, name in re.findall(pat, text):
            if typ in _TYPES or typ in self.structs or typ in _SAMPLERS:
                out[name] = self._var(prec or None, typ) if typ not in _SAMPLERS else _Var(1, False)
        return out

    def cost(self, function: str = "main") -> StageCost:
        if function not in self._memo:
            ret, params, body = self.functions[function]
            self._memo[function] = self._body(ret, {**self.globals, **params}, body)
        return self._memo[function]

    def _body(self, ret: _Var, scope: dict[str, _Var], body: str) -> StageCost:
        total = StageCost()
        tokens = _TOKEN.findall(body)
        stmt: list[str] = []
        loop_depth_at: list[int] = []  # brace depths that open a for-body
        depth = 0
        pending_for = False
        i = 0
        while i < len(tokens):
            tok = tokens[i]
            if tok == "for":
                # the header `for (init; cond; step)`: count it once like any statement, then mark the body
                j, paren = i + 1, 0
                while True:
                    paren += tokens[j] == "("
                    paren -= tokens[j] == ")"
                    j += 1
                    if paren == 0:
                        break
                for part in " ".join(tokens[i + 2 : j - 1]).split(";"):
                    total = total + self._statement(part.split(), ret, scope, bool(loop_depth_at))
                pending_for = True
                i = j
                continue
            if tok in (";", "{", "}"):
                if stmt:
                    total = total + self._statement(stmt, ret, scope, bool(loop_depth_at))
                    stmt = []
                if tok == "{":
                    depth += 1
                    if pending_for:
                        loop_depth_at.append(depth)
                        pending_for = False
                elif tok == "}":
                    if loop_depth_at and loop_depth_at[-1] == depth:
                        loop_depth_at.pop()
                    depth -= 1
            else:
                stmt.append(tok)
            i += 1
        return total

    def _lookup(self, tokens: list[str], scope: dict[str, _Var]) -> _Var | None:
        v = scope.get(tokens[0])
        k = 1
        while v is not None and k + 1 < len(tokens) and tokens[k] == ".":
            member = tokens[k + 1]
            if v.struct:
                v = self.structs[v.struct].get(member)
            else:  # swizzle
                v = _Var(len(member), v.relaxed)
            k += 2
        return v

    def _statement(self, toks: list[str], ret: _Var, scope: dict[str, _Var], in_loop: bool) -> StageCost:
        if not toks:
            return StageCost()
        width, relaxed = 1, False
        expr = toks
        k = 0
        prec = None
        while k < len(toks) and toks[k] in ("const", *_PRECISIONS):
            prec = toks[k] if toks[k] in _PRECISIONS else prec
            k += 1
        is_type = k < len(toks) and (toks[k] in _TYPES or toks[k] in self.structs)
        if is_type and k + 1 < len(toks) and re.match(r"\w+$", toks[k + 1]):
            v = self._var(prec, toks[k])
            scope[toks[k + 1]] = v
            width, relaxed = v.width, v.relaxed
            expr = toks[k + 3 :] if len(toks) > k + 2 and toks[k + 2] == "=" else []
        elif toks[0] == "return":
            width, relaxed = ret.width, ret.relaxed
            expr = toks[1:]
        elif toks[0] in ("if", "else", "while"):
            expr = toks[1:]
        else:
            eq = next((n for n, t in enumerate(toks) if t in _ASSIGN), None)
            if eq is not None:
                v = self._lookup(toks[:eq], scope)
                if v is not None:
                    width, relaxed = max(v.width, 1), v.relaxed
                expr = toks[eq + 1 :]
                if toks[eq] != "=":
                    expr = ["0", toks[eq][0], *expr]
        cost = self._expr(expr, width, relaxed, scope)
        return cost.as_loop() if in_loop else cost

    def _expr(self, toks: list[str], width: int, relaxed: bool, scope: dict[str, _Var]) -> StageCost:
        alu = 0.0
        tex = 0.0
        called = StageCost()
        prev = None
        for n, t in enumerate(toks):
            nxt = toks[n + 1] if n + 1 < len(toks) else ""
            if t in _ARITH and prev is not None and (re.match(r"\w", prev) or prev in (")", "]")):
                alu += width
            elif t in ("++", "--"):
                alu += 1
            elif t in _SCALAR_OPS or t == "?":
                alu += 1 if t != "?" else width
            elif nxt == "(":
                if t in _TEXTURE:
                    tex += 1
                elif t in _FIXED:
                    alu += _FIXED[t]
                elif t in _PER_COMPONENT:
                    alu += _PER_COMPONENT[t] * width
                elif t in self.functions:
                    called = called + self.cost(t)
            prev = t
        mine = StageCost(alu=alu, relaxed=alu if relaxed else 0.0, tex=tex)
        return mine + called


def estimate_stage(source: str) -> StageCost:
    """Operation counts of main() of one assembled stage."""
    return _Counter(source).cost("main")
