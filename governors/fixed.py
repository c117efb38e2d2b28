"""`fixed`: one tier, no frame cap (what a game without settings logic does)."""

from __future__ import annotations

from governors.base import Decision, Governor, Observation


class Fixed(Governor):
    name = "fixed"
    capped = False

    def start(self) -> Decision:
        self.tier = self.ctx.top if self.ctx.tier is None else self.ctx.tier
        self.enter("fixed", 0.0)
        return Decision(self.tier, self.target_fps if self.capped else None)

    def step(self, obs: Observation) -> Decision:
        return Decision(self.tier, self.target_fps if self.capped else None)
