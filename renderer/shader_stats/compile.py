"""Compiling one assembled shader stage: validate it as GLSL ES 3.00, compile it to SPIR-V, disassemble
it, optimise it with spirv-opt -O and disassemble that too; results cached by source hash.

The renderer's shaders are GLSL ES 3.00, and that is what `glslangValidator` validates first (a shader
that an ES 3.0 phone would reject fails here). SPIR-V for ES needs `#version 310 es`, so the SPIR-V is
compiled from a copy whose version line says 310, under OpenGL semantics (`-G`) with bindings and
locations assigned automatically (plain uniforms and unlocated varyings are legal ES 3.00); mediump comes
out decorated RelaxedPrecision. `-g` adds OpLine, which spirv-opt carries through inlining, so the lint
can name the GLSL line of an optimised instruction; it changes no other instruction.

Cache: in memory per process, and on disk under `$FIDELITY_SHADER_CACHE` (default
`$XDG_CACHE_HOME/fidelity/shader-stats`, else `~/.cache/...`: `contracts.cache`; `off` disables it),
keyed by the source, the stage, the flags and the tools' versions, so an upgraded compiler recompiles.
"""

from __future__ import annotations

import hashlib
import json
import os
import re
import tempfile
from collections.abc import Mapping
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Literal

from contracts.cache import user_cache_dir
from renderer.shader_source import DefineValue, assemble
from renderer.shader_stats import tools

Stage = Literal["vert", "frag"]
SPIRV_FLAGS = ("-G", "--auto-map-bindings", "--auto-map-locations", "-g")
_VERSION_LINE = re.compile(r"^\s*#\s*version\s+\d+\s+es\s*$")
_CACHE_FORMAT = 1

_memory: dict[str, CompiledStage] = {}


class ShaderCompileError(ValueError):
    """The shader itself is wrong: glslang's log says why."""


@dataclass(frozen=True)
class CompiledStage:
    stage: Stage
    source: str  # the ES 3.00 source as assembled
    source_310: str  # the copy compiled to SPIR-V; OpLine numbers refer to its lines (= the source's)
    spirv: str  # spirv-dis --raw-id of glslang's output
    optimized: str  # spirv-dis --raw-id of spirv-opt -O
    key: str

    def source_line(self, line: int | None) -> str:
        if line is None:
            return ""
        lines = self.source_310.splitlines()
        return lines[line - 1].strip() if 1 <= line <= len(lines) else ""


def stage_of(stage_file: str) -> Stage:
    """`mesh.vert.glsl` -> vert, `lit.frag.glsl` -> frag: the stage is in the file name."""
    parts = Path(stage_file).name.split(".")
    if "vert" in parts[1:]:
        return "vert"
    if "frag" in parts[1:]:
        return "frag"
    raise ValueError(f"{stage_file}: cannot tell the stage from the file name (expected .vert or .frag)")


def as_310(source: str) -> str:
    lines = source.split("\n")
    first = next((n for n, line in enumerate(lines) if line.strip()), None)
    if first is None or not _VERSION_LINE.match(lines[first]):
        raise ShaderCompileError("the assembled source does not start with a `#version ... es` line")
    lines[first] = "#version 310 es"
    return "\n".join(lines)


def _cache_dir() -> Path | None:
    setting = os.environ.get("FIDELITY_SHADER_CACHE", "")
    if setting.lower() in ("off", "0", "no", "false"):
        return None
    return Path(setting) if setting else user_cache_dir("shader-stats")


def _key(source: str, stage: Stage) -> str:
    h = hashlib.sha256()
    for part in (str(_CACHE_FORMAT), tools.versions(), " ".join(SPIRV_FLAGS), stage, source):
        h.update(part.encode())
        h.update(b"\0")
    return h.hexdigest()


def _load(key: str) -> CompiledStage | None:
    d = _cache_dir()
    if d is None:
        return None
    try:
        data = json.loads((d / f"{key}.json").read_text())
        return CompiledStage(**data)
    except (OSError, ValueError, TypeError):
        return None  # absent or unreadable: just recompile


def _store(stage: CompiledStage) -> None:
    d = _cache_dir()
    if d is None:
        return
    try:
        d.mkdir(parents=True, exist_ok=True)
        # written whole and renamed: another process reading the cache never sees half a file
        fd, tmp = tempfile.mkstemp(dir=d, suffix=".tmp")
        with os.fdopen(fd, "w") as fh:
            json.dump(asdict(stage), fh)
        os.replace(tmp, d / f"{stage.key}.json")
    except OSError:
        pass  # a read-only home is no reason to fail: the cache only saves time


def _glslang_log(proc_stdout: str, proc_stderr: str, name: str) -> str:
    # glslang prints the file name first and `ERROR: 0:LINE: ...` lines; keep what explains the failure
    lines = [ln for ln in (proc_stdout + proc_stderr).splitlines() if ln.strip() and ln.strip() != name]
    return "\n".join(lines[-40:])


def compile_source(source: str, stage: Stage, name: str = "shader") -> CompiledStage:
    """Validate `source` (an assembled `#version 300 es` stage) and return its SPIR-V, plain and optimised."""
    key = _key(source, stage)
    hit = _memory.get(key) or _load(key)
    if hit is not None:
        _memory[key] = hit
        return hit
    t = tools.find_tools()
    with tempfile.TemporaryDirectory(prefix="fidelity-shader-") as tmp:
        src = Path(tmp) / f"shader.{stage}"
        src.write_text(source)
        proc = tools.run([t.glslang, str(src)], what=f"{name}: glslangValidator (ES 3.00)")
        if proc.returncode != 0:
            raise ShaderCompileError(f"{name} ({stage}) is not valid GLSL ES 3.00:\n"
                                     f"{_glslang_log(proc.stdout, proc.stderr, str(src))}")
        src310 = Path(tmp) / f"shader310.{stage}"
        text310 = as_310(source)
        src310.write_text(text310)
        spv, opt = Path(tmp) / "shader.spv", Path(tmp) / "shader.opt.spv"
        proc = tools.run([t.glslang, *SPIRV_FLAGS, "-o", str(spv), str(src310)],
                         what=f"{name}: glslangValidator (SPIR-V)")
        if proc.returncode != 0:
            raise ShaderCompileError(f"{name} ({stage}) validates as ES 3.00 but does not compile to SPIR-V "
                                     f"as 310 es:\n{_glslang_log(proc.stdout, proc.stderr, str(src310))}")
        dis = tools.check(tools.run([t.spirv_dis, "--raw-id", str(spv)], what=f"{name}: spirv-dis"),
                          f"{name}: spirv-dis")
        tools.check(tools.run([t.spirv_opt, "-O", str(spv), "-o", str(opt)], what=f"{name}: spirv-opt"),
                    f"{name}: spirv-opt -O")
        dis_opt = tools.check(tools.run([t.spirv_dis, "--raw-id", str(opt)], what=f"{name}: spirv-dis"),
                              f"{name}: spirv-dis (optimised)")
    out = CompiledStage(stage=stage, source=source, source_310=text310, spirv=dis, optimized=dis_opt, key=key)
    _memory[key] = out
    _store(out)
    return out


def compile_variant(stage_file: str, defines: Mapping[str, DefineValue] | None = None) -> CompiledStage:
    """Assemble one stage file with a variant's defines (renderer.shader_source) and compile it."""
    return compile_source(assemble(stage_file, defines), stage_of(stage_file), name=stage_file)
