"""The CPU baseline the talk replaced: numpy skinning of every unit every frame, then a vertex upload.

Each frame samples every unit's joint palette from the matrix-palette bake (as the GPU path does),
blends 4 influences per vertex, places the unit (yaw, x, z) and writes the whole crowd's positions and
normals (24 bytes per vertex per unit) into one vertex buffer drawn in one call.
"""

from __future__ import annotations

from collections.abc import Mapping

import moderngl
import numpy as np

from renderer.skinning.bake import Bake
from renderer.skinning.gltf import SkinnedMesh
from renderer.skinning.gpu import attributes, content, draw_program

BYTES_PER_VERTEX = 24


def skin_units(mesh: SkinnedMesh, b: Bake, instances: np.ndarray) -> np.ndarray:
    """World-space (N * V, 6) float32 positions and normals of N units at (x, z, yaw, U) (N, 4)."""
    inst = np.asarray(instances, np.float32)
    n, v = inst.shape[0], mesh.vertex_count
    pal = b.sample_matrices(inst[:, 3]).astype(np.float32)  # (N, J, 3, 4)
    m = np.zeros((n, v, 3, 4), np.float32)
    for k in range(4):  # one influence at a time keeps the temporaries at (N, V, 3, 4)
        m += mesh.weights[None, :, k, None, None] * pal[:, mesh.joints[:, k]]
    p = np.einsum("nvrc,vc->nvr", m[..., :3], mesh.positions) + m[..., 3]
    nrm = np.einsum("nvrc,vc->nvr", m[..., :3], mesh.normals)
    nrm /= np.linalg.norm(nrm, axis=-1, keepdims=True)
    c, s = np.cos(inst[:, 2])[:, None], np.sin(inst[:, 2])[:, None]  # instancing.glsl's placeUnit
    out = np.empty((n, v, 6), np.float32)
    out[..., 0] = c * p[..., 0] + s * p[..., 2] + inst[:, 0, None]
    out[..., 1] = p[..., 1]
    out[..., 2] = c * p[..., 2] - s * p[..., 0] + inst[:, 1, None]
    out[..., 3] = c * nrm[..., 0] + s * nrm[..., 2]
    out[..., 4] = nrm[..., 1]
    out[..., 5] = c * nrm[..., 2] - s * nrm[..., 0]
    return out.reshape(n * v, 6)


class CpuSkinnedCrowd:
    """N units skinned in numpy each frame and uploaded; one (non-instanced) draw call."""

    def __init__(self, ctx: moderngl.Context, mesh: SkinnedMesh, b: Bake, units: int,
                 fragment: str = "depth.frag.glsl", defines: Mapping[str, int | float] | None = None,
                 tints: np.ndarray | None = None, share_with: CpuSkinnedCrowd | None = None) -> None:
        if b.method != "matrix":
            raise ValueError("the CPU baseline skins from a matrix-palette bake")
        self.ctx, self.mesh, self.bake, self.units = ctx, mesh, b, units
        self._owner = share_with is None
        if share_with is not None:  # a second pass draws the vertices the first one uploaded
            s = share_with
            self.vbo, self.uvs, self.ibo, self.tint = s.vbo, s.uvs, s.ibo, s.tint
        else:
            self.vbo = ctx.buffer(reserve=units * mesh.vertex_count * BYTES_PER_VERTEX, dynamic=True)
            self.uvs = ctx.buffer(np.tile(mesh.uvs, (units, 1)).astype(np.float32).tobytes())
            offsets = (np.arange(units, dtype=np.uint32) * mesh.vertex_count)[:, None]
            self.ibo = ctx.buffer((mesh.indices[None, :] + offsets).astype(np.uint32).tobytes())
            # not instanced: the (static) tint goes per vertex, uploaded once
            self.tint = (None if tints is None else ctx.buffer(np.repeat(
                np.asarray(tints, np.float32).reshape(units, 4), mesh.vertex_count, axis=0).tobytes()))
        tinted = {**(defines or {}), "SKIN_TINT": int(self.tint is not None)}
        self.prog = draw_program(ctx, None, fragment, tinted)
        entries = content(attributes(self.prog, self.vbo, "3f 3f", ("aPosition", "aNormal")),
                          attributes(self.prog, self.uvs, "2f", ("aUV",)),
                          None if self.tint is None else attributes(self.prog, self.tint, "4f", ("aTint",)))
        self.vao = ctx.vertex_array(self.prog, entries, self.ibo, index_element_size=4)
        self.bytes_uploaded = 0
        self.draw_calls = 0

    def update(self, instances: np.ndarray) -> int:
        data = skin_units(self.mesh, self.bake, instances)
        self.vbo.write(data.tobytes())
        self.bytes_uploaded = int(data.nbytes)
        return self.bytes_uploaded

    def render(self, view_proj: np.ndarray) -> None:
        self.prog["uViewProj"].write(np.asarray(view_proj, np.float32).T.tobytes())  # type: ignore[union-attr]
        self.vao.render(moderngl.TRIANGLES)
        self.draw_calls = 1

    def release(self) -> None:
        self.vao.release()
        self.prog.release()
        if self._owner:
            for obj in (self.vbo, self.uvs, self.ibo, self.tint):
                if obj is not None:
                    obj.release()
