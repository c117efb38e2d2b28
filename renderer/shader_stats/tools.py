"""The external shader tools: where glslangValidator, spirv-dis and spirv-opt are, and running them.

The compiler is the Khronos reference front end (Debian `glslang-tools`) and the disassembler and
optimiser are SPIRV-Tools (Debian `spirv-tools`); `make system-deps` installs both. Everything that
shells out goes through `run()` here so that a missing tool, a hung tool and a failing tool each give
one clear error instead of a FileNotFoundError or a traceback from subprocess.
"""

from __future__ import annotations

import os
import shutil
import subprocess
from dataclasses import dataclass
from functools import lru_cache

from contracts.cli import Unavailable

# tool -> Debian package that ships it
TOOL_PACKAGES: dict[str, str] = {
    "glslangValidator": "glslang-tools",
    "spirv-dis": "spirv-tools",
    "spirv-opt": "spirv-tools",
}
# generous: the largest variant takes about 20 ms; a minute means the tool is stuck, not slow
TIMEOUT_S = 60.0


class ShaderToolsMissing(Unavailable):
    """glslangValidator / spirv-dis / spirv-opt not on PATH (the dispatcher exits 1 on it)."""


class ShaderToolError(RuntimeError):
    """A tool ran and failed, or did not finish in time, for a reason that is not the shader's fault."""


@dataclass(frozen=True)
class Tools:
    glslang: str
    spirv_dis: str
    spirv_opt: str


def _path_key() -> str:
    return os.environ.get("PATH", "")


def find_tools() -> Tools:
    """Absolute paths of the three tools; ShaderToolsMissing naming the Debian packages when any is absent."""
    return _find(_path_key())


@lru_cache(maxsize=8)
def _find(path: str) -> Tools:
    found = {tool: shutil.which(tool, path=path) for tool in TOOL_PACKAGES}
    missing = [tool for tool, where in found.items() if where is None]
    if missing:
        packages = sorted({TOOL_PACKAGES[t] for t in missing})
        raise ShaderToolsMissing(
            f"shader statistics need {', '.join(missing)} on PATH: install the Debian package"
            f"{'s' if len(packages) > 1 else ''} {' and '.join(packages)} "
            f"(`sudo apt-get install {' '.join(packages)}`, or `make system-deps`)")
    return Tools(glslang=found["glslangValidator"] or "", spirv_dis=found["spirv-dis"] or "",
                 spirv_opt=found["spirv-opt"] or "")


def run(args: list[str], *, what: str, timeout: float = TIMEOUT_S) -> subprocess.CompletedProcess[str]:
    """Run a tool; the caller decides whether a non-zero status is the shader's fault (returned as is)."""
    try:
        return subprocess.run(args, capture_output=True, text=True, timeout=timeout, check=False)
    except FileNotFoundError as exc:  # removed between find_tools() and now
        raise ShaderToolsMissing(f"{what}: {args[0]} is gone: {exc}") from exc
    except subprocess.TimeoutExpired as exc:
        raise ShaderToolError(f"{what}: {os.path.basename(args[0])} did not finish in {timeout:.0f} s") from exc


def check(proc: subprocess.CompletedProcess[str], what: str) -> str:
    """stdout of a tool run that must succeed (spirv-dis/spirv-opt on SPIR-V glslang produced)."""
    if proc.returncode != 0:
        log = (proc.stderr or proc.stdout).strip()
        raise ShaderToolError(f"{what} failed (exit {proc.returncode}): {log[-2000:]}")
    return proc.stdout


@lru_cache(maxsize=8)
def _versions(tools: Tools) -> str:
    out = []
    for exe in (tools.glslang, tools.spirv_dis, tools.spirv_opt):
        proc = run([exe, "--version"], what=f"{exe} --version", timeout=10.0)
        out.append(" ".join((proc.stdout or proc.stderr).split()[:12]))
    return " | ".join(out)


def versions() -> str:
    """The tools' version lines: part of every cache key, so an upgraded compiler recompiles."""
    return _versions(find_tools())
