"""`talk`: exactly the algorithm of "Shading of Spellsouls" (GDC 2018), once.

1. Run at the top tier, uncapped, until the device is stable (see stability.py).
2. Determine the target frame rate from the stable FPS (targets.py).
3. Lower quality one tier at a time, measuring uncapped FPS at each (3 s to settle, 5 s to
   measure), until FPS is at least 30 % above the target (or the bottom tier is reached).
4. Cap the frame rate at the target. Nothing after that.
"""

from __future__ import annotations

from governors import stability
from governors.base import Decision, Governor, Observation, SearchStep, Window
from governors.targets import MARGIN, choose_target

SETTLE_S = 3.0
MEASURE_S = 5.0


class Talk(Governor):
    name = "talk"

    def start(self) -> Decision:
        self.tier = self.ctx.top
        self.window = Window()
        self.enter("stabilize", 0.0)
        self._reset_measure(0.0)
        return Decision(self.tier, None)

    def _reset_measure(self, t_s: float) -> None:
        self.measure_from = t_s + SETTLE_S
        self.m_frames = 0
        self.m_ms = 0.0

    def step(self, obs: Observation) -> Decision:
        if self.phase == "stabilize":
            if self.window.add(obs) and stability.is_stable(self.window.values, obs.t_s, self.ctx.stability):
                self.stable_fps = self.window.mean(30)
                self.stable_tier = self.tier
                self.target_fps = choose_target(self.stable_fps, self.ctx.refresh_hz)
                self.search.append(SearchStep(obs.t_s, self.tier, self.stable_fps))
                self._next(self.stable_fps, obs.t_s)
        elif self.phase == "search" and obs.t_s > self.measure_from:
            self.m_frames += obs.frames
            self.m_ms += obs.elapsed_ms
            if obs.t_s >= self.measure_from + MEASURE_S:
                fps = self.m_frames * 1000.0 / self.m_ms
                self.search.append(SearchStep(obs.t_s, self.tier, fps))
                self._next(fps, obs.t_s)
        capped = self.phase == "capped"
        return Decision(self.tier, self.target_fps if capped else None)

    def _next(self, fps: float, t_s: float) -> None:
        if fps >= MARGIN * self.target_fps or self.tier == 0:
            self.enter("capped", t_s)
            return
        if self.phase != "search":
            self.enter("search", t_s)
        self.tier -= 1
        self._reset_measure(t_s)
