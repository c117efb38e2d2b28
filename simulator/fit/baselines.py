"""The naive predictions a studio would try first, left one GPU out exactly as the fit is.

- `constant`: each GPU's rows at min(their cap, the median of the other GPUs' figures).
- `nearest_ratio`: "take one measured phone and scale it": the other GPU whose predicted reference
  benchmark is nearest (in log), its figures of the same tier and kind (else of the same tier,
  else any), times the ratio of the two GPUs' predicted reference-benchmark FPS, capped.
- `mean_ratio`: the geometric mean of that ratio-scaled figure over every other GPU's figures of
  the same tier (else of every tier), capped.

The reference benchmark is GFXBench Manhattan 3.1 where both GPUs of a ratio run it (OpenGL ES
3.1), else Manhattan 3.0, as the calibrated cost model predicts it (`cost_model.benchmark_fps`) on
the row's profile at its SoC (`gpu.at_soc`), so the baselines see the SoC's GPU clock as the fit does.
Figures at the cap are used as they are (a studio scaling a capped figure scales the cap).
"""

from __future__ import annotations

from functools import cache

import numpy as np

from device_profiles.model import GpuProfile
from simulator.cost_model import CostParams, benchmark_fps
from simulator.fit.measurements import Measurement

NAMES = ("constant", "nearest_ratio", "mean_ratio")
LABELS = {
    "constant": "constant (the other GPUs' median figure)",
    "nearest_ratio": "nearest measured phone x reference-benchmark ratio",
    "mean_ratio": "geometric mean over the other phones x reference-benchmark ratio",
}


def _runs_31(p: GpuProfile) -> bool:
    return float(p.gles) >= 3.1


@cache
def _refs():  # type: ignore[no-untyped-def]
    from simulator.workload import reference_workloads

    return reference_workloads()


def reference_fps(p: GpuProfile, params: CostParams, bench: str) -> float:
    return benchmark_fps(p, _refs()[bench], params)


def _ratio_bench(a: GpuProfile, b: GpuProfile) -> str:
    return "manhattan31" if _runs_31(a) and _runs_31(b) else "manhattan30"


def _constant(m: Measurement, pool: list[Measurement], params: CostParams) -> float:
    return float(np.median([o.fps for o in pool]))


def _scaled(m: Measurement, o: Measurement, params: CostParams) -> float:
    b = _ratio_bench(m.profile, o.profile)
    return o.fps * reference_fps(m.profile, params, b) / reference_fps(o.profile, params, b)


def _geomean_scaled(m: Measurement, pick: list[Measurement], params: CostParams) -> float:
    return float(np.exp(np.mean([np.log(_scaled(m, o, params)) for o in pick])))


def _nearest_ratio(m: Measurement, pool: list[Measurement], params: CostParams) -> float:
    ref = np.log(reference_fps(m.profile, params, "manhattan30"))
    near = min({o.profile.id: o for o in pool}.values(), key=lambda o: (
        abs(np.log(reference_fps(o.profile, params, "manhattan30")) - ref), o.profile.id))
    same = [o for o in pool if o.profile.id == near.profile.id]
    pick = ([o for o in same if o.tier == m.tier and o.kind == m.kind]
            or [o for o in same if o.tier == m.tier] or same)
    return _geomean_scaled(m, pick, params)


def _mean_ratio(m: Measurement, pool: list[Measurement], params: CostParams) -> float:
    return _geomean_scaled(m, [o for o in pool if o.tier == m.tier] or pool, params)


_GUESS = {"constant": _constant, "nearest_ratio": _nearest_ratio, "mean_ratio": _mean_ratio}


def predict(name: str, rows: list[Measurement], params: CostParams,
            leave_out: bool = True) -> np.ndarray:
    """The baseline `name`'s prediction of every row, capped at the row's cap: from the other
    GPUs' rows (`leave_out`, the leave-one-GPU-out shape every baseline shares; a GPU alone in
    the data is guessed from its own rows), or from every row (the guess a studio would make for
    a phone not in its data, on all it measured)."""
    guess = _GUESS[name]
    out = np.empty(len(rows))
    for i, m in enumerate(rows):
        pool = [o for o in rows if o.profile.id != m.profile.id] if leave_out else rows
        v = guess(m, pool or rows, params)
        out[i] = min(v, m.cap) if m.cap is not None else v
    return out


def constant(rows: list[Measurement]) -> np.ndarray:
    return predict("constant", rows, CostParams())


def nearest_ratio(rows: list[Measurement], params: CostParams) -> np.ndarray:
    return predict("nearest_ratio", rows, params)


def mean_ratio(rows: list[Measurement], params: CostParams) -> np.ndarray:
    return predict("mean_ratio", rows, params)


def all_baselines(rows: list[Measurement], params: CostParams) -> dict[str, np.ndarray]:
    """Every baseline's leave-one-GPU-out prediction of every row, by name (NAMES order)."""
    return {k: predict(k, rows, params) for k in NAMES}
