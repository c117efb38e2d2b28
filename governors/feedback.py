"""`feedback`: frame-time thresholds over a window, in the manner of Unity Adaptive Performance's
indexer: decrease fast when frame work is 30 % over budget, decrease when 15 % over, increase
only after a long calm window; every action is followed by a delay (hysteresis)."""

from __future__ import annotations

from governors.base import Decision, Governor, Observation

WINDOW_TICKS = 3  # control ticks of 1 s
FAST_OVER = 1.30
OVER = 1.15
UNDER = 0.65
FAST_DELAY_S = 2.0
DELAY_S = 5.0
UP_DELAY_S = 15.0


class Feedback(Governor):
    name = "feedback"

    def start(self) -> Decision:
        self.tier = self.ctx.top if self.ctx.tier is None else self.ctx.tier
        self.work: list[float] = []
        self.next_action_s = 0.0
        self.enter("feedback", 0.0)
        return Decision(self.tier, self.target_fps)

    def step(self, obs: Observation) -> Decision:
        budget = 1000.0 / self.target_fps
        # frame work is what the frame would take without the cap: max(GPU, CPU)
        self.work.append(max(obs.gpu_ms, obs.cpu_ms) / budget)
        self.work = self.work[-WINDOW_TICKS:]
        if obs.t_s < self.next_action_s or len(self.work) < WINDOW_TICKS:
            return Decision(self.tier, self.target_fps)
        load = sum(self.work) / len(self.work)
        if load > FAST_OVER and self.tier > 0:
            self._move(-1, obs.t_s + FAST_DELAY_S)
        elif load > OVER and self.tier > 0:
            self._move(-1, obs.t_s + DELAY_S)
        elif load < UNDER and self.tier < self.ctx.top:
            self._move(+1, obs.t_s + UP_DELAY_S)
        return Decision(self.tier, self.target_fps)

    def _move(self, delta: int, next_s: float) -> None:
        self.tier += delta
        self.next_action_s = next_s
        self.work.clear()
