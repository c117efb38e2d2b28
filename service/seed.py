"""`fidelity settings seed`: initial settings for every known GPU, from the one tier rule.

Each profile's seed is what `simulator.tier_rule` gives it for the game (the tier and target that
hold the talk's 30 % margin once the device has heated), so the first session of a new player
starts where `fidelity predict --workload` and the fit report say it should.

A seed's reason names the game by name and content hash (`simulator.workload.workload_label`),
never by the path of the file it was read from. Seeding again replaces the seeds already stored
where the rule now says otherwise (seeds of another game, or of an older model), and never what
the policy learned, a rollout is testing or an admin pinned, unless forced.

Per-SoC seeds (`simulate_soc_seeds`, `service.soc_settings`): a GPU in a SoC where the tier rule
answers otherwise than for the GPU's profile gets a row of its own, `<gpu>@<soc>`, served to phones
whose device model names that SoC."""

from __future__ import annotations

import re
from collections.abc import Iterable
from dataclasses import dataclass, field
from datetime import UTC, datetime

from sqlalchemy.orm import Session

from contracts.workload import Workload
from service import soc_settings, store
from service.rollouts import lifecycle
from service.store import rollouts as rollout_store
from service.tables import ALL_RELEASES, SettingsChange
from simulator.tier_rule import RULE, game_tiers, soc_tiers
from simulator.workload import DEFAULT_GAME, game_workload, workload_label

SEED_SOURCE = "seed"
_KEPT = {"policy": "learned by the policy", "rollout": "promoted by a rollout",
         "override": "set by an admin"}
# the workload part of a seed reason (`_reason`): what `SeedReport.replaced` says a seed came from
_WORKLOAD_IN_REASON = re.compile(r"workload (.+? \(sha256 [0-9a-f]{12}\))")


@dataclass(frozen=True)
class Seed:
    profile_id: str
    tier: str
    target_fps: int
    reason: str
    # the rule's settled FPS on the chosen tier (None: the fallback profile, not simulated)
    settled_fps: float | None = None


def _reason(tier: str, target: int, label: str, seed: int, settled: float | None) -> str:
    basis = f"settled {settled:.1f} FPS on it" if settled is not None else \
        "the conservative default for GPUs no profile knows"
    return f"seed: {RULE}, workload {label}, seed {seed}: {tier} at {target} FPS ({basis})"


def simulate_seeds(seed: int = 0, workload: str | Workload = DEFAULT_GAME) -> list[Seed]:
    """`workload`: the game (the default game, a workload file such as a fit's, or one in hand);
    its tier names must be the service's (a fit keeps its base's). OpenGL ES 2.0-only GPUs get
    no settings: the endpoint answers "supported": false for them."""
    w = game_workload(workload) if isinstance(workload, str) else workload
    label = workload_label(w)
    answers = game_tiers(w, seed)
    # the profiles' order, the fallback last (`game_tiers` keeps it)
    return [Seed(pid, a.tier, a.target_fps, _reason(a.tier, a.target_fps, label, seed, a.settled_fps),
                 a.settled_fps) for pid, a in answers.items()]


def simulate_soc_seeds(gpu_seeds: list[Seed], seed: int = 0, workload: str | Workload = DEFAULT_GAME,
                       stored: Iterable[str] = ()) -> list[Seed]:
    """Per-SoC seeds (`service.soc_settings`): for every GPU of `gpu_seeds`, a row for each SoC it
    ships in where the tier rule's answer at that SoC (`simulator.tier_rule.soc_tiers`: the SoC's
    GPU clock and CPU single-core score) differs from the GPU's seed; none where it agrees. A SoC
    row already `stored` that the rule no longer sets apart gets its GPU's seed (kept as a row, so
    its history and evidence stay; `write_seeds` keeps it if learned or pinned)."""
    w = game_workload(workload) if isinstance(workload, str) else workload
    label = workload_label(w)
    by_gpu = {sd.profile_id: sd for sd in gpu_seeds}
    out: dict[str, Seed] = {}
    for (pid, soc), a in soc_tiers(w, seed).items():
        g = by_gpu.get(pid)
        if g is None or (a.tier, a.target_fps) == (g.tier, g.target_fps):
            continue
        basis = f"{soc}: its GPU clock and CPU"
        out[soc_settings.key(pid, soc)] = Seed(
            soc_settings.key(pid, soc), a.tier, a.target_fps,
            _reason(a.tier, a.target_fps, label, seed, a.settled_fps) + f", at the {basis}",
            a.settled_fps)
    for row_id in sorted(set(stored)):
        g = by_gpu.get(soc_settings.gpu_of(row_id))
        if row_id in out or g is None or row_id == g.profile_id:
            continue
        out[row_id] = Seed(row_id, g.tier, g.target_fps,
                           g.reason + "; the tier rule no longer sets this SoC apart from its GPU",
                           g.settled_fps)
    return list(out.values())


@dataclass(frozen=True)
class Replaced:
    profile_id: str
    from_tier: str
    from_target_fps: int
    from_workload: str | None  # the workload its reason names (None: a seed written otherwise)
    to_tier: str
    to_target_fps: int


@dataclass
class SeedReport:
    """What `write_seeds` did, GPU by GPU."""

    new: list[str] = field(default_factory=list)  # GPUs without settings before
    replaced: list[Replaced] = field(default_factory=list)  # seeds (or, forced, anything) replaced
    unchanged: list[str] = field(default_factory=list)  # already on the seed's tier and target
    kept: list[tuple[str, str]] = field(default_factory=list)  # (GPU, why): learned, pinned, testing

    @property
    def written(self) -> int:
        return len(self.new) + len(self.replaced)


def seeded_from(reason: str) -> str | None:
    """The workload a seed's reason names (`workload_label`), or None."""
    m = _WORKLOAD_IN_REASON.search(reason)
    return m.group(1) if m else None


def write_seeds(s: Session, seeds: list[Seed], force: bool = False) -> SeedReport:
    """Store seeds as every release's settings. A GPU whose settings are a seed gets the new one
    where it differs (a seed of another game, or of an older model); what the policy learned (or
    a rollout promoted), an admin's pin, and a GPU with a rollout running are kept unless `force`
    (which aborts the rollout and removes the pin)."""
    out = SeedReport()
    rows = store.all_current(s)
    testing = {r.profile_id for r in rollout_store.running(s, [sd.profile_id for sd in seeds])}
    for sd in seeds:
        cur = rows.get(sd.profile_id)
        if cur is None:
            store.change(s, sd.profile_id, sd.tier, sd.target_fps, SEED_SOURCE, sd.reason)
            out.new.append(sd.profile_id)
            continue
        why = ("pinned by an admin" if cur.override else
               "a rollout is running" if sd.profile_id in testing else
               None if cur.source == SEED_SOURCE else _KEPT.get(cur.source, f"set by {cur.source}"))
        if why is not None and not force:
            out.kept.append((sd.profile_id, why))
            continue
        if not cur.override and (cur.tier, cur.target_fps) == (sd.tier, sd.target_fps):
            out.unchanged.append(sd.profile_id)
            continue
        made = _seed_change(s, cur)
        if sd.profile_id in testing:
            lifecycle.abort_pair(s, sd.profile_id, ALL_RELEASES, "forced: settings seed --force")
        if cur.override:
            store.set_override(s, sd.profile_id, None, None, "override removed by settings seed --force")
        store.change(s, sd.profile_id, sd.tier, sd.target_fps, SEED_SOURCE, sd.reason)
        out.replaced.append(Replaced(sd.profile_id, cur.tier, cur.target_fps,
                                     seeded_from(made.reason) if made is not None else None,
                                     sd.tier, sd.target_fps))
    return out


def _seed_change(s: Session, cur: store.Current) -> SettingsChange | None:
    """The change that made the settings in force (its reason names the seed's workload)."""
    found = store.changes_of(s, [], datetime.now(UTC), [(cur.profile_id, cur.version)])
    return found[-1] if found else None
