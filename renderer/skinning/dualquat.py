"""Quaternion and dual-quaternion math (Kavan et al. 2007), vectorised over leading axes.

Quaternions are (x, y, z, w) like glTF. A unit dual quaternion is (real, dual) with real the rotation
and dual = 0.5 * (t, 0) * real for the translation t. Skinning matrices that carry scale are split
by polar decomposition into a rigid part (the dual quaternion) and a symmetric stretch applied first.
"""

from __future__ import annotations

import numpy as np


def quat_mul(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    ax, ay, az, aw = np.moveaxis(np.asarray(a, float), -1, 0)
    bx, by, bz, bw = np.moveaxis(np.asarray(b, float), -1, 0)
    return np.stack([aw * bx + ax * bw + ay * bz - az * by,
                     aw * by - ax * bz + ay * bw + az * bx,
                     aw * bz + ax * by - ay * bx + az * bw,
                     aw * bw - ax * bx - ay * by - az * bz], axis=-1)


def quat_conj(q: np.ndarray) -> np.ndarray:
    return np.asarray(q, float) * np.array([-1.0, -1.0, -1.0, 1.0])


def quat_to_matrix(q: np.ndarray) -> np.ndarray:
    """(..., 4) unit quaternions -> (..., 3, 3) rotation matrices."""
    x, y, z, w = np.moveaxis(np.asarray(q, float), -1, 0)
    return np.stack([
        np.stack([1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)], -1),
        np.stack([2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)], -1),
        np.stack([2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)], -1),
    ], axis=-2)


def matrix_to_quat(r: np.ndarray) -> np.ndarray:
    """(..., 3, 3) rotations -> (..., 4) unit quaternions (Shepperd: divide by the largest diagonal term)."""
    r = np.asarray(r, float)
    m00, m11, m22 = r[..., 0, 0], r[..., 1, 1], r[..., 2, 2]
    cands = np.stack([
        np.stack([1 + m00 - m11 - m22, r[..., 0, 1] + r[..., 1, 0], r[..., 0, 2] + r[..., 2, 0],
                  r[..., 2, 1] - r[..., 1, 2]], -1),
        np.stack([r[..., 0, 1] + r[..., 1, 0], 1 - m00 + m11 - m22, r[..., 1, 2] + r[..., 2, 1],
                  r[..., 0, 2] - r[..., 2, 0]], -1),
        np.stack([r[..., 0, 2] + r[..., 2, 0], r[..., 1, 2] + r[..., 2, 1], 1 - m00 - m11 + m22,
                  r[..., 1, 0] - r[..., 0, 1]], -1),
        np.stack([r[..., 2, 1] - r[..., 1, 2], r[..., 0, 2] - r[..., 2, 0], r[..., 1, 0] - r[..., 0, 1],
                  1 + m00 + m11 + m22], -1),
    ], axis=-2)
    pick = np.argmax(np.stack([m00, m11, m22, m00 + m11 + m22], -1), axis=-1)
    q = np.take_along_axis(cands, pick[..., None, None], axis=-2)[..., 0, :]
    return q / np.linalg.norm(q, axis=-1, keepdims=True)


def slerp(a: np.ndarray, b: np.ndarray, t: np.ndarray) -> np.ndarray:
    """Shortest-path spherical interpolation (glTF's rotation LINEAR); t broadcasts over the leading axes."""
    a, b = np.asarray(a, float), np.asarray(b, float)
    t = np.asarray(t, float)[..., None]
    d = np.sum(a * b, axis=-1, keepdims=True)
    b = np.where(d < 0, -b, b)
    d = np.abs(d)
    theta = np.arccos(np.clip(d, -1.0, 1.0))
    sin = np.sin(theta)
    near = sin < 1e-6  # nearly equal: the lerp is exact to float precision and avoids 0/0
    safe = np.where(near, 1.0, sin)
    wa = np.where(near, 1.0 - t, np.sin((1.0 - t) * theta) / safe)
    wb = np.where(near, t, np.sin(t * theta) / safe)
    q = wa * a + wb * b
    return q / np.linalg.norm(q, axis=-1, keepdims=True)


def polar(a: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(..., 3, 3) A = R @ P with R a rotation and P symmetric (the stretch in the bind space)."""
    u, s, vt = np.linalg.svd(np.asarray(a, float))
    d = np.sign(np.linalg.det(u @ vt))
    # a mirrored joint (det < 0) keeps a proper rotation; the reflection goes into P
    fix = np.ones_like(s)
    fix[..., 2] = d
    r = u @ (fix[..., :, None] * vt)
    p = np.swapaxes(r, -1, -2) @ a
    return r, 0.5 * (p + np.swapaxes(p, -1, -2))


def from_rigid(rot: np.ndarray, t: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Rotation matrices (..., 3, 3) and translations (..., 3) -> (real, dual), each (..., 4)."""
    real = matrix_to_quat(rot)
    tq = np.concatenate([np.asarray(t, float), np.zeros((*np.shape(t)[:-1], 1))], axis=-1)
    return real, 0.5 * quat_mul(tq, real)


def from_matrices(m: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Skinning matrices (..., 3|4, 4) -> (real, dual, stretch (..., 3, 3)) with M = DQ o stretch."""
    m = np.asarray(m, float)
    rot, stretch = polar(m[..., :3, :3])
    real, dual = from_rigid(rot, m[..., :3, 3])
    return real, dual, stretch


def to_rigid(real: np.ndarray, dual: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(real, dual), not necessarily unit -> (rotation (..., 3, 3), translation (..., 3))."""
    n = np.linalg.norm(real, axis=-1, keepdims=True)
    r, d = real / n, dual / n
    t = 2.0 * quat_mul(d, quat_conj(r))[..., :3]
    return quat_to_matrix(r), t


def align_hemisphere(real: np.ndarray, dual: np.ndarray, axis: int = 0) -> tuple[np.ndarray, np.ndarray]:
    """Negate samples along `axis` so that each is in the hemisphere of the previous (filterable in time).

    q and -q are the same rotation, but a bilinear filter between q and -q passes through zero: keeping
    the sign continuous along time is what makes hardware filtering of baked DQs valid.
    """
    r = np.moveaxis(np.array(real, float), axis, 0)
    d = np.moveaxis(np.array(dual, float), axis, 0)
    for i in range(1, r.shape[0]):
        flip = np.sum(r[i] * r[i - 1], axis=-1) < 0.0
        r[i][flip] *= -1.0
        d[i][flip] *= -1.0
    return np.moveaxis(r, 0, axis), np.moveaxis(d, 0, axis)


def blend(weights: np.ndarray, real: np.ndarray, dual: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Dual-quaternion linear blend per vertex: (V, K) weights, (V, K, 4) parts -> unit (V, 4) each.

    Influences whose real part points away from the first influence's are negated (antipodality) so
    that the blend takes the short way round.
    """
    sign = np.where(np.sum(real * real[:, :1], axis=-1) < 0.0, -1.0, 1.0) * weights
    b0 = np.einsum("vk,vkc->vc", sign, real)
    be = np.einsum("vk,vkc->vc", sign, dual)
    n = np.linalg.norm(b0, axis=-1, keepdims=True)
    return b0 / n, be / n


def transform_points(real: np.ndarray, dual: np.ndarray, p: np.ndarray) -> np.ndarray:
    """Unit (real, dual) applied to points: p + 2 r x (r x p + w p) + 2 (w d - dw r + r x d)."""
    rv, rw = real[..., :3], real[..., 3:4]
    dv, dw = dual[..., :3], dual[..., 3:4]
    rotated = p + 2.0 * np.cross(rv, np.cross(rv, p) + rw * p)
    return rotated + 2.0 * (rw * dv - dw * rv + np.cross(rv, dv))


def rotate_vectors(real: np.ndarray, v: np.ndarray) -> np.ndarray:
    rv, rw = real[..., :3], real[..., 3:4]
    return v + 2.0 * np.cross(rv, np.cross(rv, v) + rw * v)
