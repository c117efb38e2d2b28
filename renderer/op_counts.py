"""Which operation counts the renderer reports per variant: compiler statistics (glslang's SPIR-V after
spirv-opt -O, renderer/shader_stats) where the tools are installed, else the source-level estimate
(renderer/shader_cost.py), named in every figure that uses them."""

from __future__ import annotations

import os

from renderer.shader_cost import StageCost
from renderer.shader_cost import count_program as source_count_program

COMPILER = "spirv-opt -O (glslang)"
SOURCE = "source estimate"


def counter() -> str:
    """FIDELITY_OP_COUNTS=source forces the estimate (the before/after comparison); default compiler."""
    if os.environ.get("FIDELITY_OP_COUNTS", "compiler") == "source":
        return SOURCE
    from renderer.shader_stats.tools import ShaderToolsMissing, find_tools

    try:
        find_tools()
    except ShaderToolsMissing:
        return SOURCE
    return COMPILER


def count_program(vertex: str, fragment: str) -> tuple[StageCost, StageCost, str]:
    if counter() == COMPILER:
        from renderer.shader_stats.cost import count_program as compiled

        v, f = compiled(vertex, fragment)
        return v, f, COMPILER
    v, f = source_count_program(vertex, fragment)
    return v, f, SOURCE
