"""Shader assembly: `#include` of technique files and tier `#define`s resolved into one GLSL ES 3.00 source.

Conditional blocks are resolved here rather than by the driver so that the source that is compiled is
exactly the source whose operations `source_estimate` counts; the tier's defines are still emitted so the
compiled text documents its own variant.
"""

from __future__ import annotations

import re
from collections.abc import Mapping
from functools import lru_cache
from pathlib import Path

SHADER_DIR = Path(__file__).with_name("shaders")
VERSION = "#version 300 es"

DefineValue = int | float | bool | str
_INCLUDE = re.compile(r'^\s*#\s*include\s+"([^"]+)"\s*$')
_DIRECTIVE = re.compile(r"^\s*#\s*(if|ifdef|ifndef|elif|else|endif|define|undef)\b(.*)$")
_IDENT = re.compile(r"\b[A-Za-z_]\w*\b")


class ShaderSourceError(ValueError):
    pass


@lru_cache(maxsize=64)
def _read(name: str) -> str:
    path = SHADER_DIR / name
    if not path.is_file():
        raise ShaderSourceError(f"shader file not found: {path}")
    return path.read_text()


def _literal(value: DefineValue) -> str:
    if isinstance(value, bool):
        return "1" if value else "0"
    return str(value)


def _evaluate(expr: str, defines: Mapping[str, str], where: str) -> bool:
    text = re.sub(r"defined\s*\(\s*(\w+)\s*\)", lambda m: "1" if m.group(1) in defines else "0", expr)
    text = re.sub(r"defined\s+(\w+)", lambda m: "1" if m.group(1) in defines else "0", text)
    # C preprocessor rule: an identifier that is not a macro evaluates to 0
    text = _IDENT.sub(lambda m: defines.get(m.group(0), "0") or "0", text)
    text = text.replace("&&", " and ").replace("||", " or ")
    text = re.sub(r"!(?!=)", " not ", text)
    try:
        return bool(eval(text, {"__builtins__": {}}, {}))
    except Exception as exc:
        raise ShaderSourceError(f"{where}: cannot evaluate #if {expr.strip()!r}") from exc


def _expand(name: str, defines: dict[str, str], out: list[str], stack: tuple[str, ...]) -> None:
    if name in stack:
        raise ShaderSourceError(f"include cycle: {' -> '.join((*stack, name))}")
    # each entry: (this branch active, some branch of this #if already taken, parent active)
    conds: list[tuple[bool, bool, bool]] = []
    active = True
    for lineno, line in enumerate(_read(name).splitlines(), 1):
        where = f"{name}:{lineno}"
        inc = _INCLUDE.match(line)
        if inc:
            if active:
                _expand(inc.group(1), defines, out, (*stack, name))
            continue
        d = _DIRECTIVE.match(line)
        if not d:
            if active:
                out.append(line)
            continue
        kind, rest = d.group(1), d.group(2).strip()
        if kind in ("if", "ifdef", "ifndef"):
            if kind == "if":
                cond = active and _evaluate(rest, defines, where)
            else:
                cond = active and ((rest in defines) == (kind == "ifdef"))
            conds.append((cond, cond, active))
            active = cond
        elif kind in ("elif", "else"):
            if not conds:
                raise ShaderSourceError(f"{where}: #{kind} without #if")
            _, taken, parent = conds[-1]
            cond = parent and not taken and (kind == "else" or _evaluate(rest, defines, where))
            conds[-1] = (cond, taken or cond, parent)
            active = cond
        elif kind == "endif":
            if not conds:
                raise ShaderSourceError(f"{where}: #endif without #if")
            active = conds.pop()[2]
        elif active and kind == "define":
            key, _, value = rest.partition(" ")
            defines[key] = value.strip() or "1"
            out.append(line)
        elif active and kind == "undef":
            defines.pop(rest, None)
            out.append(line)
    if conds:
        raise ShaderSourceError(f"{name}: unterminated #if")


def assemble(stage_file: str, defines: Mapping[str, DefineValue] | None = None) -> str:
    """The complete source of one shader stage for one variant."""
    values = {k: _literal(v) for k, v in (defines or {}).items()}
    out = [VERSION] + [f"#define {k} {v}" for k, v in sorted(values.items())]
    _expand(stage_file, dict(values), out, ())
    return "\n".join(out) + "\n"
