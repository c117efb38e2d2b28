"""`fidelity`: the talk's four steps, done without leaving the target, then kept true.

- Start: with a per-GPU prior (the tier and target the server hands out) go straight to it,
  capped, and verify it with one probe. Without one, probe the top tier uncapped for 2 s and jump
  to the tier that the tier cost table predicts will hold the 30 % margin once the device has
  heated (cold FPS x COLD_TO_HOT), capped at the target.
- Stabilise while capped: every PROBE_EVERY_S lift the cap for PROBE_S and measure uncapped FPS
  (a capped frame always looks like the budget, so headroom can only be seen uncapped); the
  probe series goes through the same stability test as the talk's (stability.py), and the
  thermal headroom must have stopped rising too (HEADROOM_SLOPE_PER_MIN), because FPS alone is
  flat until the first throttle step.
- When stable: target from the probed FPS (targets.py), then the best tier predicted to hold
  FPS >= 1.3 x target, predictions scaled from measured probes by the tier cost table.
- Capped, it keeps watching: GPU work time near the budget or missed frames step down at once
  (fast); a probe every UP_PROBE_EVERY_S (backing off to UP_PROBE_MAX_S while probes fall far
  short), only while the thermal headroom is low, may step up one tier if the predicted FPS
  clears the margin with UP_SLACK to spare. After a step down the way up is closed for
  UP_BLOCK_S; a tier that was stepped up into and then had to be left is never entered again in
  the session (no flip-flop).
"""

from __future__ import annotations

from governors import stability
from governors.base import Decision, Governor, Observation, SearchStep
from governors.targets import MARGIN, MIN_TARGET, choose_target

PROBE_S = 2.0
PROBE_SKIP_S = 1.0  # the first tick of a probe is discarded (queue drains, DVFS ramps)
PROBE_EVERY_S = 15.0
COLD_TO_HOT = 0.75
DOWN_WORK = 0.95  # GPU work / budget at or over which a tick counts as over budget
DOWN_MISSED = 0.95  # delivered FPS / target under which a tick counts as missing the target
DOWN_TICKS = 3  # that many such ticks (of 1 s) in a row step down
DOWN_COOLDOWN_S = 4.0
UP_PROBE_EVERY_S = 60.0
UP_PROBE_MAX_S = 480.0
PROBE_BACKOFF_BELOW = 0.9  # a probe predicting < 90 % of what a step up needs doubles the interval
UP_HEADROOM = 0.85
UP_SLACK = 1.12
UP_BLOCK_S = 180.0
SAFETY = 1.03
HEADROOM_SLOPE_PER_MIN = 0.01


class Fidelity(Governor):
    name = "fidelity"

    def start(self) -> Decision:
        self.probes: list[float] = []  # per-probe FPS at the tier the probe ran
        self.probe_tier: list[int] = []
        self.measured: dict[int, float] = {}  # latest probed FPS per tier
        self.probe_from: float | None = None
        self.p_frames, self.p_ms = 0, 0.0
        self.next_probe = 0.0
        self.bad_ticks = 0  # consecutive ticks over budget (work) or under target (delivered)
        self.cooldown_until = 0.0
        self.up_block_until = 0.0
        self.up_probe_every = UP_PROBE_EVERY_S
        self.failed_up: set[int] = set()  # tiers a step up reached but could not hold
        self.last_up: tuple[int, float] | None = None  # (tier stepped into, when)
        self.stabilize_from = 0.0
        self.headroom_s: list[float] = []  # per-tick headroom while stabilising
        prior = self.ctx.prior
        if prior is not None:
            self.tier = prior.tier
            self.target_fps = prior.target_fps
            self.enter("verify", 0.0)
            self.next_probe = 5.0
        else:
            self.tier = self.ctx.top
            self.target_fps = MIN_TARGET
            self.enter("probe", 0.0)
            self._begin_probe(0.0)
        return self._decision()

    # -- probes ------------------------------------------------------------------------
    def _begin_probe(self, t_s: float) -> None:
        self.probe_from = t_s
        self.p_frames, self.p_ms = 0, 0.0

    def _probe_tick(self, obs: Observation) -> float | None:
        """Accumulate a probe tick; the probe's FPS when it is complete."""
        assert self.probe_from is not None
        if obs.t_s > self.probe_from + PROBE_SKIP_S:
            self.p_frames += obs.frames
            self.p_ms += obs.elapsed_ms
        if obs.t_s + 1e-9 < self.probe_from + PROBE_S or self.p_ms <= 0:
            return None
        fps = self.p_frames * 1000.0 / self.p_ms
        self.probe_from = None
        self.measured[self.tier] = fps
        self.search.append(SearchStep(obs.t_s, self.tier, fps))
        return fps

    def _predict(self, tier: int, fps_at: float, at_tier: int) -> float:
        cost = self.ctx.nominal_cost
        return fps_at * cost[at_tier] / cost[tier]

    def _best_tier(self, fps_at: float, at_tier: int, target: int, slack: float = SAFETY) -> int:
        for t in range(self.ctx.top, -1, -1):
            if self._predict(t, fps_at, at_tier) >= MARGIN * target * slack:
                return t
        return 0

    def _decision(self) -> Decision:
        cap = None if self.probe_from is not None else self.target_fps
        last = self._last
        if last is not None and last.tier == self.tier and last.cap_fps == cap:
            return last
        return Decision(self.tier, cap)

    # -- the loop ----------------------------------------------------------------------
    def step(self, obs: Observation) -> Decision:
        if self.probe_from is not None:
            fps = self._probe_tick(obs)
            if fps is not None:
                self._on_probe(fps, obs.t_s)
            return self._decision()
        if self._fast_down(obs):
            return self._decision()
        if self.phase == "stabilize":
            self.headroom_s.append(obs.headroom)
        if self.phase in ("stabilize", "verify") and obs.t_s >= self.next_probe:
            self._begin_probe(obs.t_s)
        elif self.phase == "capped" and obs.t_s >= self.next_probe:
            can_up = self.tier < self.ctx.top and self.tier + 1 not in self.failed_up
            if can_up and obs.headroom < UP_HEADROOM and obs.t_s >= self.up_block_until:
                self._begin_probe(obs.t_s)
            else:
                self.next_probe = obs.t_s + self.up_probe_every
        return self._decision()

    def _on_probe(self, fps: float, t_s: float) -> None:
        phase = self.phase
        if phase == "probe":
            hot = fps * COLD_TO_HOT
            target = choose_target(hot, self.ctx.refresh_hz) if self.tier == self.ctx.top else MIN_TARGET
            self.target_fps = target
            self.tier = self._best_tier(hot, self.tier, target)
            self.enter("stabilize", t_s)
            self.stabilize_from = t_s
            self.next_probe = t_s + PROBE_EVERY_S
            return
        if phase == "verify":
            if fps < MARGIN * self.target_fps and self.tier > 0:
                self.tier = self._best_tier(fps, self.tier, self.target_fps)
            self.enter("capped", t_s)
            self.next_probe = t_s + UP_PROBE_EVERY_S
            return
        if phase == "stabilize":
            self.probes.append(fps)
            self.probe_tier.append(self.tier)
            self.next_probe = t_s + PROBE_EVERY_S
            same = [f for f, k in zip(self.probes, self.probe_tier, strict=True) if k == self.tier]
            series = [v for v in same for _ in range(int(PROBE_EVERY_S))]  # one value per second
            waited = t_s - self.stabilize_from
            rule = self.ctx.stability
            if waited >= rule.max_wait_s or (
                stability.is_stable(series, waited, rule) and self._headroom_settled()
            ):
                self.stable_fps = sum(same[-3:]) / len(same[-3:])
                self.stable_tier = self.tier
                at_top = self._predict(self.ctx.top, self.stable_fps, self.tier)
                self.target_fps = choose_target(at_top, self.ctx.refresh_hz)
                if self.target_fps > MIN_TARGET and at_top < MARGIN * self.target_fps * SAFETY:
                    self.target_fps = MIN_TARGET
                best = self._best_tier(self.stable_fps, self.tier, self.target_fps)
                if best > self.tier:
                    # a step up is held to the same standard as the later up-probes
                    up = self._best_tier(self.stable_fps, self.tier, self.target_fps, UP_SLACK)
                    cool = self.headroom_s[-1] < UP_HEADROOM if self.headroom_s else False
                    best = max(self.tier, up) if cool else self.tier
                if best > self.tier:
                    self.last_up = (best, t_s)
                self.tier = best
                self.enter("capped", t_s)
                self.next_probe = t_s + UP_PROBE_EVERY_S
            return
        # capped: an up-probe; probes that fall far short back off (each one costs heat and battery)
        nxt = self.tier + 1
        need = MARGIN * self.target_fps * UP_SLACK
        predicted = self._predict(nxt, fps, self.tier)
        if predicted >= need:
            self.last_up = (nxt, t_s)
            self.tier = nxt
            self.up_probe_every = UP_PROBE_EVERY_S
        elif predicted < PROBE_BACKOFF_BELOW * need:
            self.up_probe_every = min(2.0 * self.up_probe_every, UP_PROBE_MAX_S)
        self.next_probe = t_s + self.up_probe_every

    def _headroom_settled(self) -> bool:
        rule = self.ctx.stability
        if len(self.headroom_s) < rule.window_s:
            return False
        return (stability.slope_per_min(self.headroom_s, rule.window_s)
                < HEADROOM_SLOPE_PER_MIN / rule.time_scale)

    def _fast_down(self, obs: Observation) -> bool:
        target = self.target_fps
        bad = (obs.gpu_ms * target >= DOWN_WORK * 1000.0
               or obs.frames * 1000.0 < DOWN_MISSED * target * obs.elapsed_ms)
        self.bad_ticks = self.bad_ticks + 1 if bad else 0
        if self.bad_ticks < DOWN_TICKS or obs.t_s < self.cooldown_until:
            return False
        if self.tier == 0:
            if self.target_fps > MIN_TARGET:
                self.target_fps = MIN_TARGET
            return False
        if self.last_up is not None and self.last_up[0] == self.tier:
            self.failed_up.add(self.tier)  # the step up did not hold: do not try it again
        self.tier -= 1
        self.bad_ticks = 0
        self.cooldown_until = obs.t_s + DOWN_COOLDOWN_S
        self.up_block_until = obs.t_s + UP_BLOCK_S
        self.next_probe = max(self.next_probe, obs.t_s + PROBE_EVERY_S)
        if self.phase == "stabilize":
            self.probes.clear()
            self.probe_tier.clear()
            self.headroom_s.clear()
            self.stabilize_from = obs.t_s
        return True
