"""Which arm of a rollout an install plays: a stable hash of (rollout id, GPU, install id).

The hash maps each install to a point u in [0, 1), fixed for the rollout: the install is in the
canary while u < the canary share, so it keeps its arm at every game start, and raising the share
(10 -> 50 %) only adds installs to the canary, never moves one back. The rollout id is part of the
key, so every rollout draws a fresh canary (no install is everyone's guinea pig). An install
without an id is control: the candidate goes only to installs the evidence can follow.

The hash is keyed with the rollout's own secret (`rollouts.arm_key`, random at its start, never
served): the arm of an install is not computable offline, so an attacker who invents install ids
cannot pick which of them land in the canary and which in control, and cannot aim fabricated
evidence at one arm (a rollout migrated from before the key has none and keeps its unkeyed arms:
an arm never moves under a running rollout). The same point orders each arm's evidence sample
(`service.store.rollouts`: the installs with the lowest points are kept), so flooding a rollout at
its start buys no place in the sample either.

The control arm's *evidence* is the installs with u >= 1 - `control_evidence_share`, which stay
control at every stage short of 100 %: the comparison never mixes sessions an install played in
both arms, and a large fleet's control rows stay a bounded sample.
"""

from __future__ import annotations

import hashlib
import hmac
from typing import Literal

Arm = Literal["control", "canary"]
_SCALE = float(1 << 64)


def position(install_id: str, gpu: str, rollout_id: int | str, key: str | None = None) -> float:
    """The install's fixed point in [0, 1) for this rollout: HMAC-SHA256 under the rollout's key
    (plain SHA-256 for a rollout without one), first 8 bytes."""
    msg = f"{rollout_id}\x1f{gpu}\x1f{install_id}".encode()
    digest = (hmac.new(key.encode(), msg, hashlib.sha256).digest() if key
              else hashlib.sha256(msg).digest())
    return int.from_bytes(digest[:8], "big") / _SCALE


def arm(install_id: str | None, gpu: str, rollout_id: int | str, canary_share: float,
        key: str | None = None) -> Arm:
    if not install_id or canary_share <= 0.0:
        return "control"
    if canary_share >= 1.0:
        return "canary"
    return "canary" if position(install_id, gpu, rollout_id, key) < canary_share else "control"


def evidence_arm(install_id: str, gpu: str, rollout_id: int | str, canary_share: float,
                 control_evidence_share: float, key: str | None = None) -> Arm | None:
    """The arm whose evidence a session of this install counts for; None: it counts for neither
    (a control install outside the control sample)."""
    return evidence_arm_at(position(install_id, gpu, rollout_id, key), canary_share, control_evidence_share)


def evidence_arm_at(u: float, canary_share: float, control_evidence_share: float) -> Arm | None:
    """`evidence_arm` of an install whose point is `u`."""
    if u < canary_share:
        return "canary"
    if u >= 1.0 - control_evidence_share:
        return "control"
    return None

