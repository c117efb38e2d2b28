"""What a report's GPU string lets ingest believe: whose evidence the report is, and how fast that
GPU can plausibly run (`ReportGpu`, per GPU string and device model).

- A Mali string with a core count no profile has is matched by scaling a sibling's profile by cores
  (`device_profiles.matching.scale_by_cores`). The string is the client's word: a core count past
  the largest configuration of the model that ships (`shipping.toml`: "Mali-G76 MC99") names no
  phone, and is refused. One that ships is served the settings of the profile it was derived from
  (never a stronger one's), but its reports are stored under the derived GPU's own id: they are
  evidence of that GPU, not of the profiled one whose settings it plays (a stronger GPU's
  sessions would otherwise step the weaker one's settings up).
- Speed: the cost model's frame rate of the matched GPU at each tier (its GPU time at full clock
  or its CPU time, whichever bounds the frame, at the reference device's resolution), times
  `MODEL_SLACK`. It bounds every profiled GPU's uncapped probe (`probe_fps`, measured at the tier
  served), and a scaled GPU's average frame rate too (its profile is a derivation: nothing
  measured it). The slack is wide because the model is of the workload the service is configured
  with, at native resolution, and a game may render at a lower scale: it refuses claims no phone
  with this GPU makes, not the model's error. GPUs matched by family or not at all get no model
  bound (only the display's).
"""

from __future__ import annotations

import re
from dataclasses import dataclass

import numpy as np

from contracts.workload import Workload
from device_profiles import Match, get_profile
from device_profiles.model import GpuProfile
from device_profiles.shipping import shipping
from simulator.cost_model import cpu_frame_ms, tier_table_ms
from simulator.run import params

MODEL_SLACK = 4.0  # a report may run this far past the cost model's frame rate of its GPU, no further
_SCALED_ID = re.compile(r"^mali-(?P<model>[gt]\d{2,3})-mc(?P<cores>\d+)-scaled$")


@dataclass(frozen=True)
class ReportGpu:
    settings_id: str  # whose settings it is served (and its settings_version is checked against)
    kind: str  # how the string matched (device_profiles' MatchKind)
    evidence_id: str  # whose evidence its sessions are (the derived GPU's own id for a scaled match)
    profile_id: str | None = None  # the GPU the bounds are of (None: no model bound)
    fps: tuple[float, ...] | None = None  # the model's frame rate per tier (None: no model bound)
    refusal: str | None = None  # a GPU string no phone has: why

    def fps_bound(self, tier_index: int) -> float | None:
        return None if self.fps is None else MODEL_SLACK * self.fps[tier_index]


def model_fps(profile: GpuProfile, workload: Workload) -> tuple[float, ...]:
    """The cost model's frame rate of `profile` at each of the workload's tiers."""
    gpu = tier_table_ms(profile, workload, params())[:, -1]
    cpu = np.array([cpu_frame_ms(profile, t, workload.cpu_scale) for t in workload.tiers])
    return tuple(float(1000.0 / max(a, b)) for a, b in zip(gpu, cpu, strict=True))


def beyond_shipping(m: Match) -> str | None:
    """Why a scaled match names no phone (its core count past the model's largest that ships), or
    None."""
    got = _SCALED_ID.match(m.profile_id or "")
    if m.kind != "scaled" or got is None:
        return None
    row = shipping().mali_model(got["model"])
    if row is None or not row.configurations:
        return None  # no data on what ships: the derivation stands
    top = row.configurations[-1]
    cores = int(got["cores"])
    if cores <= top.cores:
        return None
    return (f"GPU {m.input!r}: no Mali-{got['model'].upper()} ships with {cores} cores (the largest is "
            f"MC{top.cores}, {top.source}: {top.named}); a scaled profile of it would be invented")


def report_gpu(m: Match | None, profile_id: str, settings_id: str, kind: str, workload: Workload | None
               ) -> ReportGpu:
    """`m`: the match of a GPU string (None: the report named a profile id)."""
    if m is None:
        prof = get_profile(profile_id)
    elif m.kind in ("exact", "rule", "scaled") and m.profile is not None:
        prof = m.profile
    else:
        return ReportGpu(settings_id, kind, settings_id)
    if why := (beyond_shipping(m) if m is not None else None):
        return ReportGpu(settings_id, kind, settings_id, refusal=why)
    fps = model_fps(prof, workload) if workload is not None and prof.supported else None
    evidence = prof.id if kind == "scaled" else settings_id
    return ReportGpu(settings_id, kind, evidence, prof.id, fps)
