"""The talk's no-op example, reproduced with the reference compiler: blending two bone matrices that index
a uniform array in place (`shaders/examples/bones_direct.vert.glsl`) against copying both matrices into
locals first (`shaders/examples/bones_local.vert.glsl`); the two differ in nothing else.

What glslang 12 + SPIRV-Tools 2023.1 give (`fidelity shader-stats --noop-example`): before optimisation
the local-copy version has 4 more moves (an OpStore and an OpLoad of a function-local mat4 per bone)
and the same arithmetic; after `spirv-opt -O` (mem2reg, copy propagation) both are the same
instructions, in another order. So copying into locals is not what removes no-ops in SPIR-V: the talk's
180 no-ops, and its 20 %, came from that device's driver compiler (re-reading an indirectly indexed
uniform matrix at each use instead of once). On a compiler in SSA form the copies are free and either
form costs the same; the rule to keep is "measure on the device's own compiler".
"""

from __future__ import annotations

from collections import Counter
from dataclasses import dataclass

from renderer.shader_stats.compile import compile_variant
from renderer.shader_stats.spirv_counts import Counts, StageStats, load, stage_stats

DIRECT = "examples/bones_direct.vert.glsl"
LOCAL = "examples/bones_local.vert.glsl"


@dataclass(frozen=True)
class NoopExample:
    direct: StageStats
    local: StageStats

    def difference(self, optimized: bool) -> dict[str, int]:
        """local - direct, per column (and total)."""
        a = self.direct.pick(optimized).counts.as_dict()
        b = self.local.pick(optimized).counts.as_dict()
        return {k: b[k] - a[k] for k in a}

    def identical_after(self) -> bool:
        """Whether the optimised bodies are the same instructions (as a multiset: the local version
        loads both bones before the weights, so the order differs)."""
        def ops(stats: StageStats) -> Counter[str]:
            return Counter(i.opcode for i in load(stats.compiled.optimized).entry_point().instructions())
        return ops(self.direct) == ops(self.local)

    def as_dict(self) -> dict[str, object]:
        return {
            "files": {"direct": DIRECT, "local": LOCAL},
            "before": {"direct": self.direct.before.counts.as_dict(),
                       "local": self.local.before.counts.as_dict(),
                       "local_minus_direct": self.difference(False)},
            "after": {"direct": self.direct.after.counts.as_dict(),
                      "local": self.local.after.counts.as_dict(),
                      "local_minus_direct": self.difference(True)},
            "identical_after_spirv_opt": self.identical_after(),
        }


def run() -> NoopExample:
    return NoopExample(stage_stats(compile_variant(DIRECT)), stage_stats(compile_variant(LOCAL)))


def _row(label: str, c: Counts | dict[str, int], signed: bool = False) -> str:
    d = c.as_dict() if isinstance(c, Counts) else c
    cells = [d["full"], d["relaxed"], d["tex"], d["conv"], d["flow"], d["moves"], d["other"], d["total"]]
    fmt = "{:>+7d}" if signed else "{:>7d}"
    return f"{label:<28}" + "".join(fmt.format(v) for v in cells)


def report(ex: NoopExample) -> str:
    head = f"{'':<28}" + "".join(f"{h:>7}" for h in ("full", "half", "tex", "conv", "flow", "moves", "other",
                                                      "total"))
    lines = ["no-op example: two bone matrices blended, uniform array indexed in place vs copied to locals",
             f"  {DIRECT}  vs  {LOCAL}", head]
    for optimized, title in ((False, "glslang"), (True, "spirv-opt -O")):
        lines.append(_row(f"{title}: direct", ex.direct.pick(optimized).counts))
        lines.append(_row(f"{title}: locals", ex.local.pick(optimized).counts))
        lines.append(_row(f"{title}: locals - direct", ex.difference(optimized), signed=True))
    if ex.identical_after():
        lines.append("after spirv-opt both are the same instructions (in another order): the copies cost "
                     "nothing in SSA form; the talk's 180 no-ops were its driver's")
    else:
        lines.append("after spirv-opt the two still differ")
    return "\n".join(lines)
