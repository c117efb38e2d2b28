"""The governor interface: a small object with one step function, called every control tick."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import ClassVar, NamedTuple

from governors.stability import DEFAULT as DEFAULT_STABILITY
from governors.stability import StabilityRule

REGISTRY: dict[str, type[Governor]] = {}
CONTROL_TICK_S = 1.0  # the engine calls `step` once per control tick


class Observation(NamedTuple):
    """What a real device lets a game see over the last control tick (a tuple: one is built
    per device per tick, and a frozen dataclass costs four times as much to construct)."""

    t_s: float  # session time at the end of the tick
    frames: int  # frames presented during the tick
    elapsed_ms: float  # sum of their presentation intervals
    gpu_ms: float  # mean GPU work per frame (GPU timer queries)
    cpu_ms: float  # mean CPU work per frame (performance-hint session)
    headroom: float  # latest thermal headroom sample (1.0 = severe throttling), <= 1 Hz
    cap_fps: int | None  # the frame cap in force

    @property
    def fps(self) -> float:
        return self.frames * 1000.0 / self.elapsed_ms if self.elapsed_ms > 0 else 0.0


class Decision(NamedTuple):
    tier: int
    cap_fps: int | None  # None = uncapped (no frame limiter)


@dataclass(frozen=True)
class Prior:
    """Settings known for this GPU before the session starts (handed out by the server)."""

    tier: int
    target_fps: int


@dataclass(frozen=True)
class GovernorContext:
    tier_names: tuple[str, ...]
    quality: tuple[float, ...]
    nominal_cost: tuple[float, ...]  # relative GPU cost of each tier on the studio's reference GPU
    refresh_hz: int = 60
    tier: int | None = None  # the tier for fixed governors (default: top)
    target_fps: int = 30  # target of governors that do not choose one
    prior: Prior | None = None
    # the stability test's constants; only a live run on a short clock (`fidelity play`) changes them
    stability: StabilityRule = DEFAULT_STABILITY

    @property
    def top(self) -> int:
        return len(self.tier_names) - 1


@dataclass
class Phase:
    name: str
    start_s: float
    end_s: float | None = None


@dataclass
class SearchStep:
    """One measurement the governor made while choosing quality."""

    t_s: float
    tier: int
    fps: float


class Governor:
    """Subclasses set `name`, implement `start` and `step`; `decide` counts quality changes."""

    name: ClassVar[str] = ""

    def __init_subclass__(cls, **kwargs: object) -> None:
        super().__init_subclass__(**kwargs)
        if cls.name:
            REGISTRY[cls.name] = cls

    def __init__(self, ctx: GovernorContext) -> None:
        self.ctx = ctx
        self.target_fps: int = ctx.target_fps
        self.stable_fps: float | None = None  # uncapped FPS once stable, at `stable_tier`
        self.stable_tier: int | None = None
        self.phases: list[Phase] = []
        self.search: list[SearchStep] = []
        self.quality_changes = 0
        self.phase = ""
        self._last: Decision | None = None

    # -- to implement -------------------------------------------------------------------
    def start(self) -> Decision:
        raise NotImplementedError

    def step(self, obs: Observation) -> Decision:
        raise NotImplementedError

    # -- used by the engine -------------------------------------------------------------
    def begin(self) -> Decision:
        self._last = self.start()
        return self._last

    def decide(self, obs: Observation) -> Decision:
        d = self.step(obs)
        if self._last is not None and d.tier != self._last.tier:
            self.quality_changes += 1
        self._last = d
        return d

    def finish(self, t_s: float) -> None:
        if self.phases and self.phases[-1].end_s is None:
            self.phases[-1].end_s = t_s

    # -- helpers ------------------------------------------------------------------------
    def enter(self, phase: str, t_s: float) -> None:
        if self.phases and self.phases[-1].end_s is None:
            self.phases[-1].end_s = t_s
        self.phases.append(Phase(phase, t_s))
        self.phase = phase


@dataclass
class Window:
    """Per-second FPS samples accumulated from control ticks."""

    values: list[float] = field(default_factory=list)
    _acc_frames: int = 0
    _acc_ms: float = 0.0
    _acc_t: float = 0.0
    _last_t: float | None = None

    def add(self, obs: Observation) -> bool:
        """Accumulate a tick; returns True when a new one-second sample was appended."""
        dt_s = 0.0 if self._last_t is None else obs.t_s - self._last_t
        self._last_t = obs.t_s
        self._acc_frames += obs.frames
        self._acc_ms += obs.elapsed_ms
        self._acc_t += dt_s
        if self._acc_t + 1e-9 < 1.0:
            return False
        self.values.append(self._acc_frames * 1000.0 / self._acc_ms if self._acc_ms > 0 else 0.0)
        self._acc_frames, self._acc_ms, self._acc_t = 0, 0.0, 0.0
        return True

    def mean(self, last: int) -> float:
        v = self.values[-last:]
        return sum(v) / len(v) if v else 0.0
