"""The arena renderer: one tier's shader variants and GL state, a frame per call, with per-pass figures.

Pass order is a mobile forward renderer's: sun shadow map (units only; static shadows are in the
lightmap), then opaque geometry front to back (units, props, floor) so early depth testing rejects the
floor under units and props, then alpha-blended VFX. A tier with `msaa` draws into multisampled
buffers resolved at the end (on a tiler, in tile memory). No post-processing pass: the render-scale
upsample is the platform's scaler, done here on the read-back image. A timer query measures each
frame's GPU work (passes and resolve), apart from the read-back. The passes' own queries (fragments,
primitives) are read only after the timer has closed and the frame has finished: reading one makes the
CPU wait for the GPU, which inside the timer would time that round trip per pass (and on a tiler force
a flush per pass) instead of the GPU's work.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from contextlib import ExitStack
from dataclasses import asdict, dataclass, field
from functools import lru_cache, partial

import moderngl
import numpy as np
from PIL import Image

from renderer import geometry, textures
from renderer.camera import BIAS, gl_bytes, look_at, orthographic, perspective
from renderer.frame_size import check_size
from renderer.light_culling import cull_tiles
from renderer.lightmap import lightmap_rgba8, lightmap_transform, props_atlas, props_atlas_uv
from renderer.op_cost import StageCost, count_program
from renderer.scene import Arena, load_arena
from renderer.shader_source import assemble
from renderer.skinning import crowd, models
from renderer.skinning.crowd import CrowdSetup
from renderer.skinning.gpu import SkinnedCrowd
from renderer.texture_formats import (
    Storage,
    TextureUse,
    Usage,
    available_extensions,
    check,
    describe,
    describe_target,
    load_table,
)
from renderer.tiers import TILE_SIZE, Tier
from renderer.variants import tier_programs
from renderer.vfx.bake import Flipbook, bake

FLIPBOOK_FRAMES = 16

GL_SRGB8_ALPHA8 = 0x8C43
GL_FRAMEBUFFER_SRGB = 0x8DB9
NEAR, FAR = 0.3, 120.0


@dataclass
class PassStats:
    """What one pass cost in one frame. Fragments are occlusion-query samples: fragments that passed
    the depth test in draw order, i.e. the fragments an early-z GPU shades (no shader discards)."""

    name: str
    target: str  # "screen" (render-scaled) or "fixed" (shadow map)
    target_pixels: int
    draw_calls: int
    instances: int
    vertices: int
    primitives: int
    fragments: int
    alu_per_fragment: float
    fp16_fraction: float
    tex_per_fragment: float
    alu_per_vertex: float
    bytes_written: int  # render-target bytes stored to memory
    bytes_read: int  # texture bytes read from memory (each texel of a bound mip chain at most once)

    @property
    def coverage(self) -> float:
        return self.fragments / self.target_pixels if self.target_pixels else 0.0


@dataclass(frozen=True)
class RenderTiming:
    """Medians over timed frames: GPU work from the timer query (what the frame costs the GPU), the
    read-back and upsample (what this tool adds to get the picture), and the wall time of both."""

    frames: int
    gpu_ms: float | None
    readback_ms: float
    wall_ms: float

    def to_dict(self) -> dict[str, object]:
        return {"frames": self.frames, "gpu_ms_median": None if self.gpu_ms is None else round(self.gpu_ms, 3),
                "readback_ms_median": round(self.readback_ms, 3), "wall_ms_median": round(self.wall_ms, 3)}


@dataclass
class FrameResult:
    image: np.ndarray  # (h, w, 3) uint8 at the output size
    render_size: tuple[int, int]
    passes: list[PassStats]
    lights_per_tile: float
    variant: dict[str, int | float] = field(default_factory=dict)
    bytes_uploaded: int = 0  # CPU -> GPU data of this frame: per-instance data (and light masks)
    unit_model: str = "rigid"  # what the units are: a skinned model's name, or the rigid stand-in
    op_counts: str = ""  # where ALU/texture counts come from (renderer/op_cost.py)
    gpu_ms: float | None = None  # the frame's GPU work (timer query), None where the driver gave no time
    readback_ms: float = 0.0  # the image's read-back (and upsample to the output size), CPU wall time

    def to_dict(self) -> dict[str, object]:
        return {
            "render_size": list(self.render_size),
            "output_size": [int(self.image.shape[1]), int(self.image.shape[0])],
            "lights_per_tile": round(self.lights_per_tile, 4),
            "bytes_uploaded": self.bytes_uploaded,
            "unit_model": self.unit_model,
            "op_counts": self.op_counts,
            "gpu_ms": None if self.gpu_ms is None else round(self.gpu_ms, 3),
            "readback_ms": round(self.readback_ms, 3),
            "defines": self.variant,
            "totals": {
                "draw_calls": sum(p.draw_calls for p in self.passes),
                "vertices": sum(p.vertices for p in self.passes),
                "fragments": sum(p.fragments for p in self.passes),
                "bytes_written": sum(p.bytes_written for p in self.passes),
                "bytes_read": sum(p.bytes_read for p in self.passes),
            },
            "passes": [{**asdict(p), "coverage": round(p.coverage, 4)} for p in self.passes],
        }


def _tex_bytes(tex: moderngl.Texture | moderngl.TextureCube, faces: int = 1, mips: bool = True) -> int:
    w, h = tex.size
    return int(w * h * 4 * faces * (4 / 3 if mips else 1))


@lru_cache(maxsize=8)
def _crowd_setup(mode: str, rate: int, model: str | None = None) -> CrowdSetup | None:
    """The unit model (CesiumMan where the shared assets are, else the generated unit, or the one named)
    and its animation bake for the tier's skinning knobs, once per process."""
    return crowd.setup(mode, rate, model=models.resolve(model) if model else None)


@lru_cache(maxsize=4)
def _flipbook(size: int, seed: int) -> Flipbook:
    """The spell flipbook and its motion-vector sheet, baked once per process and sheet size."""
    return bake(frames=FLIPBOOK_FRAMES, size=size, seed=seed)


class ArenaRenderer:
    """Renders the arena for one tier at one output size. Owns its GL objects; call release()."""

    def __init__(self, ctx: moderngl.Context, tier: Tier, size: tuple[int, int], *, arena: Arena | None = None,
                 shading_ggx: bool = False, light_culling: bool = True, unit_model: str | None = None,
                 anisotropy: float = 4.0) -> None:
        self.ctx, self.tier, self.arena = ctx, tier, arena or load_arena()
        # material textures' anisotropic filtering; a driver workaround may lower it (client/play.py)
        self.anisotropy = anisotropy
        self.size = check_size(size)
        self.shading_ggx = shading_ggx
        # light_culling=False sets every tile's mask to all lights: the reference the culling must match
        self.light_culling = light_culling
        self.unit_model_name = unit_model  # None: the arena's default (renderer.skinning.models.arena_unit)
        scale = tier.render_scale
        self.render_size = (max(1, round(self.size[0] * scale)), max(1, round(self.size[1] * scale)))
        self.srgb = tier.gamma == "srgb"
        self.defines = tier.defines(shading_ggx)
        self._objects: list[object] = []
        self._queries: dict[str, moderngl.Query] = {}
        # this frame's passes whose query results are read after the frame: (stats, query, target)
        self._pending: list[tuple[PassStats, moderngl.Query, str]] = []
        # every texture and render target of this renderer (renderbuffers too), checked for ES 3.0
        self.texture_uses: list[TextureUse] = []
        self._anisotropy = load_table().anisotropy_extension in available_extensions(ctx)
        self._build_programs()
        self._build_geometry()
        self._build_textures()
        self._build_targets()
        self._build_vfx()

    # -- set-up -------------------------------------------------------------------------------
    def _keep(self, obj):  # type: ignore[no-untyped-def]
        self._objects.append(obj)
        return obj

    def _checked(self, name: str, tex, usage: Usage, srgb: bool = False):  # type: ignore[no-untyped-def]
        """Record a texture's format x filter x use, once it is known to be legal on ES 3.0 here."""
        self.texture_uses.append(check(self.ctx, describe(name, tex, usage, srgb)))
        return tex

    def _checked_target(self, name: str, target, usage: Usage, storage: Storage,  # type: ignore[no-untyped-def]
                        srgb: bool = False):
        """Record a render target (a renderbuffer, or multisampled), once it is legal on ES 3.0 here."""
        self.texture_uses.append(check(self.ctx, describe_target(name, target, usage, storage, srgb)))
        return target

    def _program(self, name: str, build: bool = True) -> tuple[moderngl.Program | None, StageCost, StageCost]:
        v = self.variants[name]
        vsrc, fsrc = assemble(v.vertex, v.defines), assemble(v.fragment, v.defines)
        prog = self._keep(self.ctx.program(vertex_shader=vsrc, fragment_shader=fsrc)) if build else None
        vcost, fcost, self.op_counts = count_program(vsrc, fsrc)
        return prog, vcost, fcost

    def _build_programs(self) -> None:
        self.variants = {v.name: v for v in tier_programs(self.tier, self.shading_ggx)}
        self.skinned = _crowd_setup(self.tier.skinning, self.tier.anim_sample_rate, self.unit_model_name)
        rigid = self.skinned is None  # skinned units: the crowd compiles the same sources itself
        self.floor_prog, self.floor_vcost, self.floor_fcost = self._program("floor")
        self.props_prog, self.props_vcost, self.props_fcost = self._program("props")
        self.units_prog, self.units_vcost, self.units_fcost = self._program("units", rigid)
        if self.tier.dynamic_shadows:
            self.depth_prog, self.depth_vcost, self.depth_fcost = self._program("shadow", rigid)

    def _vao(self, prog: moderngl.Program, mesh: geometry.Mesh, instanced: bool, depth_only: bool = False,
             lightmap_uv: np.ndarray | None = None):  # type: ignore[no-untyped-def]
        vbo = self._keep(self.ctx.buffer(mesh.vertices.astype("f4").tobytes()))
        ibo = self._keep(self.ctx.buffer(mesh.indices.astype("u4").tobytes()))
        fmt = "3f 3x4 2x4" if depth_only else geometry.VERTEX_FORMAT
        attrs = ("aPosition",) if depth_only else geometry.VERTEX_ATTRS
        content = [(vbo, fmt, *attrs)]
        if lightmap_uv is not None:
            uv = self._keep(self.ctx.buffer(lightmap_uv.astype("f4").tobytes()))
            content.append((uv, "2f", "aLightmapUV"))
        if instanced:
            content.append((self.inst_vbo, "4f/i", "aInstance"))
            if not depth_only:
                content.append((self.tint_vbo, "4f/i", "aTint"))
        return self._keep(self.ctx.vertex_array(prog, content, ibo, index_element_size=4))

    def _build_geometry(self) -> None:
        a = self.arena
        n = max(a.units, 1)
        self.inst_vbo = self._keep(self.ctx.buffer(reserve=16 * n))
        self.tint_vbo = self._keep(self.ctx.buffer(reserve=16 * n))
        self.floor_mesh = geometry.plane(a.floor.size, a.floor.size, a.floor.uv_repeat)
        self.props_mesh = geometry.merge([geometry.box(p.size, p.center) for p in a.props])
        self.unit_mesh = geometry.rigid_unit()
        self.floor_vao = self._vao(self.floor_prog, self.floor_mesh, False)
        self.props_vao = self._vao(self.props_prog, self.props_mesh, False,
                                   lightmap_uv=props_atlas_uv(a, self.props_mesh.vertices[:, 6:8]))
        self.unit_model = "rigid" if self.skinned is None else self.skinned.model.name
        if self.skinned is None:
            self.unit_vertices = self.unit_mesh.vertex_count
            self.unit_triangles = self.unit_mesh.index_count // 3
            self.units_vao = self._vao(self.units_prog, self.unit_mesh, True)
            if self.tier.dynamic_shadows:
                self.depth_vao = self._vao(self.depth_prog, self.unit_mesh, True, depth_only=True)
            return
        # skinned units: the crowd owns its buffers and programs (the same sources as tier_programs)
        _, tints = a.units_at(0.0)
        mesh = self.skinned.model.mesh
        self.unit_vertices, self.unit_triangles = int(mesh.positions.shape[0]), int(mesh.indices.shape[0] // 3)
        self.crowd_lit = self.skinned.make_pass(self.ctx, a.units, "lit.frag.glsl",
                                                self.variants["units"].defines, tints=tints, texture_unit=8)
        self._keep(self.crowd_lit)
        self.units_prog = self.crowd_lit.prog
        if isinstance(self.crowd_lit, SkinnedCrowd):  # the animation textures (the CPU baseline has none)
            self.texture_uses += self.crowd_lit.textures.uses
        if self.tier.dynamic_shadows:
            shadow_defines = self.variants["shadow"].defines
            self.crowd_shadow = self.skinned.make_pass(self.ctx, a.units, "depth.frag.glsl", shadow_defines,
                                                       share_with=self.crowd_lit)
            self._keep(self.crowd_shadow)
            self.depth_prog = self.crowd_shadow.prog

    def _texture(self, name: str, rgba: np.ndarray, srgb: bool) -> moderngl.Texture:
        h, w = rgba.shape[:2]
        fmt = GL_SRGB8_ALPHA8 if (srgb and self.srgb) else None
        tex = self._keep(self.ctx.texture((w, h), 4, rgba.tobytes(), internal_format=fmt))
        tex.build_mipmaps()
        tex.filter = (moderngl.LINEAR_MIPMAP_LINEAR, moderngl.LINEAR)
        if self._anisotropy:  # EXT_texture_filter_anisotropic: common on phones, not ES 3.0 core
            tex.anisotropy = self.anisotropy  # `fidelity play` turns it off on llvmpipe (slow frames)
        return self._checked(name, tex, "sample", fmt is not None)

    def _build_textures(self) -> None:
        a, seed = self.arena, self.arena.seed
        fa, fm = textures.floor_textures(seed)
        pa, pm = textures.prop_textures(seed)
        ua, um = textures.unit_textures(seed)
        self.floor_tex = (self._texture("floor albedo", fa, True), self._texture("floor material", fm, False))
        self.props_tex = (self._texture("props albedo", pa, True), self._texture("props material", pm, False))
        self.units_tex = (self._texture("units albedo", ua, True), self._texture("units material", um, False))
        ls = a.floor.lightmap_size
        self.lightmap = self._keep(self.ctx.texture((ls, ls), 4, lightmap_rgba8(a)))
        self.lightmap.filter = (moderngl.LINEAR, moderngl.LINEAR)
        self.lightmap.repeat_x = self.lightmap.repeat_y = False
        self._checked("floor lightmap", self.lightmap, "sample")
        size, atlas = props_atlas(a)
        self.props_lightmap = self._keep(self.ctx.texture((size, size), 4, atlas))
        self.props_lightmap.filter = (moderngl.LINEAR, moderngl.LINEAR)
        self.props_lightmap.repeat_x = self.props_lightmap.repeat_y = False
        self._checked("props lightmap", self.props_lightmap, "sample")
        faces = textures.environment_faces(a.sun.dir)
        fs = faces[0].shape[0]
        fmt = GL_SRGB8_ALPHA8 if self.srgb else None
        self.env = self._keep(self.ctx.texture_cube((fs, fs), 4, b"".join(f.tobytes() for f in faces),
                                                    internal_format=fmt))
        self.env.build_mipmaps()
        self.env.filter = (moderngl.LINEAR_MIPMAP_LINEAR, moderngl.LINEAR)
        self._checked("environment", self.env, "sample", self.srgb)
        tiles = (-(-self.render_size[0] // TILE_SIZE), -(-self.render_size[1] // TILE_SIZE))
        self.mask_tex = self._keep(self.ctx.texture(tiles, 1, dtype="u1"))
        self.mask_tex.filter = (moderngl.NEAREST, moderngl.NEAREST)
        self._checked("tile light mask", self.mask_tex, "fetch")
        if self.tier.dynamic_shadows:
            n = self.tier.shadow_map
            self.shadow_tex = self._keep(self.ctx.depth_texture((n, n)))
            self.shadow_tex.compare_func = "<="
            f = moderngl.LINEAR if self.tier.shadow_pcf else moderngl.NEAREST
            self.shadow_tex.filter = (f, f)
            self.shadow_tex.repeat_x = self.shadow_tex.repeat_y = False
            self._checked("shadow map", self.shadow_tex, "compare")
            self.shadow_fbo = self._keep(self.ctx.framebuffer(depth_attachment=self.shadow_tex))

    def _build_targets(self) -> None:
        fmt = GL_SRGB8_ALPHA8 if self.srgb else None
        self.color = self._checked("colour target", self._keep(self.ctx.texture(self.render_size, 4,
                                                                               internal_format=fmt)),
                                   "render", self.srgb)
        n = self.tier.msaa
        if n > 1:
            # the frame is drawn into n-sample buffers and resolved into `color` at the end (on a tiler,
            # in tile memory). ES 3.0 multisamples renderbuffers only (a multisampled texture is ES 3.1):
            # moderngl's texture(renderbuffer=True) makes one of any format, the sRGB variant's too
            ms = self._checked_target("colour target (multisample)", self._keep(self.ctx.texture(
                self.render_size, 4, samples=n, internal_format=fmt, renderbuffer=True)),
                "render", "renderbuffer", self.srgb)
            self.depth = self._checked_target("depth target (multisample)", self._keep(
                self.ctx.depth_renderbuffer(self.render_size, samples=n)), "depth", "renderbuffer")
            self.fbo = self._keep(self.ctx.framebuffer([ms], self.depth))
            self.resolve_fbo = self._keep(self.ctx.framebuffer([self.color]))
        else:
            self.depth = self._checked_target("depth target", self._keep(
                self.ctx.depth_renderbuffer(self.render_size)), "depth", "renderbuffer")
            self.fbo = self._keep(self.ctx.framebuffer([self.color], self.depth))
            self.resolve_fbo = self.fbo

    def _build_vfx(self) -> None:
        a = self.arena
        self.vfx_count = len(a.effects)
        if not self.vfx_count:
            return
        self.vfx_prog, self.vfx_vcost, self.vfx_fcost = self._program("vfx")
        book = _flipbook(self.tier.vfx_sheet, a.seed)
        self.flipbook = book
        w, h = book.meta.cols * book.meta.size, book.meta.rows * book.meta.size
        fmt = GL_SRGB8_ALPHA8 if self.srgb else None
        self.vfx_color = self._keep(self.ctx.texture((w, h), 4, book.color.tobytes(), internal_format=fmt))
        self.vfx_motion = self._keep(self.ctx.texture((w, h), 3, book.motion.tobytes()))
        for name, tex in (("vfx colour sheet", self.vfx_color), ("vfx motion sheet", self.vfx_motion)):
            tex.filter = (moderngl.LINEAR, moderngl.LINEAR)
            tex.repeat_x = tex.repeat_y = False
            self._checked(name, tex, "sample", self.srgb and tex is self.vfx_color)
        corners = np.array([-1, -1, 1, -1, -1, 1, 1, 1], dtype="f4")
        self.vfx_quad = self._keep(self.ctx.buffer(corners.tobytes()))
        self.vfx_inst = self._keep(self.ctx.buffer(reserve=16 * self.vfx_count))
        self.vfx_phase = self._keep(self.ctx.buffer(reserve=4 * self.vfx_count))
        self.vfx_vao = self._keep(self.ctx.vertex_array(self.vfx_prog, [
            (self.vfx_quad, "2f", "aCorner"), (self.vfx_inst, "4f/i", "aEffect"),
            (self.vfx_phase, "1f/i", "aPhase"),
        ]))

    def _vfx_pass(self, view: np.ndarray, view_proj: np.ndarray, t: float, screen: int) -> PassStats:
        ctx, book = self.ctx, self.flipbook
        inst, phase = self.arena.effects_at(t)
        self.vfx_inst.write(inst.tobytes())
        self.vfx_phase.write(phase.tobytes())
        prog = self.vfx_prog
        prog["uViewProj"].write(gl_bytes(view_proj))  # type: ignore[union-attr]
        prog["uCameraRight"].value = tuple(view[0, :3])  # type: ignore[union-attr]
        prog["uCameraUp"].value = tuple(view[1, :3])  # type: ignore[union-attr]
        prog["uGrid"].value = (float(book.meta.cols), float(book.meta.rows))  # type: ignore[union-attr]
        prog["uFrames"].value = float(book.meta.frames)  # type: ignore[union-attr]
        prog["uIntensity"].value = 1.0  # type: ignore[union-attr]
        prog["uColorSheet"].value = 6  # type: ignore[union-attr]
        self.vfx_color.use(6)
        if "uMotionSheet" in prog:
            prog["uMotionSheet"].value = 7  # type: ignore[union-attr]
            prog["uMvScale"].value = float(book.meta.mv_scale)  # type: ignore[union-attr]
            self.vfx_motion.use(7)
        ctx.enable(moderngl.BLEND)
        ctx.blend_func = moderngl.ONE, moderngl.ONE_MINUS_SRC_ALPHA
        self.fbo.depth_mask = False
        ctx.disable(moderngl.CULL_FACE)
        q = self._query("vfx")
        with q:
            self.vfx_vao.render(moderngl.TRIANGLE_STRIP, instances=self.vfx_count)
        self.fbo.depth_mask = True
        ctx.disable(moderngl.BLEND)
        ctx.enable(moderngl.CULL_FACE)
        fc = self.vfx_fcost
        sheet_bytes = self.vfx_color.size[0] * self.vfx_color.size[1] * 4
        if "uMotionSheet" in prog:
            sheet_bytes *= 2  # the RGB8 motion sheet is padded to 4 bytes a texel
        stats = PassStats(
            name="vfx", target="screen", target_pixels=screen, draw_calls=1, instances=self.vfx_count,
            vertices=4 * self.vfx_count, primitives=0, fragments=0,
            alu_per_fragment=round(fc.alu, 2), fp16_fraction=round(fc.relaxed / fc.alu, 4) if fc.alu else 0.0,
            tex_per_fragment=fc.tex, alu_per_vertex=round(self.vfx_vcost.alu, 2), bytes_written=0,
            bytes_read=sheet_bytes,  # at most: capped by what the fragments fetch in _collect
        )
        self._pending.append((stats, q, "screen"))
        return stats

    def release(self) -> None:
        # moderngl rebinds "the current framebuffer" when it makes the next one: never leave it ours
        self.ctx.detect_framebuffer(0).use()
        for obj in reversed(self._objects):
            obj.release()  # type: ignore[attr-defined]
        self._objects.clear()

    # -- per frame ----------------------------------------------------------------------------
    def camera_matrices(self, camera: str) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        c = self.arena.camera(camera)
        view = look_at(np.asarray(c.eye), np.asarray(c.target))
        proj = perspective(c.fov_y, self.render_size[0] / self.render_size[1], NEAR, FAR)
        return view, proj, np.asarray(c.eye, float)

    def sun_matrices(self) -> np.ndarray:
        """Orthographic sun view-projection fitted around the units' play area and height."""
        a = self.arena
        h = a.floor.play_radius
        view = look_at(a.sun.dir * 60.0, np.zeros(3))
        corners = np.array([[x, y, z, 1.0] for x in (-h, h) for y in (0.0, 3.0) for z in (-h, h)])
        ls = (view @ corners.T).T[:, :3]
        lo, hi = ls.min(axis=0), ls.max(axis=0)
        proj = orthographic(lo[0], hi[0], lo[1], hi[1], -hi[2] - 1.0, -lo[2] + 1.0)
        return proj @ view

    def _set_common(self, prog: moderngl.Program, view_proj: np.ndarray, eye: np.ndarray,
                    shadow_vp: np.ndarray | None, lights: tuple[np.ndarray, np.ndarray, np.ndarray]) -> None:
        a = self.arena
        values: dict[str, object] = {
            "uViewProj": gl_bytes(view_proj),
            "uCameraPos": tuple(eye),
            "uSunDir": tuple(a.sun.dir),
            "uSunColor": a.sun.color,
            "uShadowColor": a.sun.shadow_color,
            "uEnvIntensity": a.look.env_intensity,
            "uRimPower": a.look.rim_power,
            "uRimColor": a.look.rim_color,
            "uLightmapTransform": lightmap_transform(a),
            # units' static light: where the sun ray through a vertex meets the floor (static_shadow.glsl)
            "uSunShear": (float(a.sun.dir[0] / a.sun.dir[1]), float(a.sun.dir[2] / a.sun.dir[1])),
        }
        if shadow_vp is not None:
            values["uShadowMatrix"] = gl_bytes(BIAS @ shadow_vp)
        k = self.tier.point_lights
        if k:
            pos, rad, col = lights
            values["uPointLight"] = np.concatenate([pos[:k], rad[:k, None]], axis=1).astype("f4").tobytes()
            values["uPointColor"] = col[:k].astype("f4").tobytes()
        units = {"uAlbedo": 0, "uMaterial": 1, "uLightmap": 2, "uShadowMap": 3, "uEnvMap": 4, "uLightMask": 5}
        for name, value in (*values.items(), *units.items()):
            if name in prog:
                member = prog[name]
                if isinstance(value, bytes):
                    member.write(value)  # type: ignore[union-attr]
                else:
                    member.value = value  # type: ignore[union-attr]

    def _fragments(self, q: moderngl.Query, target: str) -> int:
        """Shaded fragments of a pass: samples that passed the depth test, per pixel of the multisampled
        screen target (the shader runs once per pixel and primitive; a partly covered edge pixel counts
        its share); the shadow map has one sample."""
        return int(q.samples) // (self.tier.msaa if target == "screen" else 1)

    def _query(self, name: str) -> moderngl.Query:
        """One occlusion + primitives query per pass, reused every frame (moderngl cannot free them)."""
        if name not in self._queries:
            self._queries[name] = self.ctx.query(samples=True, primitives=True)
        return self._queries[name]

    def _timer(self) -> moderngl.Query:
        """The frame's GPU timer (GL_TIME_ELAPSED around all of its passes and the MSAA resolve)."""
        if "frame" not in self._queries:
            self._queries["frame"] = self.ctx.query(time=True)
        return self._queries["frame"]

    def _draw(self, name: str, draw: Callable[[], None], vertices: int, instances: int,
              fcost: StageCost, vcost: StageCost, target: str, target_pixels: int,
              lights_per_tile: float) -> PassStats:
        """Draws one pass inside its query; the query's results are filled in by _collect after the frame."""
        q = self._query(name)
        with q:
            draw()
        alu = fcost.alu_with_loop(lights_per_tile)
        fp16 = fcost.relaxed_with_loop(lights_per_tile)
        stats = PassStats(
            name=name, target=target, target_pixels=target_pixels, draw_calls=1, instances=instances,
            vertices=vertices * instances, primitives=0, fragments=0,
            alu_per_fragment=round(alu, 2), fp16_fraction=round(fp16 / alu, 4) if alu else 0.0,
            tex_per_fragment=fcost.tex_with_loop(lights_per_tile), alu_per_vertex=round(vcost.alu, 2),
            bytes_written=0, bytes_read=0,
        )
        self._pending.append((stats, q, target))
        return stats

    def _collect(self, passes: list[PassStats], screen: int) -> None:
        """The passes' query results, once the frame has finished (so no read waits inside the timer), and
        the byte figures that depend on them."""
        for stats, q, target in self._pending:
            stats.primitives = int(q.primitives)
            stats.fragments = self._fragments(q, target)
            # a texel costs memory traffic once per pass at most, and never more than the fragments fetch
            fetched = stats.fragments * max(stats.tex_per_fragment, 1.0) * 4
            stats.bytes_read = int(min(stats.bytes_read, fetched))
        self._pending.clear()
        # tile memory is stored once at the end of the frame: colour resolved, depth discarded
        screen_passes = [p for p in passes if p.target == "screen"]
        total_frag = sum(p.fragments for p in screen_passes) or 1
        for p in screen_passes:
            p.bytes_written = round(screen * 4 * p.fragments / total_frag)

    def render_timed(self, frames: int, t: float = 0.0,
                     camera: str = "battle") -> tuple[FrameResult, RenderTiming]:
        """`frames` frames 1/30 s apart from t, after one untimed warm-up frame (the driver compiles and
        uploads on first use): the last frame and the medians of its GPU time (timer query), its read-back
        and the wall time per frame on this machine."""
        if frames < 1:
            raise ValueError(f"frames must be >= 1, got {frames}")
        self.render(t, camera)
        walls, gpus, reads, frame = [], [], [], None
        for i in range(frames):
            t0 = time.perf_counter()
            frame = self.render(t + i / 30.0, camera)
            walls.append((time.perf_counter() - t0) * 1e3)
            reads.append(frame.readback_ms)
            if frame.gpu_ms is not None:
                gpus.append(frame.gpu_ms)
        assert frame is not None
        gpu = float(np.median(gpus)) if len(gpus) == frames else None
        return frame, RenderTiming(frames, gpu, float(np.median(reads)), float(np.median(walls)))

    def render(self, t: float = 0.0, camera: str = "battle", read_back: bool = True) -> FrameResult:
        """One frame at scene time t. read_back=False skips the image read-back and upsample (timing)."""
        ctx, a, tier = self.ctx, self.arena, self.tier
        view, proj, eye = self.camera_matrices(camera)
        view_proj = proj @ view
        inst, tints = a.units_at(t)
        if self.skinned is None:
            self.inst_vbo.write(inst.tobytes())
            self.tint_vbo.write(tints.tobytes())
            uploaded = inst.nbytes + tints.nbytes
        else:
            # the frame's only upload: one vec4 per unit, its w the animation U (clip start + time)
            uploaded = self.crowd_lit.update(self.skinned.instances(inst, t, a.unit_phases(), clip=None))
        lights = a.lights_at(t)
        passes: list[PassStats] = []
        self._pending.clear()
        lights_per_tile = 0.0
        k = tier.point_lights
        if k:
            if self.light_culling:
                mask = cull_tiles(lights[0][:k], lights[1][:k], view, proj, self.render_size, TILE_SIZE)
                bits = mask.bitmask_u8()
                lights_per_tile = mask.lights_per_tile()
            else:
                tw, th = self.mask_tex.size
                bits = np.full((th, tw), (1 << k) - 1, np.uint8)
                lights_per_tile = float(k)
            self.mask_tex.write(np.ascontiguousarray(bits).tobytes())
            uploaded += bits.nbytes
        gpu_time = ExitStack()  # the frame's GPU work: every pass and the MSAA resolve, closed below
        timer = gpu_time.enter_context(self._timer())
        ctx.enable(moderngl.DEPTH_TEST | moderngl.CULL_FACE)
        ctx.disable(moderngl.BLEND)
        shadow_vp = None
        shadow_bytes = 0
        if tier.dynamic_shadows:
            shadow_vp = self.sun_matrices()
            n = tier.shadow_map
            self.shadow_fbo.use()
            self.shadow_fbo.clear(depth=1.0)
            ctx.polygon_offset = (2.0, 4.0)
            if self.skinned is None:
                self.depth_prog["uLightViewProj"].write(gl_bytes(shadow_vp))  # type: ignore[union-attr]
                draw_shadow = partial(self.depth_vao.render, moderngl.TRIANGLES, instances=a.units)
            else:
                draw_shadow = partial(self.crowd_shadow.render, shadow_vp)
            sp = self._draw("shadow", draw_shadow, self.unit_vertices, a.units, self.depth_fcost,
                            self.depth_vcost, "fixed", n * n, 0.0)
            shadow_bytes = n * n * 4
            sp.bytes_written = shadow_bytes
            passes.append(sp)
            ctx.polygon_offset = (0.0, 0.0)
        self.fbo.use()
        if self.srgb:
            ctx.enable_direct(GL_FRAMEBUFFER_SRGB)
        clear = a.look.clear_color
        if self.srgb:  # the sRGB framebuffer encodes the clear colour too
            clear = tuple(float(c) for c in textures.srgb_to_linear(np.asarray(clear)))
        self.fbo.clear(*clear, 1.0, depth=1.0)
        self.env.use(4)
        self.mask_tex.use(5)
        if tier.dynamic_shadows:
            self.shadow_tex.use(3)
        rw, rh = self.render_size
        screen = rw * rh
        env_bytes = _tex_bytes(self.env, faces=6) if tier.env_reflection else 0
        mask_bytes = self.mask_tex.size[0] * self.mask_tex.size[1] if k else 0
        if self.skinned is None:
            draw_units = partial(self.units_vao.render, moderngl.TRIANGLES, instances=a.units)
        else:
            draw_units = partial(self.crowd_lit.render, view_proj)
        for name, draw, verts, inst_count, prog, texs, vc, fc, lm in (
            ("units", draw_units, self.unit_vertices, a.units, self.units_prog, self.units_tex,
             self.units_vcost, self.units_fcost, self.lightmap),
            ("props", partial(self.props_vao.render, moderngl.TRIANGLES), self.props_mesh.vertex_count, 1,
             self.props_prog, self.props_tex, self.props_vcost, self.props_fcost, self.props_lightmap),
            ("floor", partial(self.floor_vao.render, moderngl.TRIANGLES), self.floor_mesh.vertex_count, 1,
             self.floor_prog, self.floor_tex, self.floor_vcost, self.floor_fcost, self.lightmap),
        ):
            texs[0].use(0)
            texs[1].use(1)
            lm.use(2)  # the static shadow: the floor's lightmap (floor, units) or the props' atlas
            self._set_common(prog, view_proj, eye, shadow_vp, lights)
            read = _tex_bytes(texs[0]) + _tex_bytes(texs[1]) + env_bytes + mask_bytes
            read += lm.size[0] * lm.size[1] * 4
            if tier.dynamic_shadows:
                read += shadow_bytes
            passes.append(self._draw(name, draw, verts, inst_count, fc, vc, "screen", screen, lights_per_tile))
            passes[-1].bytes_read = read  # at most: capped by what the fragments fetch in _collect
        if self.vfx_count:
            passes.append(self._vfx_pass(view, view_proj, t, screen))
            uploaded += 20 * self.vfx_count  # centre + size and phase per effect
        if self.resolve_fbo is not self.fbo:
            ctx.copy_framebuffer(self.resolve_fbo, self.fbo)  # the MSAA resolve
        gpu_time.close()
        if self.srgb:
            ctx.disable_direct(GL_FRAMEBUFFER_SRGB)
        ctx.finish()
        self._collect(passes, screen)  # the passes' queries, now that the timer is closed and the frame done
        # moderngl reads GL_TIME_ELAPSED as 32 bits of ns: all ones is no reading (or over 4.29 s)
        gpu_ms = None if timer.elapsed >= 0xFFFFFFFF else timer.elapsed / 1e6
        frame = FrameResult(image=np.zeros((0, 0, 3), np.uint8), render_size=self.render_size, passes=passes,
                            lights_per_tile=lights_per_tile, variant=dict(self.defines),
                            bytes_uploaded=uploaded, unit_model=self.unit_model, op_counts=self.op_counts,
                            gpu_ms=gpu_ms)
        if not read_back:
            return frame
        t0 = time.perf_counter()
        raw = np.frombuffer(self.color.read(), np.uint8).reshape(rh, rw, 4)[::-1, :, :3]
        if (rw, rh) != self.size:
            raw = np.asarray(Image.fromarray(raw).resize(self.size, Image.Resampling.BILINEAR))
        frame.image = np.ascontiguousarray(raw)
        frame.readback_ms = (time.perf_counter() - t0) * 1e3
        return frame
