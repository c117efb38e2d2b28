"""One shader stage's operations, as the cost model reads them: alu (scalar operations, weighted like
FLOPs), relaxed (the share run at the profile's FP16 rate), tex (filtered fetches), and loop_* the
same for the point-light loop, which the caller scales by the lights per tile. Its own module because
both counters fill it (`renderer.op_cost` from the SPIR-V, `renderer.source_estimate` from the GLSL
text) and `op_cost` chooses between them: the estimate imports this, never `op_cost`.
"""

from __future__ import annotations

from dataclasses import dataclass


@dataclass(frozen=True)
class StageCost:
    alu: float = 0.0
    relaxed: float = 0.0
    tex: float = 0.0
    loop_alu: float = 0.0
    loop_relaxed: float = 0.0
    loop_tex: float = 0.0

    def __add__(self, o: StageCost) -> StageCost:
        return StageCost(*(a + b for a, b in zip(self._t(), o._t(), strict=True)))

    def _t(self) -> tuple[float, ...]:
        return (self.alu, self.relaxed, self.tex, self.loop_alu, self.loop_relaxed, self.loop_tex)

    def as_loop(self) -> StageCost:
        return StageCost(self.alu, self.relaxed, self.tex, self.alu, self.relaxed, self.tex)

    def alu_with_loop(self, iterations: float) -> float:
        return self.alu + (iterations - 1.0) * self.loop_alu

    def relaxed_with_loop(self, iterations: float) -> float:
        return self.relaxed + (iterations - 1.0) * self.loop_relaxed

    def tex_with_loop(self, iterations: float) -> float:
        return self.tex + (iterations - 1.0) * self.loop_tex

    def as_dict(self) -> dict[str, float]:
        return {"alu": self.alu, "relaxed": self.relaxed, "tex": self.tex, "loop_alu": self.loop_alu,
                "loop_relaxed": self.loop_relaxed, "loop_tex": self.loop_tex}
