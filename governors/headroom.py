"""`headroom`: thermal headroom mapped straight to a tier, like the ADPF Unreal plugin
(below 0.75 the top tier, then one tier lower per band, else the bottom), capped at the target."""

from __future__ import annotations

from governors.base import Decision, Governor, Observation

BANDS = (0.75, 0.85, 0.95, 1.0)  # headroom upper bounds for top, top-1, top-2, top-3


class Headroom(Governor):
    name = "headroom"

    def start(self) -> Decision:
        self.tier = self.ctx.top
        self.enter("headroom", 0.0)
        return Decision(self.tier, self.target_fps)

    def step(self, obs: Observation) -> Decision:
        drop = next((i for i, b in enumerate(BANDS) if obs.headroom < b), len(BANDS))
        self.tier = max(self.ctx.top - drop, 0)
        return Decision(self.tier, self.target_fps)
