"""Shader instruction statistics per tier from a real compiler: glslang (`glslangValidator`) validates each
variant as GLSL ES 3.00 and compiles it to SPIR-V, SPIRV-Tools disassembles and optimises it, and the
counts are read from the SPIR-V before and after `spirv-opt -O`.

- `tools`: finding and running the three tools; `ShaderToolsMissing` names the Debian packages.
- `compile`: one assembled stage -> validated, compiled, disassembled, optimised; cached by source hash.
- `spirv`: a reader for spirv-dis text (instructions, types, decorations, names, blocks).
- `spirv_counts`: the profiler's columns (full/half ALU, texture, conversions, flow, moves, total) and
  the point-light loop, before and after spirv-opt. (What the cost model makes of the same SPIR-V, its
  component-weighted operations, is `renderer.op_cost`.)
- `lint`: the precision lint (highp work on mediump data, conversions) and why kept findings are kept.
- `noop_example`: the talk's bone-matrix no-op example, direct indexing vs copies into locals.
- `cli`: `fidelity shader-stats`.
"""

from renderer.shader_stats.tools import ShaderToolError, ShaderToolsMissing

__all__ = ["ShaderToolError", "ShaderToolsMissing"]
