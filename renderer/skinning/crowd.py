"""The arena's entry point: from a tier's `skinning` and `anim_sample_rate` knobs to the unit model, its
bake and the draw passes of the crowd (lit and shadow), plus the per-frame U of every unit.

"rigid" means no skinning (the arena keeps its rigid unit); "dq" and "matrix" draw instanced from
animation textures; "cpu" skins in numpy each frame and uploads (the baseline).
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass

import moderngl
import numpy as np

from renderer.skinning import bake as bakes
from renderer.skinning import models
from renderer.skinning.cpu_skinning import CpuSkinnedCrowd
from renderer.skinning.gltf import SkinnedModel
from renderer.skinning.gpu import BakeTextures, SkinnedCrowd, Variant, variant_for

SKINNING_MODES = ("rigid", "dq", "matrix", "cpu")


@dataclass(frozen=True)
class CrowdSetup:
    model: SkinnedModel
    bake: bakes.Bake
    mode: str  # dq | matrix | cpu

    def variant(self, blend: bool = False) -> Variant | None:
        return None if self.mode == "cpu" else variant_for(self.bake, blend=blend)

    def instances(self, inst: np.ndarray, t: float, phases: np.ndarray, clip: str | None = None) -> np.ndarray:
        """The arena's (x, z, yaw, _) per unit with w replaced by U = the clip's start + its time at t."""
        out = np.array(inst, np.float32, copy=True).reshape(-1, 4)
        out[:, 3] = self.bake.clip(clip).u(t + np.asarray(phases, float))
        return out

    def make_pass(self, ctx: moderngl.Context, units: int, fragment: str = "depth.frag.glsl",
                  defines: Mapping[str, int | float] | None = None, textures: BakeTextures | None = None,
                  tints: np.ndarray | None = None, blend: bool = False, texture_unit: int = 0,
                  share_with: SkinnedCrowd | CpuSkinnedCrowd | None = None) -> SkinnedCrowd | CpuSkinnedCrowd:
        """One draw pass of the crowd: the shadow map by default, the lit pass with "lit.frag.glsl".

        Make the first pass, then the others with `share_with=` it: they draw from its buffers, so the
        frame's `update` is called (and its bytes counted) on the first pass only.
        """
        if self.mode == "cpu":
            assert share_with is None or isinstance(share_with, CpuSkinnedCrowd)
            return CpuSkinnedCrowd(ctx, self.model.mesh, self.bake, units, fragment, defines, tints, share_with)
        assert share_with is None or isinstance(share_with, SkinnedCrowd)
        return SkinnedCrowd(ctx, self.model.mesh, self.bake, units, self.variant(blend), fragment, defines,
                            textures, tints, texture_unit, share_with)


def setup(skinning: str, rate: int, model: SkinnedModel | None = None, half: bool = True) -> CrowdSetup | None:
    """The tier's knobs -> what to bake and draw; None for "rigid". The CPU path skins from the matrix bake."""
    if skinning not in SKINNING_MODES:
        raise ValueError(f"skinning {skinning!r}: expected one of {', '.join(SKINNING_MODES)}")
    if skinning == "rigid":
        return None
    m = model or models.arena_unit()
    return CrowdSetup(model=m, bake=bakes.bake(m, "dq" if skinning == "dq" else "matrix", rate, half),
                      mode=skinning)
