"""The thermal side of a prediction: how long a measured session spends at each DVFS step.

Each row that is not a cold start is played in the simulator itself (`engine.run_batch`, the same
thermal network, OS throttle and DVFS as `fidelity simulate`) at its tier, with the game's current
factors, for its session: uncapped when the result is below its cap (the phone was saturated; a
limiter it never reaches changes nothing), capped at the cap when it is censored (a phone with room
to spare clocks down and stays cooler). The time at each step over the row's window then weighs
the cost model's FPS at that step (`model.Design.predict`). The steps depend on the factors only
through how busy a capped GPU is, so the fit alternates: fit with the steps fixed, re-simulate,
refit (`solve.fit_measurements`).
"""

from __future__ import annotations

import dataclasses

import numpy as np

from contracts.workload import Workload
from governors import REGISTRY, GovernorContext
from simulator import device_model
from simulator.cost_model import CostParams
from simulator.engine import run_batch
from simulator.fit.measurements import Measurement
from simulator.fit.model import Design, peak_weights


def _governor(m: Measurement, refresh_hz: int):  # type: ignore[no-untyped-def]
    capped = m.censored and m.cap is not None and m.cap <= refresh_hz
    cap = int(m.cap) if capped and m.cap is not None else 30
    ctx = GovernorContext(tier_names=(m.tier_name,), quality=(1.0,), nominal_cost=(1.0,),
                          refresh_hz=refresh_hz, tier=0, target_fps=cap)
    return REGISTRY["fixed-capped" if capped else "fixed"](ctx)


def step_weights(rows: list[Measurement], d: Design, gpu: np.ndarray, cpu: np.ndarray,
                 base: Workload, params: CostParams, seed: int = 0) -> np.ndarray:
    """(R, S) share of each row's window at each DVFS step, when the rows' tier costs `gpu` ms
    (R, S) and `cpu` ms (R,) (`Design.gpu_ms`, `Design.frame_cpu_ms` at some factors)."""
    w = peak_weights(d)
    todo = [i for i, m in enumerate(rows) if m.window_s() is not None]
    if not todo:
        return w
    devices, govs = [], []
    for i in todo:
        m = rows[i]
        dm = device_model.build(m.profile, base, params)  # thermal network: workload-independent
        s = int(d.steps[i])
        devices.append(dataclasses.replace(dm, gpu_ms=gpu[i, None, :s].copy(),
                                           cpu_ms=np.array([cpu[i]])))
        govs.append(_governor(m, dm.refresh_hz))
    end_s = max(rows[i].window_s()[1] for i in todo)  # type: ignore[index]
    runs = run_batch(devices, govs, end_s / 60.0, seed)
    for i, run in zip(todo, runs, strict=True):
        lo, hi = rows[i].window_s()  # type: ignore[misc]
        tl = run.timeline
        sel = (tl.t_s > lo) & (tl.t_s <= hi)
        idx = np.searchsorted(np.asarray(rows[i].profile.dvfs_mhz, dtype=float),
                              tl.clock_mhz[sel])
        w[i] = np.bincount(idx, minlength=w.shape[1])[: w.shape[1]] / max(int(sel.sum()), 1)
    return w
