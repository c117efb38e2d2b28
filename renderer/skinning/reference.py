"""The exact reference: joint matrices at any time straight from the glTF curves, and exact CPU
linear-blend (LBS) and dual-quaternion (DQS) skinning from them.

Everything is float64 and vectorised over times. Clip time `tau` runs from 0 to the clip's duration
(glTF time `clip.start + tau`); before the first and after the last key a curve holds its end value.
Joint matrices are glTF's: global joint transform times inverse bind matrix, so skinned vertices are in
the scene's space (the skinned mesh node's own transform is ignored, as the spec requires).
"""

from __future__ import annotations

import numpy as np

from renderer.skinning import dualquat
from renderer.skinning.gltf import Channel, Clip, GltfError, SkinnedMesh, SkinnedModel


def sample_channel(ch: Channel, t: np.ndarray) -> np.ndarray:
    """Values of one channel at glTF times t (T,) -> (T, c). Rotations come back unit length."""
    t = np.atleast_1d(np.asarray(t, float))
    k = ch.times.size
    cubic = ch.interpolation == "CUBICSPLINE"
    keys = ch.values[:, 1] if cubic else ch.values
    if k == 1:
        return np.repeat(keys[:1], t.size, axis=0)
    i = np.clip(np.searchsorted(ch.times, t, side="right") - 1, 0, k - 2)
    t0, t1 = ch.times[i], ch.times[i + 1]
    dt = t1 - t0
    s = np.clip((t - t0) / dt, 0.0, 1.0)
    if ch.interpolation == "STEP":
        out = np.where((t >= t1)[:, None], keys[i + 1], keys[i])
    elif cubic:
        # glTF Appendix C Hermite: p = (2s^3-3s^2+1) v0 + (s^3-2s^2+s) dt b0 + (-2s^3+3s^2) v1 + (s^3-s^2) dt a1
        s2, s3 = s * s, s * s * s
        v0, b0 = ch.values[i, 1], ch.values[i, 2]
        v1, a1 = ch.values[i + 1, 1], ch.values[i + 1, 0]
        out = ((2 * s3 - 3 * s2 + 1)[:, None] * v0 + ((s3 - 2 * s2 + s) * dt)[:, None] * b0
               + (-2 * s3 + 3 * s2)[:, None] * v1 + ((s3 - s2) * dt)[:, None] * a1)
    elif ch.path == "rotation":
        out = dualquat.slerp(keys[i], keys[i + 1], s)
    else:
        out = keys[i] + s[:, None] * (keys[i + 1] - keys[i])
    if ch.path == "rotation":
        out = out / np.linalg.norm(out, axis=1, keepdims=True)
    return out


def trs_matrices(t: np.ndarray, r: np.ndarray, s: np.ndarray) -> np.ndarray:
    """(..., 3), (..., 4), (..., 3) -> (..., 4, 4) = T * R * S."""
    m = np.zeros((*np.shape(t)[:-1], 4, 4))
    m[..., :3, :3] = dualquat.quat_to_matrix(r) * np.asarray(s)[..., None, :]
    m[..., :3, 3] = t
    m[..., 3, 3] = 1.0
    return m


def global_matrices(model: SkinnedModel, clip: Clip | None, tau: np.ndarray) -> np.ndarray:
    """Every node's scene-space transform at clip times tau (T,) -> (T, nodes, 4, 4)."""
    tau = np.atleast_1d(np.asarray(tau, float))
    n, nt = len(model.nodes), tau.size
    trs = {
        "translation": np.stack([nd.translation for nd in model.nodes]),
        "rotation": np.stack([nd.rotation for nd in model.nodes]),
        "scale": np.stack([nd.scale for nd in model.nodes]),
    }
    cur = {k: np.repeat(v[None], nt, axis=0) for k, v in trs.items()}
    animated = np.zeros(n, bool)
    if clip is not None:
        for ch in clip.channels:
            cur[ch.path][:, ch.node] = sample_channel(ch, clip.start + tau)
            animated[ch.node] = True
    local = trs_matrices(cur["translation"], cur["rotation"], cur["scale"])
    for i, nd in enumerate(model.nodes):
        if nd.matrix is not None:
            if animated[i]:
                raise GltfError(f"{model.name}: node {i} ({nd.name}) is a matrix node but animated")
            local[:, i] = nd.matrix
    glob = np.empty_like(local)
    for i in model.order:
        p = model.nodes[i].parent
        glob[:, i] = local[:, i] if p < 0 else glob[:, p] @ local[:, i]
    return glob


def joint_matrices(model: SkinnedModel, clip: Clip | None, tau: np.ndarray | float) -> np.ndarray:
    """Skinning matrices (T, J, 4, 4) at clip times tau: global joint transform @ inverse bind matrix."""
    glob = global_matrices(model, clip, np.atleast_1d(np.asarray(tau, float)))
    return glob[:, list(model.joints)] @ model.inverse_bind[None]


def skin_lbs(mesh: SkinnedMesh, mats: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Linear blend skinning with per-joint matrices (J, 3|4, 4) -> positions, unit normals (V, 3).

    Normals go through the blended matrix's 3x3 and are renormalised (what every LBS vertex shader does;
    exact for rigid and uniformly scaled joints).
    """
    m = np.einsum("vk,vkrc->vrc", mesh.weights.astype(float), mats[:, :3, :][mesh.joints])
    p = np.einsum("vrc,vc->vr", m[:, :, :3], mesh.positions.astype(float)) + m[:, :, 3]
    n = np.einsum("vrc,vc->vr", m[:, :, :3], mesh.normals.astype(float))
    return p, _unit(n)


def skin_dq(mesh: SkinnedMesh, real: np.ndarray, dual: np.ndarray,
            stretch: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
    """Dual-quaternion skinning with per-joint (J, 4) real/dual parts -> positions, unit normals (V, 3).

    `stretch` (J, 3, 3) symmetric or (J, 3) diagonal is blended linearly and applied before the blended
    DQ (Kavan et al.'s treatment of scale); normals take the blended stretch's inverse.
    """
    w = mesh.weights.astype(float)
    p, n = mesh.positions.astype(float), mesh.normals.astype(float)
    if stretch is not None:
        s = np.einsum("vk,vk...->v...", w, stretch[mesh.joints])
        if s.ndim == 2:
            p, n = p * s, n / s
        else:
            p = np.einsum("vrc,vc->vr", s, p)
            n = np.linalg.solve(s, n[:, :, None])[:, :, 0]  # S symmetric: inverse-transpose = inverse
    b0, be = dualquat.blend(w, real[mesh.joints], dual[mesh.joints])
    return dualquat.transform_points(b0, be, p), _unit(dualquat.rotate_vectors(b0, n))


def exact_dq(mats: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray | None]:
    """Per-joint exact DQ parts and stretch (None when every joint is rigid to 1e-6) from matrices."""
    real, dual, stretch = dualquat.from_matrices(mats)
    rigid = np.abs(stretch - np.eye(3)).max() < 1e-6
    return real, dual, None if rigid else stretch


def skin(mesh: SkinnedMesh, mats: np.ndarray, method: str) -> tuple[np.ndarray, np.ndarray]:
    """Exact skinning of one pose with method "matrix" (LBS) or "dq"."""
    if method == "matrix":
        return skin_lbs(mesh, mats)
    real, dual, stretch = exact_dq(mats)
    return skin_dq(mesh, real, dual, stretch)


def _unit(v: np.ndarray) -> np.ndarray:
    n = np.linalg.norm(v, axis=-1, keepdims=True)
    return v / np.where(n > 0, n, 1.0)
