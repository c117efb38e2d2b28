"""The governor adapter: the governor classes of `governors` (`talk`, `fidelity`, any in the
registry), the ones the simulator runs, driven by real frames.

The simulator's engine calls `Governor.decide(Observation)` once per control tick (1 s) with the
frames presented in the tick, the sum of their presentation intervals, the mean GPU and CPU work
per frame, the thermal headroom and the cap in force. `LiveGovernor` builds the same Observation
from `PresentedFrame`s: a tick closes at the first presentation at or after its end, so `t_s` and
`elapsed_ms` are the real ones. The work the governor sees is the frames' measured work, never
the time the cap slept. Nothing of a governor is reimplemented here.

The tier cost ladder comes from the data the game ships (`client.tier_costs`), not from the
simulator's cost model: this module imports `governors` (numpy) and nothing of the simulator.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

from client.frame_clock import PresentedFrame
from client.tier_costs import TierCostTable, load_tier_costs
from governors import REGISTRY, GovernorContext, Prior
from governors.base import CONTROL_TICK_S, Decision, Governor, Observation
from governors.stability import DEFAULT, StabilityRule


def make_governor(name: str, prior: Prior | None, refresh_hz: int = 60,
                  stability: StabilityRule = DEFAULT, table: TierCostTable | None = None) -> Governor:
    """The registry's governor with the context the simulator gives it: the game's tiers and the
    tier cost table the game ships (`client/data/tier_costs.json`, by default)."""
    t = table or load_tier_costs()
    ctx = GovernorContext(
        tier_names=t.tiers,
        quality=t.quality,
        nominal_cost=t.nominal_cost,
        refresh_hz=refresh_hz,
        prior=prior,
        stability=stability,
    )
    return REGISTRY[name](ctx)


@dataclass(frozen=True)
class Tick:
    """One control tick as the governor saw it, and what it decided."""

    obs: Observation
    phase: str  # the governor's phase during the tick
    decision: Decision  # what it decided at the tick's end (the next tick's tier and cap)
    tier_before: int  # the tier the tick was rendered at


class LiveGovernor:
    def __init__(self, governor: Governor, headroom: Callable[[], float] = lambda: 0.0,
                 tick_s: float = CONTROL_TICK_S) -> None:
        self.governor = governor
        self.headroom = headroom  # thermal headroom source (0.0 where the platform has none)
        self.tick_s = tick_s
        self.decision = governor.begin()
        self.ticks: list[Tick] = []
        self._next_end = tick_s
        self._frames = 0
        self._elapsed = self._work = self._cpu = 0.0

    def frame(self, f: PresentedFrame) -> Decision | None:
        """Account one presented frame; at the end of a tick, the governor's new decision."""
        self._frames += 1
        self._elapsed += f.interval_ms
        self._work += f.work_ms
        self._cpu += f.cpu_ms
        if f.t_s + 1e-9 < self._next_end:
            return None
        n = self._frames
        obs = Observation(t_s=f.t_s, frames=n, elapsed_ms=self._elapsed, gpu_ms=self._work / n,
                          cpu_ms=self._cpu / n, headroom=self.headroom(), cap_fps=self.decision.cap_fps)
        before, phase = self.decision.tier, self.governor.phase
        self.decision = self.governor.decide(obs)
        self.ticks.append(Tick(obs, phase, self.decision, before))
        self._frames = 0
        self._elapsed = self._work = self._cpu = 0.0
        # a long frame (a tier switch) may cross several tick ends: the next tick ends after it
        while self._next_end <= f.t_s + 1e-9:
            self._next_end += self.tick_s
        return self.decision

    def finish(self, t_s: float) -> None:
        self.governor.finish(t_s)
