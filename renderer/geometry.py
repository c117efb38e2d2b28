"""Procedural meshes for the arena: interleaved float32 vertices (position, normal, uv) and indices."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

VERTEX_FORMAT = "3f 3f 2f"
VERTEX_ATTRS = ("aPosition", "aNormal", "aUV")


@dataclass(frozen=True)
class Mesh:
    vertices: np.ndarray  # (n, 8) float32
    indices: np.ndarray  # (m,) uint32

    @property
    def vertex_count(self) -> int:
        return int(self.vertices.shape[0])

    @property
    def index_count(self) -> int:
        return int(self.indices.shape[0])


def merge(meshes: list[Mesh]) -> Mesh:
    """One vertex/index buffer for many meshes: static props are one draw call."""
    verts, idx, base = [], [], 0
    for m in meshes:
        verts.append(m.vertices)
        idx.append(m.indices + base)
        base += m.vertex_count
    return Mesh(np.concatenate(verts).astype(np.float32), np.concatenate(idx).astype(np.uint32))


def plane(size_x: float, size_z: float, uv_repeat: float, cells: int = 8) -> Mesh:
    """A floor at y = 0, split in cells so the vertex stage interpolates over short spans."""
    xs = np.linspace(-size_x / 2, size_x / 2, cells + 1)
    zs = np.linspace(-size_z / 2, size_z / 2, cells + 1)
    gx, gz = np.meshgrid(xs, zs)
    n = gx.size
    v = np.zeros((n, 8), np.float32)
    v[:, 0], v[:, 2] = gx.ravel(), gz.ravel()
    v[:, 4] = 1.0
    v[:, 6] = (gx.ravel() / size_x + 0.5) * uv_repeat
    v[:, 7] = (gz.ravel() / size_z + 0.5) * uv_repeat
    i = np.arange(n).reshape(cells + 1, cells + 1)
    a, b, c, d = i[:-1, :-1], i[:-1, 1:], i[1:, :-1], i[1:, 1:]
    # counter-clockwise seen from +y
    tris = np.stack([a, c, b, b, c, d], axis=-1).reshape(-1)
    return Mesh(v, tris.astype(np.uint32))


BOX_FACES = (  # normal, u axis, v axis
    ((1, 0, 0), (0, 0, -1), (0, 1, 0)),
    ((-1, 0, 0), (0, 0, 1), (0, 1, 0)),
    ((0, 1, 0), (1, 0, 0), (0, 0, -1)),
    ((0, -1, 0), (1, 0, 0), (0, 0, 1)),
    ((0, 0, 1), (1, 0, 0), (0, 1, 0)),
    ((0, 0, -1), (-1, 0, 0), (0, 1, 0)),
)


def box(size: tuple[float, float, float], center: tuple[float, float, float] = (0, 0, 0)) -> Mesh:
    half = np.asarray(size, float) / 2
    verts, idx = [], []
    for k, (n, u, w) in enumerate(BOX_FACES):
        n, u, w = (np.asarray(a, float) for a in (n, u, w))
        for su, sw, tu, tw in ((-1, -1, 0, 0), (1, -1, 1, 0), (1, 1, 1, 1), (-1, 1, 0, 1)):
            p = (n + su * u + sw * w) * half + np.asarray(center, float)
            verts.append([*p, *n, tu, tw])
        b = 4 * k
        idx += [b, b + 1, b + 2, b, b + 2, b + 3]
    return Mesh(np.asarray(verts, np.float32), np.asarray(idx, np.uint32))


def uv_sphere(radius: float, rings: int, segments: int, center: tuple[float, float, float] = (0, 0, 0)) -> Mesh:
    th = np.linspace(0, np.pi, rings + 1)
    ph = np.linspace(0, 2 * np.pi, segments + 1)
    t, p = np.meshgrid(th, ph, indexing="ij")
    n = np.stack([np.sin(t) * np.cos(p), np.cos(t), -np.sin(t) * np.sin(p)], axis=-1).reshape(-1, 3)
    v = np.zeros((n.shape[0], 8), np.float32)
    v[:, :3] = n * radius + np.asarray(center)
    v[:, 3:6] = n
    v[:, 6] = (p / (2 * np.pi)).ravel()
    v[:, 7] = (t / np.pi).ravel()
    i = np.arange(n.shape[0]).reshape(rings + 1, segments + 1)
    a, b, c, d = i[:-1, :-1], i[:-1, 1:], i[1:, :-1], i[1:, 1:]
    tris = np.stack([a, c, b, b, c, d], axis=-1).reshape(-1)
    return Mesh(v, tris.astype(np.uint32))


def cylinder(radius: float, height: float, segments: int,
             center: tuple[float, float, float] = (0, 0, 0)) -> Mesh:
    """Open-ended side wall plus a top cap (the bottom stands on the floor)."""
    a = np.linspace(0, 2 * np.pi, segments + 1)
    ring = np.stack([np.cos(a), np.zeros_like(a), -np.sin(a)], axis=-1)
    c = np.asarray(center, float)
    side = np.zeros((2 * (segments + 1), 8), np.float32)
    for k, y in enumerate((-height / 2, height / 2)):
        s = slice(k * (segments + 1), (k + 1) * (segments + 1))
        side[s, :3] = ring * radius + c + [0, y, 0]
        side[s, 3:6] = ring
        side[s, 6] = a / (2 * np.pi)
        side[s, 7] = k
    i0 = np.arange(segments)
    i1 = i0 + segments + 1
    tris = np.stack([i0, i0 + 1, i1, i1, i0 + 1, i1 + 1], axis=-1).reshape(-1)
    cap = np.zeros((segments + 2, 8), np.float32)
    top = c + np.array([0.0, height / 2, 0.0])
    cap[0, :3] = top
    cap[1:, :3] = ring * radius + top
    cap[:, 4] = 1.0
    cap[:, 6:8] = 0.5
    cap[1:, 6] += ring[:, 0] * 0.5
    cap[1:, 7] += ring[:, 2] * 0.5
    base = side.shape[0]
    j = np.arange(segments)
    cap_tris = np.stack([np.full(segments, base), base + 1 + j, base + 2 + j], axis=-1).reshape(-1)
    return Mesh(np.concatenate([side, cap]), np.concatenate([tris, cap_tris]).astype(np.uint32))


def rigid_unit(scale: float = 1.0) -> Mesh:
    """A low-poly stand-in unit (body, head, shoulder pads) until skinned characters drop in."""
    s = scale
    return merge([
        cylinder(0.35 * s, 1.1 * s, 16, (0, 0.55 * s, 0)),
        uv_sphere(0.28 * s, 8, 12, (0, 1.38 * s, 0)),
        box((0.95 * s, 0.18 * s, 0.3 * s), (0, 1.05 * s, 0)),
        box((0.12 * s, 0.12 * s, 0.7 * s), (0.3 * s, 0.7 * s, 0.35 * s)),
    ])
