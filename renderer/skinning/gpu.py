"""Skinning on the GPU with moderngl: bake textures, the skinning programs, transform-feedback read-back
and the instanced crowd draw.

The per-frame traffic of a skinned crowd is its per-instance data only: aInstance (x, z, yaw, U) as
16 bytes and, blending two clips, aBlend (U1, weight) as 8 more; the mesh and the textures are uploaded
once (team tints too). `SkinnedCrowd.bytes_uploaded` counts what each frame sent.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass

import moderngl
import numpy as np

from renderer.shader_source import assemble
from renderer.skinning.bake import Bake
from renderer.skinning.gltf import SkinnedMesh
from renderer.texture_formats import TextureFormatError, TextureUse, check, describe

VERTEX_STAGE = "skin_feedback.vert.glsl"
SKINNED_VERTEX_FORMAT = "3f 3f 2f 4f 4f"
SKINNED_VERTEX_ATTRS = ("aPosition", "aNormal", "aUV", "aJoints", "aWeights")
INSTANCE_FORMAT, INSTANCE_ATTR = "4f/i", "aInstance"  # x, z, yaw, U
BLEND_FORMAT, BLEND_ATTR = "2f/i", "aBlend"  # U1, blend weight
TINT_FORMAT, TINT_ATTR = "4f/i", "aTint"  # SKIN_TINT: uploaded once, by SkinnedCrowd(tints=...)
SAMPLERS = ("uSkin0", "uSkin1", "uSkin2")
SIZE_UNIFORM = "uSkinSize"
FEEDBACK_VARYINGS = ("vSkinPos", "vSkinNrm")


@dataclass(frozen=True)
class Variant:
    """One compiled flavour of skinning.glsl."""

    method: str  # matrix | dq
    filtered: bool = False  # matrix: 3 hardware-filtered reads instead of 6 fetches (dq is always filtered)
    scale: bool = False  # dq: the stretch texture
    blend: bool = False  # two clips per instance
    influences: int = 4  # bones read per vertex, strongest first (SKIN_INFLUENCES)

    def defines(self) -> dict[str, int]:
        return {"SKINNING": 1 if self.method == "matrix" else 2,
                "SKIN_MP_FILTERED": int(self.method == "matrix" and self.filtered),
                "SKIN_DQ_SCALE": int(self.method == "dq" and self.scale),
                "SKIN_BLEND": int(self.blend), "SKIN_INFLUENCES": self.influences}

    @property
    def reads_per_influence(self) -> int:
        if self.method == "matrix":
            reads = 3 if self.filtered else 6
        else:
            reads = 3 if self.scale else 2
        return reads * (2 if self.blend else 1)

    @property
    def label(self) -> str:
        name = "mp-filtered" if self.method == "matrix" and self.filtered else (
            "mp" if self.method == "matrix" else "dq+scale" if self.scale else "dq")
        return name + ("+blend" if self.blend else "")


def variant_for(b: Bake, filtered: bool = False, blend: bool = False) -> Variant:
    return Variant(method=b.method, filtered=filtered or b.method == "dq", scale=b.scaled, blend=blend)


def vertex_data(mesh: SkinnedMesh) -> np.ndarray:
    """(V, 16) float32 in SKINNED_VERTEX_FORMAT order; joint indices as floats (exact below 2^24)."""
    return np.ascontiguousarray(np.concatenate(
        [mesh.positions, mesh.normals, mesh.uvs, mesh.joints.astype(np.float32), mesh.weights], axis=1,
    ), dtype=np.float32)


class BakeTextures:
    """A bake's textures on the GPU: LINEAR filtering along U, clamped edges. LINEAR even where the shader
    only uses texelFetch: on GLES a format that cannot be filtered is then incomplete and fetches read 0,
    so an RGBA32F bake is checked for OES_texture_float_linear (renderer/texture_formats.py) first."""

    def __init__(self, ctx: moderngl.Context, b: Bake) -> None:
        self.width, self.height = b.width, b.height
        dtype = "f2" if b.half else "f4"
        self.textures: list[moderngl.Texture] = []
        self.uses: list[TextureUse] = []
        for i, data in enumerate(b.textures):
            tex = ctx.texture((b.width, b.height), 4, np.ascontiguousarray(data).tobytes(), dtype=dtype)
            tex.filter = (moderngl.LINEAR, moderngl.LINEAR)
            tex.repeat_x = tex.repeat_y = False
            self.textures.append(tex)
            try:
                self.uses.append(check(ctx, describe(f"animation {SAMPLERS[i]}", tex, "sample")))
            except TextureFormatError:
                self.release()
                raise
        self.bytes = b.total_bytes

    def bind(self, prog: moderngl.Program, first_unit: int = 0) -> None:
        """Binds the textures to units first_unit.. and sets the samplers and uSkinSize in `prog`."""
        for i, tex in enumerate(self.textures):
            if SAMPLERS[i] in prog:
                tex.use(first_unit + i)
                prog[SAMPLERS[i]].value = first_unit + i  # type: ignore[union-attr]
        if SIZE_UNIFORM in prog:
            prog[SIZE_UNIFORM].value = (float(self.width), float(self.height))  # type: ignore[union-attr]

    def release(self) -> None:
        for tex in self.textures:
            tex.release()
        self.textures = []


def feedback_program(ctx: moderngl.Context, variant: Variant) -> moderngl.Program:
    src = assemble(VERTEX_STAGE, {**variant.defines(), "SKIN_DRAW": 0})
    return ctx.program(vertex_shader=src, varyings=list(FEEDBACK_VARYINGS))


def draw_program(ctx: moderngl.Context, variant: Variant | None, fragment: str = "depth.frag.glsl",
                 defines: Mapping[str, int | float] | None = None) -> moderngl.Program:
    """The crowd's draw program; variant None is the CPU baseline's (pre-skinned vertices)."""
    d = {**(variant.defines() if variant else {"SKINNING": 0}), "SKIN_DRAW": 1, **(defines or {})}
    return ctx.program(vertex_shader=assemble(VERTEX_STAGE, d), fragment_shader=assemble(fragment, d))


def attributes(prog: moderngl.Program, buffer: moderngl.Buffer, fmt: str,
               names: tuple[str, ...]) -> tuple[object, ...] | None:
    """A vertex_array content entry. Attributes the compiler dropped (the stage does not read them) become
    padding in a per-vertex layout; a per-instance attribute ("4f/i", one per buffer) is then not bound."""
    if fmt.endswith("/i"):
        return (buffer, fmt, *names) if names[0] in prog else None
    parts, used = [], []
    for part, name in zip(fmt.split(), names, strict=True):
        if name in prog:
            parts.append(part)
            used.append(name)
        else:
            parts.append(f"{4 * int(part.rstrip('f') or 1)}x")
    return (buffer, " ".join(parts), *used) if used else None


def content(*entries: tuple[object, ...] | None) -> list[tuple[object, ...]]:
    return [e for e in entries if e is not None]


def _vertex_content(prog: moderngl.Program, vbo: moderngl.Buffer, inst: moderngl.Buffer,
                    blend: moderngl.Buffer | None) -> list[tuple[object, ...]]:
    return content(attributes(prog, vbo, SKINNED_VERTEX_FORMAT, SKINNED_VERTEX_ATTRS),
                    attributes(prog, inst, INSTANCE_FORMAT, (INSTANCE_ATTR,)),
                    None if blend is None else attributes(prog, blend, BLEND_FORMAT, (BLEND_ATTR,)))


def _instance_buffers(ctx: moderngl.Context, n: int,
                      blend: bool) -> tuple[moderngl.Buffer, moderngl.Buffer | None]:
    inst = ctx.buffer(reserve=16 * max(n, 1), dynamic=True)
    return inst, (ctx.buffer(reserve=8 * max(n, 1), dynamic=True) if blend else None)


def _write_instances(inst: moderngl.Buffer, blend_buf: moderngl.Buffer | None, instances: np.ndarray,
                     blend: np.ndarray | None) -> int:
    data = np.ascontiguousarray(instances, np.float32).reshape(-1, 4)
    inst.write(data.tobytes())
    sent = data.nbytes
    if blend_buf is not None:
        if blend is None:
            raise ValueError("a blending variant needs (U1, weight) per instance")
        extra = np.ascontiguousarray(blend, np.float32).reshape(-1, 2)
        blend_buf.write(extra.tobytes())
        sent += extra.nbytes
    return sent


class SkinFeedback:
    """Skinned positions and normals of N instances read back by transform feedback (one instanced call)."""

    def __init__(self, ctx: moderngl.Context, mesh: SkinnedMesh, b: Bake, variant: Variant | None = None,
                 max_instances: int = 64) -> None:
        self.ctx, self.mesh, self.max = ctx, mesh, max_instances
        self.variant = variant or variant_for(b)
        self.textures = BakeTextures(ctx, b)
        self.prog = feedback_program(ctx, self.variant)
        self.vbo = ctx.buffer(vertex_data(mesh).tobytes())
        self.inst, self.blend = _instance_buffers(ctx, max_instances, self.variant.blend)
        self.vao = ctx.vertex_array(self.prog, _vertex_content(self.prog, self.vbo, self.inst, self.blend))
        self.out = ctx.buffer(reserve=mesh.vertex_count * 24 * max_instances)
        # drawing needs a complete framebuffer even with the rasterizer discarded
        self.fbo = ctx.simple_framebuffer((1, 1))

    def run(self, u: np.ndarray, u1: np.ndarray | None = None,
            weight: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
        u = np.atleast_1d(np.asarray(u, np.float32))
        n = u.size
        if not 1 <= n <= self.max:
            raise ValueError(f"{n} instances: 1..{self.max} per read-back")
        inst = np.zeros((n, 4), np.float32)
        inst[:, 3] = u
        blend = None if u1 is None else np.stack([np.broadcast_to(u1, u.shape),
                                                  np.broadcast_to(weight, u.shape)], axis=1)
        _write_instances(self.inst, self.blend, inst, blend)
        previous = self.ctx.fbo
        self.fbo.use()
        self.textures.bind(self.prog)
        self.vao.transform(self.out, moderngl.POINTS, vertices=self.mesh.vertex_count, instances=n)
        (previous or self.ctx.detect_framebuffer(0)).use()
        raw = np.frombuffer(self.out.read(size=n * self.mesh.vertex_count * 24), np.float32)
        raw = raw.reshape(n, self.mesh.vertex_count, 6)
        return raw[..., :3].astype(np.float64), raw[..., 3:].astype(np.float64)

    def release(self) -> None:
        for obj in (self.vao, self.prog, self.vbo, self.inst, self.blend, self.out):
            if obj is not None:
                obj.release()
        self.textures.release()
        if self.ctx.fbo is self.fbo:  # releasing the bound framebuffer breaks the next one's creation
            self.ctx.detect_framebuffer(0).use()
        self.fbo.release()


class SkinnedCrowd:
    """The instanced draw of N skinned units from one mesh and one bake: one draw call per pass.

    `update` sends the per-instance data (and nothing else); `render` draws with the caller's
    framebuffer bound. `fragment`/`defines` pick the pass: depth-only by default (the shadow map), or
    e.g. "lit.frag.glsl" with the tier's defines (the caller sets that stage's uniforms on `prog`;
    `tints` (N, 4) adds SKIN_TINT, uploaded here once). The textures are bound at `texture_unit`..
    texture_unit + 2, clear of the fragment stage's own units. A second pass of the same crowd (the
    shadow map after the lit pass) is made with `share_with=` the first: it reuses the textures, the
    mesh and the per-instance buffers, so a frame's `update` is done (and counted) once.
    """

    def __init__(self, ctx: moderngl.Context, mesh: SkinnedMesh, b: Bake, units: int,
                 variant: Variant | None = None, fragment: str = "depth.frag.glsl",
                 defines: Mapping[str, int | float] | None = None, textures: BakeTextures | None = None,
                 tints: np.ndarray | None = None, texture_unit: int = 0,
                 share_with: SkinnedCrowd | None = None) -> None:
        self.ctx, self.mesh, self.units, self.texture_unit = ctx, mesh, units, texture_unit
        self.variant = variant or variant_for(b)
        self._owner = share_with is None
        if share_with is not None:
            if share_with.units != units or share_with.variant.blend != self.variant.blend:
                raise ValueError("a shared pass needs the same unit count and blend mode")
            self.textures, self._own_textures = share_with.textures, False
            self.vbo, self.ibo, self.inst = share_with.vbo, share_with.ibo, share_with.inst
            self.blend, self.tint = share_with.blend, share_with.tint
        else:
            self.textures = textures or BakeTextures(ctx, b)
            self._own_textures = textures is None
            self.vbo = ctx.buffer(vertex_data(mesh).tobytes())
            self.ibo = ctx.buffer(mesh.indices.astype(np.uint32).tobytes())
            self.inst, self.blend = _instance_buffers(ctx, units, self.variant.blend)
            self.tint = (None if tints is None
                         else ctx.buffer(np.asarray(tints, np.float32).reshape(units, 4).tobytes()))
        tinted = {**(defines or {}), "SKIN_TINT": int(self.tint is not None)}
        self.prog = draw_program(ctx, self.variant, fragment, tinted)
        entries = _vertex_content(self.prog, self.vbo, self.inst, self.blend)
        if self.tint is not None:
            entries += content(attributes(self.prog, self.tint, TINT_FORMAT, (TINT_ATTR,)))
        self.vao = ctx.vertex_array(self.prog, entries, self.ibo, index_element_size=4)
        self.bytes_uploaded = 0
        self.draw_calls = 0

    def update(self, instances: np.ndarray, blend: np.ndarray | None = None) -> int:
        """Per-instance (x, z, yaw, U) (N, 4) and, blending, (U1, weight) (N, 2): the frame's upload."""
        if len(instances) != self.units:
            raise ValueError(f"{len(instances)} instances for a crowd of {self.units}")
        self.bytes_uploaded = _write_instances(self.inst, self.blend, instances, blend)
        return self.bytes_uploaded

    def render(self, view_proj: np.ndarray) -> None:
        self.textures.bind(self.prog, self.texture_unit)
        self.prog["uViewProj"].write(np.asarray(view_proj, np.float32).T.tobytes())  # type: ignore[union-attr]
        self.vao.render(moderngl.TRIANGLES, instances=self.units)
        self.draw_calls = 1

    def release(self) -> None:
        self.vao.release()
        self.prog.release()
        if self._owner:
            for obj in (self.vbo, self.ibo, self.inst, self.blend, self.tint):
                if obj is not None:
                    obj.release()
        if self._own_textures:
            self.textures.release()
