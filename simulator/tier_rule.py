"""The one tier rule: which tier and target FPS a GPU gets for a game. `fidelity settings seed`,
`fidelity predict --workload`, the fit report, the dashboard's predicted tier and both demo stories
call `choose_tiers` (or `game_tiers`, its cached answer for a whole fleet), and nothing else picks.

The rule. Play the game's top tier uncapped on the profile in the simulator for 30 minutes from a
cold start (`engine.run_batch`, 25 C ambient); a tier's *settled* FPS is its FPS at the DVFS steps
the GPU spent minutes 20-30 at (an uncapped GPU-bound game keeps the GPU saturated whatever its
tier, so the clocks it settles at are the top tier's). Then the talk's two steps on those figures:
the target is the highest divisor of the display refresh down to 30 that the top tier's settled
FPS clears by the 30 % margin (`governors.targets`), and the tier is the best whose settled FPS
clears 1.3 x that target (none: the lowest, and `holds` is false). The fallback profile that
serves GPUs no profile knows gets the lowest tier at 30 FPS (`fallback`): whoever reports under it
says nothing about the next unknown GPU.

Why this rule and not another:
- *What a player's first session should start on*: the settings the device holds once it is hot,
  not what it shows cold. The client's governor starts on the served settings and verifies them
  with one probe; a seed too high costs the player the worst minutes of the session (stutter as
  the heat arrives, then a step down), a seed on the safe side costs some quality that the
  governor's up-probes and the service's policy take back from evidence. The settled FPS are
  those of the hottest sustained load the game can put on the device (its top tier, uncapped), so
  a tier that holds the margin there holds it capped at the target too. Seeding from a simulated
  session of the `fidelity` governor instead (what the seed did before) inherits that governor's
  shortcuts: it scales probes by the reference GPU's cost table, so a GPU whose own table differs
  lands a tier off (Adreno 505 on `very-low` where its settled `low` holds 46 FPS over the 39 it
  needs), and it probes while capped and cool, so it picks 60 FPS targets the top tier does not
  clear by the margin once hot (Apple A11, Mali-G615 MC6).
- *Deterministic per seed*: the only randomness is the engine's seeded frame noise; no governor
  path (when a probe lands against a throttle step) decides the outcome (`bench/tier_rule.py`
  counts the GPUs whose answer changes with the seed, for the rule and for a played session).
- *Cost*: one batched run of every profile (`bench/tier_rule.py` prints it against a 20-minute
  session of each), and `game_tiers` keeps the answer per workload content and seed, in the
  process and in the user cache, so a server's dashboard does not simulate the fleet.

The talk's own algorithm, played once (`talk_played`: the `talk` governor measures at the moment
its FPS looks stable, often before the device has heated, so it can pick a tier that does not
hold) is shown beside the rule where it explains something, labelled as the talk's.
"""

from __future__ import annotations

import hashlib
import json
import os
from dataclasses import dataclass
from pathlib import Path
from threading import Lock

import numpy as np

from contracts.cache import user_cache_dir
from contracts.workload import Workload
from device_profiles.model import GpuProfile
from device_profiles.store import DEFAULT_ID
from governors import REGISTRY, GovernorContext
from governors.targets import MARGIN, MIN_TARGET, choose_target
from simulator import device_model
from simulator.cost_model import CostParams, pass_times
from simulator.engine import run_batch
from simulator.fit.gpu import fleet_profiles
from simulator.fit.measurements import SETTLED_FROM_MINUTES, SETTLED_MINUTES
from simulator.workload import content_hash

LIMITS = ("alu", "tex", "mem", "cpu")
RULE = "tier rule"  # how seeds, reports and pages name this rule


@dataclass(frozen=True)
class ProfilePrediction:
    """What the rule gives one profile, with the figures it comes from."""

    profile: GpuProfile
    peak_fps: np.ndarray  # (tiers,) cold start, top DVFS step
    settled_fps: np.ndarray  # (tiers,)
    target_fps: int
    tier: int  # the rule's tier
    holds: bool  # the tier holds 1.3 x target once settled
    bound_by: str  # the limit that costs the top tier most: alu, tex, mem or cpu
    settled_share: np.ndarray  # (steps,) share of minutes 20-30 at each DVFS step

    def as_dict(self, w: Workload) -> dict[str, object]:
        names = [t.name for t in w.tiers]
        return {
            "profile": self.profile.id,
            "name": self.profile.name,
            "peak_fps": {n: round(float(v), 1) for n, v in zip(names, self.peak_fps, strict=True)},
            "settled_fps": {n: round(float(v), 1)
                            for n, v in zip(names, self.settled_fps, strict=True)},
            "target_fps": self.target_fps,
            "tier": names[self.tier],
            "holds_margin": self.holds,
            "bound_by": self.bound_by,
        }

    def choice(self, w: Workload) -> TierChoice:
        return TierChoice(self.profile.id, w.tiers[self.tier].name, self.target_fps, self.holds,
                          round(float(self.settled_fps[self.tier]), 2))


@dataclass(frozen=True)
class TierChoice:
    """The rule's answer for one profile: tier, target, and the settled FPS behind it (None for
    the fallback profile, which is not simulated)."""

    profile_id: str
    tier: str
    target_fps: int
    holds: bool
    settled_fps: float | None


def tier_from_settled(settled: np.ndarray, refresh_hz: int) -> tuple[int, int, bool]:
    """(tier, target, holds) from settled FPS per tier (tiers,): the target from the top tier,
    then the best tier holding MARGIN x it (the lowest when none does)."""
    target = choose_target(float(settled[-1]), refresh_hz)
    ok = np.nonzero(settled >= MARGIN * target)[0]
    return (int(ok[-1]) if len(ok) else 0), target, bool(len(ok))


def fallback(w: Workload) -> TierChoice:
    """The fallback profile's settings (GPUs no profile knows): the lowest tier at 30 FPS."""
    return TierChoice(DEFAULT_ID, w.tiers[0].name, MIN_TARGET, False, None)


def _bound_by(profile: GpuProfile, w: Workload, params: CostParams, cpu_ms: float) -> str:
    t = pass_times(profile, w.tiers[-1], w.resolution or profile.device.resolution, params)
    if cpu_ms > 1e3 * float(t.seconds(np.ones(1))[0]):
        return "cpu"
    per_pass = np.stack([t.alu, t.tex, t.mem])  # (3, passes): each pass costs its largest
    which = per_pass.argmax(axis=0)
    totals = [float(per_pass[k][which == k].sum()) for k in range(3)]
    return LIMITS[int(np.argmax(totals))]


def choose_tiers(w: Workload, profiles: list[GpuProfile], params: CostParams | None = None,
                 seed: int = 0) -> list[ProfilePrediction]:
    """The rule (module docstring) for each of `profiles` (simulated profiles: not the fallback)
    playing `w`, with cold and settled FPS per tier. A profile's answer does not depend on the
    others in the batch (each device draws its own noise)."""
    if params is None:
        from simulator.run import params as calibrated

        params = calibrated()
    devices = [device_model.build(p, w, params) for p in profiles]
    top = len(w.tiers) - 1
    govs = [REGISTRY["fixed"](GovernorContext(
        tier_names=tuple(t.name for t in w.tiers), quality=tuple(t.quality for t in w.tiers),
        nominal_cost=(1.0,) * len(w.tiers), refresh_hz=d.refresh_hz, tier=top)) for d in devices]
    runs = run_batch(devices, govs, SETTLED_MINUTES, seed)
    out = []
    for p, d, run in zip(profiles, devices, runs, strict=True):
        fps = 1000.0 / np.maximum(d.gpu_ms, d.cpu_ms[:, None])  # (tiers, steps)
        tl = run.timeline
        sel = tl.t_s > SETTLED_FROM_MINUTES * 60.0
        steps = np.searchsorted(d.clocks_mhz, tl.clock_mhz[sel])
        share = np.bincount(steps, minlength=len(d.clocks_mhz)) / max(int(sel.sum()), 1)
        settled = fps @ share
        tier, target, holds = tier_from_settled(settled, d.refresh_hz)
        out.append(ProfilePrediction(p, fps[:, -1], settled, target, tier, holds,
                                     _bound_by(p, w, params, float(d.cpu_ms[-1])), share))
    return out


_CACHE: dict[tuple[str, int], dict[str, TierChoice]] = {}
_LOCK = Lock()


def game_tiers(w: Workload, seed: int = 0) -> dict[str, TierChoice]:
    """The rule's answer for every profile id that gets settings (`fit.gpu.fleet_profiles`:
    every GPU that can run the game; and the fallback), in the profiles' order with the fallback
    last; kept per workload content and seed for the life of the process and in the user cache
    (`cache_file`), so that a server answers its first dashboard without a fleet simulation."""
    key = (content_hash(w), seed)
    with _LOCK:
        hit = _CACHE.get(key)
        if hit is None:
            profiles = fleet_profiles()
            path = cache_file(w, seed, profiles)
            hit = _read_cache(path)
            if hit is None:
                hit = {p.profile.id: p.choice(w) for p in choose_tiers(w, profiles, seed=seed)}
                hit[DEFAULT_ID] = fallback(w)
                _write_cache(path, hit)
            if len(_CACHE) >= 8:
                _CACHE.pop(next(iter(_CACHE)))
            _CACHE[key] = hit
        return hit


_SOC_CACHE: dict[tuple[str, int], dict[tuple[str, str], TierChoice]] = {}


def soc_tiers(w: Workload, seed: int = 0) -> dict[tuple[str, str], TierChoice]:
    """The rule's answer for every (profile id, SoC name) where the profile ships in a SoC the
    SoC table gives a figure for (`device_profiles.socs`: its GPU clock, its CPU's single-core
    score), costed at that SoC (`socs.with_soc`; the id stays the GPU's); SoCs that change nothing
    of the profile are left out, and so is the SoC of the profile's own reference device
    (`socs.reference_device_soc`): the profile is that phone, so its answer is the profile's, the
    one `predict`, the fit report and the seed agree on. One batch of simulations, kept per
    workload content and seed like `game_tiers` (the cache file's hash covers the SoC-costed
    profiles' figures)."""
    from device_profiles.socs import reference_device_soc, soc_level, socs_of, with_soc

    key = (content_hash(w), seed)
    with _LOCK:
        hit = _SOC_CACHE.get(key)
        if hit is not None:
            return hit
        todo: list[tuple[str, str, GpuProfile]] = []
        for p in fleet_profiles():
            home = reference_device_soc(p)
            for soc in socs_of(p.id):
                if home is not None and soc.soc == home.soc:
                    continue
                level = soc_level(p, soc)
                costed = p if level is None else with_soc(p, level)
                if costed is not p:
                    todo.append((p.id, soc.soc, costed))
        path = cache_file(w, seed, [c for *_, c in todo])
        path = None if path is None else path.with_name(f"socs-{path.name}")
        flat = _read_cache(path)
        if flat is None:
            runs = choose_tiers(w, [c for *_, c in todo], seed=seed) if todo else []
            flat = {f"{pid}|{soc}": r.choice(w)
                    for (pid, soc, _), r in zip(todo, runs, strict=True)}
            _write_cache(path, flat)
        hit = {}
        for k, a in flat.items():
            pid, soc = k.split("|", 1)
            hit[(pid, soc)] = TierChoice(pid, a.tier, a.target_fps, a.holds, a.settled_fps)
        if len(_SOC_CACHE) >= 8:
            _SOC_CACHE.pop(next(iter(_SOC_CACHE)))
        _SOC_CACHE[key] = hit
        return hit


def cache_file(w: Workload, seed: int, profiles: list[GpuProfile]) -> Path | None:
    """$XDG_CACHE_HOME/fidelity/tier-rule/<hash>.json, the hash of everything the answer depends
    on: the workload's content, the seed, every profile's figures, the calibrated cost model and
    the simulator's and the governors' source; FIDELITY_TIER_RULE_CACHE=off disables it, or names
    another folder."""
    setting = os.environ.get("FIDELITY_TIER_RULE_CACHE", "")
    if setting == "off":
        return None
    from simulator.run import params

    h = hashlib.sha256(f"{content_hash(w)}:{seed}:".encode())
    h.update(json.dumps([p.model_dump(mode="json") for p in profiles], sort_keys=True).encode())
    h.update(json.dumps(params().to_dict(), sort_keys=True, default=str).encode())
    # the simulator's and the governors' source (a governor decides what a session settles at)
    here = Path(__file__).resolve().parent
    for src in sorted([*here.rglob("*.py"), *(here.parent / "governors").rglob("*.py")]):
        h.update(src.read_bytes())
    base = Path(setting) if setting else user_cache_dir("tier-rule")
    return base / f"{h.hexdigest()[:32]}.json"


def _read_cache(path: Path | None) -> dict[str, TierChoice] | None:
    if path is None or not path.is_file():
        return None
    try:
        return {pid: TierChoice(pid, *row) for pid, row in json.loads(path.read_text()).items()}
    except (OSError, ValueError, TypeError):
        return None  # a damaged cache file is recomputed


def _write_cache(path: Path | None, answers: dict[str, TierChoice]) -> None:
    if path is None:
        return
    doc = {pid: [a.tier, a.target_fps, a.holds, a.settled_fps] for pid, a in answers.items()}
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        tmp = path.with_suffix(f".{os.getpid()}.tmp")
        tmp.write_text(json.dumps(doc))
        os.replace(tmp, path)  # whole or not at all: servers and tests read it concurrently
    except OSError:
        pass  # a read-only home: only slower


@dataclass(frozen=True)
class TalkPlayed:
    """The talk's algorithm played once on a device (the `talk` governor): the tier it capped at,
    its target, and the FPS it took for stable, when."""

    profile_id: str
    tier: str
    target_fps: int | None
    stable_fps: float | None
    stable_at_s: float | None

    def as_dict(self) -> dict[str, object]:
        return {"tier": self.tier, "target_fps": self.target_fps, "stable_fps": self.stable_fps,
                "stable_at_s": self.stable_at_s, "minutes": TALK_MINUTES}


TALK_MINUTES = 20.0


def talk_played(workload: str, profiles: list[GpuProfile], seed: int = 0) -> list[TalkPlayed]:
    """The talk's literal algorithm (`governors.talk`) in one simulated session of TALK_MINUTES
    per profile: shown beside the rule, labelled as the talk's, never served."""
    from simulator.run import RunConfig, simulate_many, summarize

    cfg = RunConfig(governor="talk", minutes=TALK_MINUTES, seed=seed, workload=workload)
    out = []
    for r in simulate_many(profiles, cfg):
        s = summarize(r, cfg)
        stable = [p for p in s["phases"] if p["name"] != "stabilize"]  # type: ignore[union-attr]
        out.append(TalkPlayed(r.device.id, str(s["chosen_tier"]),
                              None if s["stable_fps"] is None else int(s["target_fps"]),  # type: ignore[call-overload]
                              s["stable_fps"],  # type: ignore[arg-type]
                              float(stable[0]["start_s"]) if stable and s["stable_fps"] is not None else None))
    return out
