"""`fidelity`'s step for a whole batch of devices, compiled (numba), for the fleet engine.

`governors.fidelity.Fidelity` is the governor; this is the same step, line for line, on arrays of
every device's state, so that the engine's compiled tick need not call back into Python for each
device each tick. `pack` reads the state of governors that have begun, `unpack` writes it back, so
that after a run each `Fidelity` holds what it would have held had it stepped itself (phases,
search, probes, every field: tests/test_governors_compiled.py compares them). Two differences in
arithmetic, not in logic: the stability test's least-squares slopes are the closed form (numpy's
`polyfit` goes through an SVD), and the means and deviations add as numpy's pairwise sum does.
"""

from __future__ import annotations

import math

import numpy as np

from governors import fidelity as F
from governors.base import Decision, Phase, SearchStep
from governors.stability import StabilityRule
from governors.targets import MARGIN, MIN_TARGET
from simulator.jit import njit

PHASES = ("probe", "verify", "stabilize", "capped")
PROBE, VERIFY, STABILIZE, CAPPED = range(4)
PAIRWISE_MAX = 128  # numpy's pairwise sum adds up to this many values in one block
SERIES_REPEAT = int(F.PROBE_EVERY_S)  # one value per second per probe, as Fidelity builds it
# int state rows
I_TIER, I_TARGET, I_PHASE, I_PROBING, I_PFRAMES, I_BAD, I_FAILED, I_LASTUP, I_QCHANGES, I_LASTTIER, \
    I_STABLE_TIER, I_NPROBES, I_NHEAD, I_NSEARCH, I_NPHASES, I_TOP, I_REFRESH, I_WINDOW = range(18)
# float state rows
F_PROBE_FROM, F_PMS, F_NEXT, F_COOLDOWN, F_UPBLOCK, F_UPEVERY, F_LASTUP_T, F_STAB_FROM, F_STABLE_FPS, \
    F_MIN_WAIT, F_MAX_WAIT, F_MAX_SLOPE, F_MAX_CV, F_TIME_SCALE = range(14)


class Packed:
    """Every device's Fidelity state as arrays (rows: the I_* and F_* indices above)."""

    def __init__(self, n: int, n_tiers: int, capacity: int) -> None:
        self.i = np.zeros((18, n), dtype=np.int64)
        self.f = np.zeros((14, n))
        self.cost = np.ones((n, n_tiers))
        self.measured = np.full((n, n_tiers), np.nan)
        self.measured_order = np.full((n, n_tiers), -1, dtype=np.int64)  # dict insertion order
        self.probes = np.zeros((n, capacity))
        self.probe_tier = np.zeros((n, capacity), dtype=np.int64)
        self.head = np.zeros((n, capacity))
        self.search = np.zeros((n, capacity, 3))  # t_s, tier, fps
        self.phases = np.zeros((n, capacity + 1, 2))  # phase code, start_s
        self.scratch = np.zeros(capacity * SERIES_REPEAT + 1)


def supported(governors: list) -> bool:
    """Whether every governor is a plain `Fidelity` (not a subclass) that has just begun its first
    session (a reused one carries its last session's phases and search, which only its own step
    appends to), with at most 63 tiers and a stability window of at most PAIRWISE_MAX seconds."""
    return all(type(g) is F.Fidelity and len(g.phases) == 1 and not g.search and not g.probes
               and g.ctx.top < 63 and g.ctx.stability.window_s <= PAIRWISE_MAX for g in governors)


def pack(governors: list[F.Fidelity], n_ticks: int) -> Packed:
    """The state of governors that have begun (`Governor.begin`), before the first tick."""
    n_tiers = max(g.ctx.top for g in governors) + 1
    p = Packed(len(governors), n_tiers, n_ticks + 2)
    for k, g in enumerate(governors):
        assert len(g.phases) == 1 and g.phases[-1].end_s is None and not g.search and not g.probes
        rule: StabilityRule = g.ctx.stability
        p.i[:, k] = (g.tier, g.target_fps, PHASES.index(g.phase), g.probe_from is not None, g.p_frames,
                     g.bad_ticks, sum(1 << t for t in g.failed_up),
                     -1 if g.last_up is None else g.last_up[0], g.quality_changes,
                     -1 if g._last is None else g._last.tier,
                     -1 if g.stable_tier is None else g.stable_tier, 0, len(g.headroom_s), 0,
                     len(g.phases), g.ctx.top, g.ctx.refresh_hz, rule.window_s)
        p.f[:, k] = (np.nan if g.probe_from is None else g.probe_from, g.p_ms, g.next_probe,
                     g.cooldown_until, g.up_block_until, g.up_probe_every,
                     np.nan if g.last_up is None else g.last_up[1], g.stabilize_from,
                     np.nan if g.stable_fps is None else g.stable_fps, rule.min_wait_s, rule.max_wait_s,
                     rule.max_slope_pct_per_min, rule.max_cv, rule.time_scale)
        p.cost[k, : g.ctx.top + 1] = g.ctx.nominal_cost
        p.head[k, : len(g.headroom_s)] = g.headroom_s
        for j, ph in enumerate(g.phases):
            p.phases[k, j] = (PHASES.index(ph.name), ph.start_s)
    return p


def unpack(p: Packed, governors: list[F.Fidelity]) -> None:
    """Write the state back into the governors, as if each had stepped itself."""
    for k, g in enumerate(governors):
        i, f = p.i[:, k], p.f[:, k]
        g.tier = int(i[I_TIER])
        g.target_fps = int(i[I_TARGET])
        g.phase = PHASES[int(i[I_PHASE])]
        g.probe_from = None if not i[I_PROBING] else float(f[F_PROBE_FROM])
        g.p_frames, g.p_ms = int(i[I_PFRAMES]), float(f[F_PMS])
        g.bad_ticks = int(i[I_BAD])
        g.failed_up = {t for t in range(63) if int(i[I_FAILED]) >> t & 1}
        g.last_up = None if i[I_LASTUP] < 0 else (int(i[I_LASTUP]), float(f[F_LASTUP_T]))
        g.quality_changes = int(i[I_QCHANGES])
        g.stable_tier = None if i[I_STABLE_TIER] < 0 else int(i[I_STABLE_TIER])
        g.stable_fps = None if math.isnan(f[F_STABLE_FPS]) else float(f[F_STABLE_FPS])
        g.next_probe, g.cooldown_until = float(f[F_NEXT]), float(f[F_COOLDOWN])
        g.up_block_until, g.up_probe_every = float(f[F_UPBLOCK]), float(f[F_UPEVERY])
        g.stabilize_from = float(f[F_STAB_FROM])
        n_pr = int(i[I_NPROBES])
        g.probes = p.probes[k, :n_pr].tolist()
        g.probe_tier = p.probe_tier[k, :n_pr].tolist()
        g.headroom_s = p.head[k, : int(i[I_NHEAD])].tolist()
        order = np.argsort(np.where(p.measured_order[k] < 0, np.iinfo(np.int64).max, p.measured_order[k]),
                           kind="stable")
        g.measured = {int(t): float(p.measured[k, t]) for t in order if p.measured_order[k, t] >= 0}
        g.search = [SearchStep(float(t), int(tier), float(fps)) for t, tier, fps in
                    p.search[k, : int(i[I_NSEARCH])].tolist()]
        rows = p.phases[k, : int(i[I_NPHASES])].tolist()
        ends = [float(r[1]) for r in rows[1:]] + [None]
        g.phases = [Phase(PHASES[int(code)], float(start), end)
                    for (code, start), end in zip(rows, ends, strict=True)]
        g._last = Decision(g.tier, None if g.probe_from is not None else g.target_fps)


# -- the step, compiled -------------------------------------------------------------------------
@njit
def _pairwise_sum(a: np.ndarray, lo: int, n: int) -> float:
    """numpy's float64 sum of a[lo:lo + n] for n <= 128 (`PAIRWISE_MAX`): numpy adds up to 128 values
    in 8 interleaved partial sums, then those pairwise, then the rest one by one (`supported` keeps
    the stability window within it; past it numpy splits the array in halves)."""
    if n < 8:
        res = 0.0
        for j in range(lo, lo + n):
            res += a[j]
        return res
    r0, r1, r2, r3 = a[lo], a[lo + 1], a[lo + 2], a[lo + 3]
    r4, r5, r6, r7 = a[lo + 4], a[lo + 5], a[lo + 6], a[lo + 7]
    j = 8
    while j < n - (n % 8):
        r0 += a[lo + j]
        r1 += a[lo + j + 1]
        r2 += a[lo + j + 2]
        r3 += a[lo + j + 3]
        r4 += a[lo + j + 4]
        r5 += a[lo + j + 5]
        r6 += a[lo + j + 6]
        r7 += a[lo + j + 7]
        j += 8
    res = ((r0 + r1) + (r2 + r3)) + ((r4 + r5) + (r6 + r7))
    while j < n:
        res += a[lo + j]
        j += 1
    return res


@njit
def _slope_per_min(a: np.ndarray, lo: int, n: int) -> float:
    """`stability.slope_per_min` of a[lo:lo + n] (n = the last `window_s` samples or fewer)."""
    if n < 3:
        return np.inf
    xm = (n - 1) / 2.0
    vm = 0.0
    for j in range(n):
        vm += a[lo + j]
    vm /= n
    sxy = 0.0
    sxx = 0.0
    for j in range(n):
        dx = j - xm
        sxy += dx * (a[lo + j] - vm)
        sxx += dx * dx
    return abs(sxy / sxx) * 60.0


@njit
def _is_stable(a: np.ndarray, length: int, waited: float, window: int, min_wait: float, max_wait: float,
               max_slope: float, max_cv: float) -> bool:
    """`stability.is_stable` of the series a[:length]."""
    if waited >= max_wait:
        return True
    if waited < min_wait or length < window:
        return False
    lo = length - window
    mean = _pairwise_sum(a, lo, window) / window
    sq = np.empty(window)
    for j in range(window):
        d = a[lo + j] - mean
        sq[j] = d * d
    std = math.sqrt(_pairwise_sum(sq, 0, window) / window)
    cv = std / mean if mean > 0 else np.inf
    slope_pct = _slope_per_min(a, lo, window) / mean * 100.0 if mean > 0 else np.inf
    return slope_pct < max_slope and cv < max_cv


@njit
def _choose_target(fps: float, refresh: int) -> int:
    """`targets.choose_target`: the highest divisor of the refresh >= MIN_TARGET cleared with MARGIN."""
    last = refresh
    for k in range(1, refresh // MIN_TARGET + 1):
        if refresh % k == 0:
            c = refresh // k
            if c >= MIN_TARGET:
                if fps >= MARGIN * c:
                    return c
                last = c
    return last


@njit
def _predict(cost: np.ndarray, k: int, tier: int, fps_at: float, at_tier: int) -> float:
    return fps_at * cost[k, at_tier] / cost[k, tier]


@njit
def _best_tier(cost: np.ndarray, k: int, top: int, fps_at: float, at_tier: int, target: int,
               slack: float) -> int:
    for t in range(top, -1, -1):
        if _predict(cost, k, t, fps_at, at_tier) >= MARGIN * target * slack:
            return t
    return 0


@njit
def _enter(si, sf, phases, k, code, t_s):
    m = si[I_NPHASES, k]
    phases[k, m, 0] = code
    phases[k, m, 1] = t_s
    si[I_NPHASES, k] = m + 1
    si[I_PHASE, k] = code


@njit
def _on_probe(si, sf, cost, probes, probe_tier, head, phases, scratch, k, fps, t_s):
    phase = si[I_PHASE, k]
    top = si[I_TOP, k]
    tier = si[I_TIER, k]
    if phase == PROBE:
        hot = fps * F.COLD_TO_HOT
        target = _choose_target(hot, si[I_REFRESH, k]) if tier == top else MIN_TARGET
        si[I_TARGET, k] = target
        si[I_TIER, k] = _best_tier(cost, k, top, hot, tier, target, F.SAFETY)
        _enter(si, sf, phases, k, STABILIZE, t_s)
        sf[F_STAB_FROM, k] = t_s
        sf[F_NEXT, k] = t_s + F.PROBE_EVERY_S
        return
    if phase == VERIFY:
        if fps < MARGIN * si[I_TARGET, k] and tier > 0:
            si[I_TIER, k] = _best_tier(cost, k, top, fps, tier, si[I_TARGET, k], F.SAFETY)
        _enter(si, sf, phases, k, CAPPED, t_s)
        sf[F_NEXT, k] = t_s + F.UP_PROBE_EVERY_S
        return
    if phase == STABILIZE:
        m = si[I_NPROBES, k]
        probes[k, m] = fps
        probe_tier[k, m] = tier
        si[I_NPROBES, k] = m + 1
        sf[F_NEXT, k] = t_s + F.PROBE_EVERY_S
        # the per-second series of the probes at this tier, and the last three of them
        length = 0
        n_same = 0
        last3 = np.zeros(3)
        for j in range(m + 1):
            if probe_tier[k, j] == tier:
                for _ in range(SERIES_REPEAT):
                    scratch[length] = probes[k, j]
                    length += 1
                last3[n_same % 3] = probes[k, j]
                n_same += 1
        waited = t_s - sf[F_STAB_FROM, k]
        window = si[I_WINDOW, k]
        ok = waited >= sf[F_MAX_WAIT, k]
        if not ok and _is_stable(scratch, length, waited, window, sf[F_MIN_WAIT, k], sf[F_MAX_WAIT, k],
                                 sf[F_MAX_SLOPE, k], sf[F_MAX_CV, k]):
            nh = si[I_NHEAD, k]
            if nh >= window:
                lo = nh - window
                ok = _slope_per_min(head[k], lo, window) < F.HEADROOM_SLOPE_PER_MIN / sf[F_TIME_SCALE, k]
        if ok:
            # sum(same[-3:]) / len(same[-3:]), added oldest first as Python's sum does
            cnt = min(n_same, 3)
            s = 0.0
            for j in range(n_same - cnt, n_same):
                s += last3[j % 3]
            stable = s / cnt
            sf[F_STABLE_FPS, k] = stable
            si[I_STABLE_TIER, k] = tier
            at_top = _predict(cost, k, top, stable, tier)
            target = _choose_target(at_top, si[I_REFRESH, k])
            if target > MIN_TARGET and at_top < MARGIN * target * F.SAFETY:
                target = MIN_TARGET
            si[I_TARGET, k] = target
            best = _best_tier(cost, k, top, stable, tier, target, F.SAFETY)
            if best > tier:
                up = _best_tier(cost, k, top, stable, tier, target, F.UP_SLACK)
                nh = si[I_NHEAD, k]
                cool = head[k, nh - 1] < F.UP_HEADROOM if nh > 0 else False
                best = max(tier, up) if cool else tier
            if best > tier:
                si[I_LASTUP, k] = best
                sf[F_LASTUP_T, k] = t_s
            si[I_TIER, k] = best
            _enter(si, sf, phases, k, CAPPED, t_s)
            sf[F_NEXT, k] = t_s + F.UP_PROBE_EVERY_S
        return
    # capped: an up-probe; probes that fall far short back off
    nxt = tier + 1
    need = MARGIN * si[I_TARGET, k] * F.UP_SLACK
    predicted = _predict(cost, k, nxt, fps, tier)
    if predicted >= need:
        si[I_LASTUP, k] = nxt
        sf[F_LASTUP_T, k] = t_s
        si[I_TIER, k] = nxt
        sf[F_UPEVERY, k] = F.UP_PROBE_EVERY_S
    elif predicted < F.PROBE_BACKOFF_BELOW * need:
        sf[F_UPEVERY, k] = min(2.0 * sf[F_UPEVERY, k], F.UP_PROBE_MAX_S)
    sf[F_NEXT, k] = t_s + sf[F_UPEVERY, k]


@njit
def _fast_down(si, sf, k, t_s, frames, elapsed_ms, gpu_ms):
    target = si[I_TARGET, k]
    bad = (gpu_ms * target >= F.DOWN_WORK * 1000.0
           or frames * 1000.0 < F.DOWN_MISSED * target * elapsed_ms)
    si[I_BAD, k] = si[I_BAD, k] + 1 if bad else 0
    if si[I_BAD, k] < F.DOWN_TICKS or t_s < sf[F_COOLDOWN, k]:
        return False
    tier = si[I_TIER, k]
    if tier == 0:
        if target > MIN_TARGET:
            si[I_TARGET, k] = MIN_TARGET
        return False
    if si[I_LASTUP, k] == tier:
        si[I_FAILED, k] |= np.int64(1) << tier  # the step up did not hold: do not try it again
    si[I_TIER, k] = tier - 1
    si[I_BAD, k] = 0
    sf[F_COOLDOWN, k] = t_s + F.DOWN_COOLDOWN_S
    sf[F_UPBLOCK, k] = t_s + F.UP_BLOCK_S
    sf[F_NEXT, k] = max(sf[F_NEXT, k], t_s + F.PROBE_EVERY_S)
    if si[I_PHASE, k] == STABILIZE:
        si[I_NPROBES, k] = 0
        si[I_NHEAD, k] = 0
        sf[F_STAB_FROM, k] = t_s
    return True


@njit
def _begin_probe(si, sf, k, t_s):
    si[I_PROBING, k] = 1
    sf[F_PROBE_FROM, k] = t_s
    si[I_PFRAMES, k] = 0
    sf[F_PMS, k] = 0.0


@njit
def step(si, sf, cost, measured, measured_order, probes, probe_tier, head, search, phases, scratch,
         k, t_s, frames, elapsed_ms, gpu_ms, headroom):
    """`Fidelity.decide` of device k; the decision is left in its state (tier; cap = target unless
    probing)."""
    tier_before = si[I_TIER, k]
    if si[I_PROBING, k]:
        pf = sf[F_PROBE_FROM, k]
        if t_s > pf + F.PROBE_SKIP_S:
            si[I_PFRAMES, k] += frames
            sf[F_PMS, k] += elapsed_ms
        if not (t_s + 1e-9 < pf + F.PROBE_S or sf[F_PMS, k] <= 0):
            fps = si[I_PFRAMES, k] * 1000.0 / sf[F_PMS, k]
            si[I_PROBING, k] = 0
            tier = si[I_TIER, k]
            if measured_order[k, tier] < 0:
                count = 0
                for t in range(measured_order.shape[1]):
                    count += measured_order[k, t] >= 0
                measured_order[k, tier] = count
            measured[k, tier] = fps
            m = si[I_NSEARCH, k]
            search[k, m, 0] = t_s
            search[k, m, 1] = tier
            search[k, m, 2] = fps
            si[I_NSEARCH, k] = m + 1
            _on_probe(si, sf, cost, probes, probe_tier, head, phases, scratch, k, fps, t_s)
    elif not _fast_down(si, sf, k, t_s, frames, elapsed_ms, gpu_ms):
        phase = si[I_PHASE, k]
        if phase == STABILIZE:
            nh = si[I_NHEAD, k]
            head[k, nh] = headroom
            si[I_NHEAD, k] = nh + 1
        if (phase == STABILIZE or phase == VERIFY) and t_s >= sf[F_NEXT, k]:
            _begin_probe(si, sf, k, t_s)
        elif phase == CAPPED and t_s >= sf[F_NEXT, k]:
            tier = si[I_TIER, k]
            can_up = tier < si[I_TOP, k] and not (si[I_FAILED, k] >> (tier + 1)) & 1
            if can_up and headroom < F.UP_HEADROOM and t_s >= sf[F_UPBLOCK, k]:
                _begin_probe(si, sf, k, t_s)
            else:
                sf[F_NEXT, k] = t_s + sf[F_UPEVERY, k]
    if si[I_TIER, k] != tier_before:
        si[I_QCHANGES, k] += 1
    si[I_LASTTIER, k] = si[I_TIER, k]
