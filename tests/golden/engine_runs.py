"""Golden outputs of the fleet engine: `python tests/golden/engine_runs.py` records them (engine_runs.npz).

Recorded from the numpy engine of commit a041467 (`simulator/engine_numpy.py` keeps it, as the
reference) before the engine was compiled; `tests/test_engine_golden.py` checks the engine against
them. Every case is one `run_batch` call; `digest` flattens its runs into named arrays (every
per-device figure, the per-second timelines, the frame-time histograms and what each governor
decided). Regenerate only after a deliberate change to the model (a profile, the cost model, a
governor), from the reference engine (`--reference`), and commit the file with the change.
"""

from __future__ import annotations

import sys
from collections.abc import Callable
from pathlib import Path

import numpy as np

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE.parents[1]))

GOLDEN = HERE / "engine_runs.npz"
FLEET_SEED = 0


def _fleet() -> list:
    from device_profiles import load_profiles
    from device_profiles.store import DEFAULT_ID

    return [p for p in load_profiles() if p.id != DEFAULT_ID]


def _sample() -> list:
    fleet = _fleet()
    return fleet[:: max(len(fleet) // 8, 1)][:8]


def cases() -> dict[str, Callable[[], list]]:
    """name -> a function returning the runs of that case (through `simulator.run.simulate_many`)."""
    from governors import REGISTRY, Prior
    from simulator.run import RunConfig, simulate_many

    out: dict[str, Callable[[], list]] = {
        # the bench's fleet (bench/fleet_throughput.py)
        "fleet-fidelity": lambda: simulate_many(_fleet(), RunConfig("fidelity", 20.0, FLEET_SEED)),
    }
    for name in sorted(REGISTRY):
        out[f"sample-{name}"] = lambda name=name: simulate_many(_sample(), RunConfig(name, 4.0, 7))
    out["sample-fidelity-prior-hot"] = lambda: simulate_many(
        _sample(), RunConfig("fidelity", 4.0, 3, ambient_c=35.0, start_c=50.0),
        priors={p.id: Prior(2, 30) for p in _sample()})
    out["sample-fixed-capped-low"] = lambda: simulate_many(
        _sample(), RunConfig("fixed-capped", 3.0, 9, tier="low", target_fps=60))
    out["sample-fidelity-onscreen"] = lambda: simulate_many(
        _sample(), RunConfig("fidelity", 3.0, 5, onscreen=True))
    out["sample-talk-onscreen-double"] = lambda: simulate_many(
        _sample(), RunConfig("talk", 3.0, 5, onscreen=True, buffering="double"))
    return out


def digest(runs: list, timelines: bool = True) -> dict[str, np.ndarray]:
    def col(f: Callable) -> np.ndarray:
        return np.array([f(r) for r in runs])

    out = {
        "frames": col(lambda r: r.frames),
        "total_ms": col(lambda r: r.total_ms),
        "on_target_ms": col(lambda r: r.on_target_ms),
        "jank_frames": col(lambda r: r.jank_frames),
        "energy_j": col(lambda r: r.energy_j),
        "max_soc_c": col(lambda r: r.max_soc_c),
        "max_skin_c": col(lambda r: r.max_skin_c),
        "battery_end_pct": col(lambda r: r.battery_end_pct),
        "hist": np.stack([r.hist for r in runs]),
        "hist_first_minute": np.stack([r.hist_first_minute for r in runs]),
        "target_fps": col(lambda r: r.governor.target_fps),
        "stable_fps": col(lambda r: np.nan if r.governor.stable_fps is None else r.governor.stable_fps),
        "stable_tier": col(lambda r: -1 if r.governor.stable_tier is None else r.governor.stable_tier),
        "quality_changes": col(lambda r: r.governor.quality_changes),
        "phases": np.array(["|".join(f"{p.name}@{p.start_s:g}-{p.end_s}" for p in r.governor.phases)
                            for r in runs]),
        "search": np.array(["|".join(f"{s.t_s:g}:{s.tier}:{s.fps!r}" for s in r.governor.search)
                            for r in runs]),
    }
    if not timelines:  # the whole fleet's would be megabytes: its per-run figures say enough
        return out
    for k in ("fps", "gpu_ms", "clock_mhz", "soc_c", "skin_c", "battery_pct", "power_w", "tier", "headroom"):
        out[f"timeline.{k}"] = np.stack([getattr(r.timeline, k) for r in runs])
    return out


def record(path: Path = GOLDEN) -> None:
    arrays: dict[str, np.ndarray] = {}
    for name, run in cases().items():
        for k, v in digest(run(), timelines=not name.startswith("fleet")).items():
            arrays[f"{name}/{k}"] = v
    np.savez_compressed(path, **arrays)
    print(f"wrote {path} ({path.stat().st_size:,} bytes, {len(arrays)} arrays)")


if __name__ == "__main__":
    if "--reference" in sys.argv:
        import simulator.engine_numpy as ref
        import simulator.run

        simulator.run.run_batch = ref.run_batch  # type: ignore[assignment]
    record()
