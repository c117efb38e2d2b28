"""One fit from start to end: the rows' design, the fit alternating with the thermal simulation,
leave-one-GPU-out (with the constant predictor it must beat), the bootstrap over GPUs."""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from contracts.workload import Workload
from simulator.cost_model import CostParams
from simulator.fit import solve, trajectory
from simulator.fit.measurements import Measurement
from simulator.fit.model import FACTORS, Design, Factors, design, peak_weights

THERMAL_PASSES = 2  # refits after re-simulating the sessions (Genshin: factors move < 1 % after the first)
CANDIDATES = 3  # cold-start optima followed through the thermal alternation


@dataclass(frozen=True)
class FitResult:
    rows: list[Measurement]
    design: Design
    weights: np.ndarray  # (R, S) time at each DVFS step, at the fitted factors
    solution: solve.Solution
    fitted_fps: np.ndarray  # (R,)
    loo_fps: np.ndarray  # (R,) each GPU's rows predicted by the fit without that GPU
    loo_factors: dict[str, Factors]  # per held-out profile id
    boot: solve.Bootstrap  # refits on resampled GPUs
    baseline_loo_fps: np.ndarray  # (R,) the constant predictor, left one GPU out (`constant_loo`)

    @property
    def factors(self) -> Factors:
        return Factors.from_log(self.solution.x)

    def interval(self, lo: float = 16.0, hi: float = 84.0) -> dict[str, tuple[float, float]]:
        """Bootstrap percentile interval (68 % by default) of each factor the fit identifies. A
        factor the data do not identify has none: its refits only say where the prior and the
        starting point left it (the CPU factor of a GPU-bound game came out [1.00, 1.00]), which
        is no statement about the game."""
        if not len(self.boot.x):
            return {}
        q = np.exp(np.percentile(self.boot.x, [lo, hi], axis=0))
        return {k: (float(q[0, i]), float(q[1, i])) for i, k in enumerate(FACTORS)
                if self.solution.identified[i]}


def _arrays(rows: list[Measurement]) -> tuple[np.ndarray, np.ndarray]:
    return np.array([m.fps for m in rows]), np.array([m.censored for m in rows])


def constant_loo(rows: list[Measurement]) -> np.ndarray:
    """The trivial predictor a fit must beat, left one GPU out like the fit: each GPU's rows are
    predicted as min(their cap, the median of the other GPUs' figures), whatever the GPU. On a
    capped game where most phones sit near the cap this is hard to beat (Genshin: 60 FPS for every
    row is within 18 % on median)."""
    fps = np.array([m.fps for m in rows])
    gpu = np.array([m.profile.id for m in rows])
    cap = np.array([np.inf if m.cap is None else m.cap for m in rows])
    out = np.empty(len(rows))
    for g in set(gpu):
        held = gpu == g
        level = float(np.median(fps[~held])) if (~held).any() else float(np.median(fps))
        out[held] = np.minimum(cap[held], level)
    return out


def steps(rows: list[Measurement], bootstrap: int) -> int:
    """Units of work `fit_rows` reports to `progress`."""
    return 1 + THERMAL_PASSES + len({m.profile.id for m in rows}) + bootstrap


def fit_rows(rows: list[Measurement], base: Workload, params: CostParams, *, seed: int = 0,
             bootstrap: int = 200, progress: Callable[[int], None] | None = None) -> FitResult:
    d = design(rows, base, params)
    fps, cens = _arrays(rows)

    def weights_at(gpu: np.ndarray, cpu: np.ndarray) -> np.ndarray:
        return trajectory.step_weights(rows, d, gpu, cpu, base, params, seed)

    tick = progress or (lambda n: None)
    # The thermal side moves with the factors (a CPU-bound game leaves the GPU idle and cool, a
    # GPU-bound one throttles), so the cheapest optimum on cold starts alone need not stay the
    # cheapest once the sessions are simulated at it (Genshin: a CPU-bound game at x4.8 won on
    # cold clocks, and lost to the GPU-bound one, 47.2 against 39.5, once each was costed on its
    # own thermal trajectory). Each of the CANDIDATES cheapest cold optima is followed through the
    # alternation (searching again on the sessions it simulates), and the cheapest at the end,
    # each costed on its own trajectory, wins.
    cold = solve.local_optima(d, peak_weights(d), fps, cens)[:CANDIDATES]
    tick(1)
    best: tuple[solve.Solution, np.ndarray] | None = None
    for k, sol in enumerate(cold):
        w = peak_weights(d)
        for _ in range(THERMAL_PASSES):
            w = weights_at(d.gpu_ms(sol.x), d.frame_cpu_ms(sol.x))
            sol = solve.solve(d, w, fps, cens, x0=sol.x)
            if k == 0:
                tick(1)
        if best is None or sol.cost < best[0].cost:
            best = (sol, w)
    assert best is not None
    sol, w = best

    # leave one GPU out: refit without its rows, then simulate its sessions with that fit
    groups = sorted({m.profile.id for m in rows})
    loo_x: dict[str, np.ndarray] = {}
    gpu_loo = np.zeros_like(d.cfrac)
    cpu_loo = np.zeros(len(rows))
    for g in groups:
        held = np.array([m.profile.id == g for m in rows])
        if held.all():
            x = np.zeros(len(FACTORS))  # nothing left to fit on: the base itself
        else:
            x = solve.solve(d, w, fps, cens, counts=(~held).astype(float)).x
        loo_x[g] = x
        gpu_loo[held] = d.gpu_ms(x)[held]
        cpu_loo[held] = d.frame_cpu_ms(x)[held]
        tick(1)
    w_loo = weights_at(gpu_loo, cpu_loo)
    by_gpu = {g: d.predict(x, w_loo) for g, x in loo_x.items()}
    loo = np.array([by_gpu[m.profile.id][i] for i, m in enumerate(rows)])

    group_of = np.array([groups.index(m.profile.id) for m in rows])
    boot = solve.bootstrap(d, w, fps, cens, group_of, sol.x, bootstrap, seed, tick)
    return FitResult(rows=rows, design=d, weights=w, solution=sol,
                     fitted_fps=d.predict(sol.x, w), loo_fps=loo,
                     loo_factors={g: Factors.from_log(x) for g, x in loo_x.items()}, boot=boot,
                     baseline_loo_fps=constant_loo(rows))
