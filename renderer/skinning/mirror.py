"""The CPU mirror of skinning.glsl: the same texture reads and the same blend in numpy.

It is the oracle the GPU read-back is compared with (same method, float precision) and what the
accuracy measurement skins with, so the errors it reports are the errors the shader makes.
"""

from __future__ import annotations

import numpy as np

from renderer.skinning import reference
from renderer.skinning.bake import Bake
from renderer.skinning.gltf import SkinnedMesh

PoseMatrices = np.ndarray  # (N, J, 3, 4)
PoseDQ = tuple[np.ndarray, np.ndarray, np.ndarray | None]  # real, dual (N, J, 4), stretch (N, J, 3)


def poses(b: Bake, u: np.ndarray, u1: np.ndarray | None = None, weight: np.ndarray | None = None,
          filtered: bool = False, filter_bits: int | None = None) -> PoseMatrices | PoseDQ:
    """Per-instance joint poses at U (and, blended, at U1 with `weight`), as the shader reads them."""
    u = np.atleast_1d(np.asarray(u, float))
    if b.method == "matrix":
        m = b.sample_matrices(u, filtered, filter_bits)
        if u1 is not None:
            w = np.asarray(weight, np.float32).astype(float)[:, None, None, None]
            m = m + w * (b.sample_matrices(np.atleast_1d(u1), filtered, filter_bits) - m)
        return m
    real, dual, stretch = b.sample_dq(u, filter_bits)
    if u1 is not None:
        w = np.asarray(weight, np.float32).astype(float)[:, None, None]
        r1, d1, s1 = b.sample_dq(np.atleast_1d(u1), filter_bits)
        sign = np.where(np.sum(real * r1, axis=-1, keepdims=True) < 0.0, -1.0, 1.0)
        real, dual = real + w * (sign * r1 - real), dual + w * (sign * d1 - dual)
        if stretch is not None and s1 is not None:
            stretch = stretch + w * (s1 - stretch)
    return real, dual, stretch


def skin(mesh: SkinnedMesh, b: Bake, u: np.ndarray, u1: np.ndarray | None = None,
         weight: np.ndarray | None = None, filtered: bool = False,
         filter_bits: int | None = None) -> tuple[np.ndarray, np.ndarray]:
    """Skinned model-space positions and normals (N, V, 3) of N instances, as skinning.glsl makes them."""
    pose = poses(b, u, u1, weight, filtered, filter_bits)
    out_p, out_n = [], []
    for i in range(np.atleast_1d(u).size):
        if b.method == "matrix":
            assert isinstance(pose, np.ndarray)
            p, n = reference.skin_lbs(mesh, pose[i])
        else:
            real, dual, stretch = pose
            p, n = reference.skin_dq(mesh, real[i], dual[i], None if stretch is None else stretch[i])
        out_p.append(p)
        out_n.append(n)
    return np.stack(out_p), np.stack(out_n)
