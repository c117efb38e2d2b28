"""`fidelity settings seed`: initial settings for every known GPU, from the simulator.

Each profile's seed is the tier and target the `fidelity` governor settles on in a simulated
first session (no prior), so the first session of a new player already starts right."""

from __future__ import annotations

from dataclasses import dataclass

from sqlalchemy.orm import Session

from device_profiles import load_profiles
from device_profiles.store import DEFAULT_ID
from service import store
from simulator.run import RunConfig, simulate_many, summarize
from simulator.workload import DEFAULT_GAME


@dataclass(frozen=True)
class Seed:
    profile_id: str
    tier: str
    target_fps: int
    reason: str
    # the governor's last uncapped measurement on the chosen tier (None: it measured none there)
    probe_fps: float | None = None


def simulate_seeds(minutes: float = 20.0, seed: int = 0, workload: str = DEFAULT_GAME) -> list[Seed]:
    """`workload`: the game the sessions play (the default game, or a workload file such as a
    fit's); its tier names must be the service's (a fit keeps its base's). OpenGL ES 2.0-only GPUs
    get no settings: the endpoint answers "supported": false for them."""
    profiles = [p for p in load_profiles() if p.id != DEFAULT_ID and p.supported]
    cfg = RunConfig(governor="fidelity", minutes=minutes, seed=seed, workload=workload)
    out = []
    for r in simulate_many(profiles, cfg):
        s = summarize(r, cfg)
        probes = [float(m["fps"]) for m in s["search"] if m["tier"] == s["chosen_tier"]]  # type: ignore[attr-defined, index]
        out.append(Seed(r.device.id, str(s["chosen_tier"]), int(s["target_fps"]),  # type: ignore[arg-type]
                        f"seed: simulated fidelity governor, {minutes:g} min, seed {seed}, "
                        f"workload {workload}: "
                        f"{s['chosen_tier']} at {s['target_fps']} FPS",
                        probes[-1] if probes else None))
    # the default profile serves unknown GPUs: seed it as conservatively as the weakest GPU
    out.append(Seed(DEFAULT_ID, "very-low", 30, "seed: conservative default for unknown GPUs"))
    return out


def write_seeds(s: Session, seeds: list[Seed], force: bool = False) -> int:
    """Store seeds; existing GPUs keep what the policy or an admin gave them unless `force`."""
    written = 0
    for sd in seeds:
        row = store.learned(s, sd.profile_id)
        if row is not None and not force:
            continue
        if row == (sd.tier, sd.target_fps):
            continue
        store.change(s, sd.profile_id, sd.tier, sd.target_fps, "seed", sd.reason)
        written += 1
    return written
