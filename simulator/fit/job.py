"""One fit from start to end: the rows' design, the fit alternating with the thermal simulation,
leave-one-GPU-out, the bootstrap."""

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


@dataclass(frozen=True)
class FitResult:
    rows: list[Measurement]
    design: Design
    weights: np.ndarray  # (R, S) time at each DVFS step, at the fitted factors
    solution: solve.Solution
    fitted_fps: np.ndarray  # (R,)
    loo_fps: np.ndarray  # (R,) each GPU's rows predicted by the fit without that GPU
    loo_factors: dict[str, Factors]  # per held-out profile id
    boot: np.ndarray  # (B, 4) bootstrap log factors

    @property
    def factors(self) -> Factors:
        return Factors.from_log(self.solution.x)

    def interval(self, lo: float = 16.0, hi: float = 84.0) -> dict[str, tuple[float, float]]:
        """Bootstrap percentile interval of each factor (68 % by default)."""
        if not len(self.boot):
            return {}
        q = np.exp(np.percentile(self.boot, [lo, hi], axis=0))
        return {k: (float(q[0, i]), float(q[1, i])) for i, k in enumerate(FACTORS)}


def _arrays(rows: list[Measurement]) -> tuple[np.ndarray, np.ndarray]:
    return np.array([m.fps for m in rows]), np.array([m.censored for m in rows])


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
    w = peak_weights(d)
    sol = solve.solve(d, w, fps, cens)
    tick(1)
    for _ in range(THERMAL_PASSES):
        w = weights_at(d.gpu_ms(sol.x), d.frame_cpu_ms(sol.x))
        sol = solve.solve(d, w, fps, cens, x0=sol.x)
        tick(1)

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

    boot = solve.bootstrap(d, w, fps, cens, sol.x, bootstrap, seed, tick) if bootstrap else \
        np.zeros((0, len(FACTORS)))
    return FitResult(rows=rows, design=d, weights=w, solution=sol,
                     fitted_fps=d.predict(sol.x, w), loo_fps=loo,
                     loo_factors={g: Factors.from_log(x) for g, x in loo_x.items()}, boot=boot)
