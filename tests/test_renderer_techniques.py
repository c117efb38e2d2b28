"""Each shading technique's .glsl function on a real GL context against a numpy evaluation of its formula."""

from __future__ import annotations

import re
from pathlib import Path

import moderngl
import numpy as np
import pytest

from renderer.light_culling import cull_tiles
from renderer.shader_source import ShaderSourceError, assemble
from renderer.source_estimate import estimate_stage
from renderer.tiers import get_tier, load_tiers
from renderer.variants import tier_programs

from .gl_helpers import run_fragment


def _grid(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """(len(b), len(a), 4) inputs with x = a along columns, y = b along rows."""
    x, y = np.meshgrid(a, b)
    return np.stack([x, y, np.zeros_like(x), np.zeros_like(x)], axis=-1).astype("f4")


def test_normalized_blinn_phong_lobe_matches_numpy(gl: moderngl.Context) -> None:
    ndoth = np.linspace(0.0, 1.0, 64)
    rough = np.linspace(0.05, 1.0, 16)
    # the lobe takes 1 - N.H (its caller's |N x H|^2 form keeps fp16's precision near the peak)
    out = run_fragment(gl, "result = vec4(normalizedBlinnPhong(1.0 - x.x, x.y));", _grid(ndoth, rough),
                       includes=("blinn_phong.glsl",))[..., 0]
    # Mesa lowers mediump to IEEE half floats here, as a phone GPU does: the exponent n is mediump, the
    # lobe highp. 4 % covers n's half-precision exp2 (llvmpipe's polynomial puts n off by about 1 in
    # 400, which the far tail, N.H^n below 1 % of the peak, raises to a few per cent)
    r16 = rough.astype(np.float16).astype(np.float64)[:, None]
    n = np.exp2(9.0 * (1.0 - r16)).astype(np.float16).astype(np.float64)
    expect = (1.04 - r16) * (n + 8.0) * 0.125 * np.power(ndoth[None, :], n)
    assert np.all(np.abs(out - expect) <= 4e-2 * np.abs(expect) + 1e-5)
    # against the exact formula: within 1 % where the lobe carries energy (above a tenth of its peak)
    exact = (1.04 - rough[:, None]) * (np.power(512.0, 1 - rough)[:, None] + 8) / 8 * np.power(
        ndoth[None, :], np.power(512.0, 1 - rough)[:, None])
    strong = exact > 0.1 * exact[:, -1:]
    assert np.all(np.abs(out - exact)[strong] <= 0.01 * exact[strong])
    # the normalisation makes the peak grow with smoothness: (1.04 - r) (n + 8) / 8 at N.H = 1
    peak = out[:, -1]
    assert np.all(np.diff(peak) < 0) and peak[0] > 40 and abs(peak[-1] - 0.04 * 9 / 8) < 1e-3


def test_ggx_reference_matches_numpy(gl: moderngl.Context) -> None:
    ndoth = np.linspace(0.5, 1.0, 32)
    rough = np.linspace(0.1, 0.9, 8)
    body = "result = vec4(ggxSpecular(1.0 - x.x * x.x, 0.8, 0.7, x.y));"
    out = run_fragment(gl, body, _grid(ndoth, rough), includes=("ggx.glsl",))[..., 0]
    h, r = ndoth[None, :], rough[:, None]
    n = 2.0 ** (9 * (1 - r))
    a2 = 2.0 / (n + 2.0)
    d = a2 / (np.pi * (h * h * (a2 - 1) + 1) ** 2)
    v = 0.5 / (0.8 * np.sqrt(0.49 * (1 - a2) + a2) + 0.7 * np.sqrt(0.64 * (1 - a2) + a2))
    # the talk's (1.04 - roughness), as on the Blinn-Phong path; Fresnel is the caller's (surface.glsl)
    np.testing.assert_allclose(out, (1.04 - r) * np.pi * d * v, rtol=2e-3)


def test_fresnel_stays_finite_when_rounding_pushes_v_dot_h_above_one(gl: moderngl.Context) -> None:
    # mediump N and V made V.H = 1.0005 on llvmpipe: pow(1 - V.H, 5) of a negative base was NaN and
    # showed as black and white speckles in the GGX frame before the clamp
    body = "result = vec4(fresnel(vec3(0.04), x.y), 0.0);"
    out = run_fragment(gl, body, _grid(np.array([0.0]), np.array([1.0, 1.0005, 1.002])),
                       includes=("blinn_phong.glsl", "surface.glsl"),
                       defines={"FRESNEL": 1, "SHADING_GGX": 0, "SPECULAR": 0})
    assert np.isfinite(out).all()
    np.testing.assert_allclose(out[..., :3], 0.04, atol=1e-4)


def _srgb_decode(c: np.ndarray) -> np.ndarray:
    return np.where(c <= 0.04045, c / 12.92, ((c + 0.055) / 1.055) ** 2.4)


def _srgb_encode(c: np.ndarray) -> np.ndarray:
    return np.where(c <= 0.0031308, c * 12.92, 1.055 * c ** (1 / 2.4) - 0.055)


@pytest.mark.parametrize("mode", [0, 1, 2, 3, 4])
def test_gamma_modes_decode_and_encode(gl: moderngl.Context, mode: int) -> None:
    c = np.linspace(0.0, 1.0, 33)
    body = "result = vec4(decodeColor(x.xxx).x, encodeColor(x.xxx).x, 0.0, 0.0);"
    out = run_fragment(gl, body, _grid(c, np.zeros(1)), includes=("gamma.glsl",), defines={"GAMMA_MODE": mode})
    dec, enc = out[0, :, 0], out[0, :, 1]
    want_dec = {1: c * c, 2: c * c, 4: _srgb_decode(c)}.get(mode, c)
    # 1 (the default gamma-2.0): sqrt, the exact inverse of c*c; 2: the talk's literal pow(c, 1/2.2)
    want_enc = {0: c, 1: np.sqrt(c), 2: c ** (1 / 2.2), 3: c, 4: _srgb_encode(c)}[mode]
    np.testing.assert_allclose(dec, want_dec, atol=2e-3)  # mediump (half floats) and llvmpipe's pow
    np.testing.assert_allclose(enc, want_enc, atol=2e-3)


def test_rim_light_is_pow_one_minus_ndotv(gl: moderngl.Context) -> None:
    ndotv = np.linspace(0.0, 0.99, 50)
    out = run_fragment(gl, "result = vec4(rimLight(x.x), 0.0);", _grid(ndotv, np.zeros(1)),
                       includes=("rim.glsl",), uniforms={"uRimPower": 3.0, "uRimColor": (0.5, 0.25, 1.0)})
    expect = (1 - ndotv)[:, None] ** 3 * np.array([0.5, 0.25, 1.0])
    np.testing.assert_allclose(out[0, :, :3], expect, rtol=5e-3, atol=1e-5)


def test_shadow_combine_four_corners(gl: moderngl.Context) -> None:
    # x = lightmap.a (static visibility), y = dynamic shadow; N.L = 1; albedo * lightmap.rgb = 0.5
    inputs = _grid(np.array([0.0, 1.0]), np.array([0.0, 1.0]))
    body = ("result = vec4(combineShadows(vec3(1.0), vec4(vec3(0.5), x.x), 1.0, x.y, "
            "vec3(1.2, 1.1, 1.0), vec3(0.2, 0.25, 0.4)), 0.0);")
    out = run_fragment(gl, body, inputs, includes=("shadow_combine.glsl",))[..., :3]
    light, shadow = 0.5 * np.array([1.2, 1.1, 1.0]), 0.5 * np.array([0.2, 0.25, 0.4])
    # mediump runs as half floats on llvmpipe: 1e-3 covers their rounding of these colours
    np.testing.assert_allclose(out[1, 1], light, atol=1e-3)  # lit by both: lightColor
    np.testing.assert_allclose(out[0, 1], shadow, atol=1e-3)  # static shadow only
    np.testing.assert_allclose(out[1, 0], shadow, atol=1e-3)  # unit's shadow only
    np.testing.assert_array_equal(out[0, 0], out[0, 1])  # both: not darker than either (the min)
    np.testing.assert_array_equal(out[0, 0], out[1, 0])
    # and the min() keeps a partial dynamic shadow from compounding with N.L
    body2 = ("result = vec4(combineShadows(vec3(1.0), vec4(1.0, 1.0, 1.0, 1.0), 0.5, 0.5, vec3(1.0), "
             "vec3(0.0)), 0.0);")
    half = run_fragment(gl, body2, _grid(np.zeros(1), np.zeros(1)), includes=("shadow_combine.glsl",))
    assert abs(half[0, 0, 0] - 0.5) < 1e-3  # min(0.5, 0.5), not 0.25


def _shadow_texture(gl: moderngl.Context, pcf: bool) -> moderngl.Texture:
    """A 16x16 depth map with an edge between texel columns 7 and 8: depth 0.2 left (casters), 1 right."""
    depth = np.ones((16, 16), "f4")
    depth[:, :8] = 0.2
    tex = gl.depth_texture((16, 16), depth.tobytes())
    tex.compare_func = "<="
    f = moderngl.LINEAR if pcf else moderngl.NEAREST
    tex.filter = (f, f)
    tex.repeat_x = tex.repeat_y = False
    return tex


@pytest.mark.parametrize("pcf", [False, True])
def test_pcf_gives_intermediate_values_across_a_shadow_edge_and_one_tap_does_not(gl: moderngl.Context,
                                                                                 pcf: bool) -> None:
    u = np.linspace(0.3, 0.7, 81)  # across the edge at u = 0.5
    prelude = ""
    body = "result = vec4(dynamicShadow(vec4(x.x, 0.5, 0.5, 1.0)));"
    tex = _shadow_texture(gl, pcf)
    try:
        out = run_fragment(gl, body, _grid(u, np.zeros(1)), includes=("shadow_map.glsl",), prelude=prelude,
                           bind={"uShadowMap": tex})[0, :, 0]
    finally:
        tex.release()
    assert out[0] == 0.0 and out[-1] == 1.0  # in shadow left, lit right
    between = out[(out > 0.01) & (out < 0.99)]
    if pcf:
        # 2x2 bilinear-weighted comparisons ramp over one texel (u within half a texel of the edge)
        assert len(between) >= 3
        assert np.all(np.diff(out) >= -1e-6)
        ramp = u[(out > 0.01) & (out < 0.99)]
        assert ramp.min() >= 0.5 - 1 / 16 and ramp.max() <= 0.5 + 1 / 16
    else:
        assert len(between) == 0 and set(np.unique(out)) <= {0.0, 1.0}


def test_environment_reflection_blurs_with_roughness(gl: moderngl.Context) -> None:
    from renderer.scene import load_arena
    from renderer.textures import environment_faces

    faces = environment_faces(load_arena().sun.dir)
    size = faces[0].shape[0]
    env = gl.texture_cube((size, size), 4, b"".join(f.tobytes() for f in faces))
    env.build_mipmaps()
    env.filter = (moderngl.LINEAR_MIPMAP_LINEAR, moderngl.LINEAR)
    # directions sweeping across the horizon (sky above, ground below): a sharp edge at roughness 0
    elev = np.linspace(-0.4, 0.4, 64)
    body = ("highp vec3 R = normalize(vec3(1.0, x.x, 0.3)); "
            "result = vec4(environmentLight(R, x.y), 0.0);")
    try:
        out = run_fragment(gl, body, _grid(elev, np.array([0.0, 0.5, 1.0])),
                           includes=("gamma.glsl", "environment.glsl"),
                           defines={"GAMMA_MODE": 1, "ENV_MAX_LOD": 6.0},
                           bind={"uEnvMap": env}, uniforms={"uEnvIntensity": 1.0})
    finally:
        env.release()
    lum = out[..., :3].sum(axis=-1)
    # a sharp horizon at roughness 0 (a big step between neighbouring directions), smoothed as the
    # mip level grows with roughness
    steps = np.abs(np.diff(lum, axis=1)).max(axis=1)
    assert steps[0] > 1.5 * steps[1] > 1.5 * 1.5 * steps[2] * 0.9
    assert lum[0].max() > 0.2


def test_every_tier_variant_is_an_es3_shader_within_es3(gl: moderngl.Context) -> None:
    # beyond ES 3.0: SSBOs, images, compute and geometry stages
    forbidden = re.compile(r"\bbuffer\s+\w+\s*\{|\bimage2D\b|imageStore|gl_GlobalInvocationID|EmitVertex|"
                           r"local_size_x|std430")
    for tier in load_tiers().tiers:
        for ggx in (False, True):
            for v in tier_programs(tier, ggx):
                vsrc, fsrc = assemble(v.vertex, v.defines), assemble(v.fragment, v.defines)
                for src in (vsrc, fsrc):
                    assert src.startswith("#version 300 es\n")
                    code = re.sub(r"//[^\n]*", "", src)
                    assert not forbidden.search(code)
                    assert "precision " in src
                gl.program(vertex_shader=vsrc, fragment_shader=fsrc).release()
    assert gl.error == "GL_NO_ERROR"


def test_shader_source_errors_are_clear() -> None:
    with pytest.raises(ShaderSourceError, match="not found"):
        assemble("nope.glsl")


def test_known_small_shaders_give_known_counts() -> None:
    src = """#version 300 es
precision mediump float;
uniform sampler2D a;
uniform sampler2D b;
in highp vec2 uv;
out vec4 o;
void main() {
    mediump vec4 x = texture(a, uv);
    mediump vec4 y = texture(b, uv * 2.0);
    highp float h = uv.x * uv.y + 1.0;
    o = x * y + vec4(h);
}
"""
    c = estimate_stage(src)
    assert c.tex == 2
    # uv * 2.0 (vec4 statement: 4), x * y + ... (2 ops x 4), h = ... (2 scalar highp ops)
    assert c.alu == 4 + 8 + 2
    assert c.relaxed == 12  # the mediump statements, not the highp one


def test_point_light_loop_is_scaled_by_lights_per_tile() -> None:
    d = get_tier("ultra").defines()
    c = estimate_stage(assemble("floor.frag.glsl", {**d, "LIGHTMAP": 1}))
    assert c.loop_alu > 30 and c.alu_with_loop(4.0) == c.alu + 3 * c.loop_alu
    none = estimate_stage(assemble("floor.frag.glsl", {**d, "POINT_LIGHTS": 0, "LIGHTMAP": 1}))
    assert none.loop_alu == 0 and none.alu < c.alu


def test_tile_culling_loses_no_light_in_the_rendered_frame(gl: moderngl.Context) -> None:
    """End to end: the frame with the CPU tile masks equals the frame with every light in every tile."""
    from renderer.arena_renderer import ArenaRenderer

    tier = get_tier("ultra")
    for camera, t in (("battle", 1.0), ("close", 4.0), ("flank", 2.5)):
        frames = []
        for culling in (True, False):
            r = ArenaRenderer(gl, tier, (320, 180), light_culling=culling)
            try:
                frames.append(r.render(t, camera))
            finally:
                r.release()
        culled, full = frames
        diff = np.abs(culled.image.astype(int) - full.image.astype(int))
        assert diff.max() <= 1, (camera, diff.max())  # identical up to float reassociation
        assert culled.lights_per_tile < full.lights_per_tile


def test_cull_tiles_mask_matches_the_uploaded_bit_layout() -> None:
    from renderer.camera import look_at, perspective

    view = look_at(np.array([0.0, 20.0, 15.0]), np.zeros(3))
    proj = perspective(50.0, 16 / 9, 0.3, 120.0)
    m = cull_tiles(np.array([[0.0, 1.0, 0.0], [30.0, 1.0, -80.0]]), np.array([3.0, 1.0]), view, proj,
                   (640, 360), 64)
    bits = m.bitmask_u8()
    assert bits.shape == (6, 10)
    assert np.array_equal((bits & 1) != 0, m.mask[..., 0]) and np.array_equal((bits & 2) != 0, m.mask[..., 1])
    assert m.mask[..., 0].any()


def test_lightmap_bake_static_shadow_and_disk_cache(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    from renderer import lightmap
    from renderer.scene import load_arena

    arena = load_arena()
    lm = lightmap.bake_lightmap(arena)
    a = lm[..., 3]
    assert a.min() == 0.0 and a.max() == 1.0 and 0.8 < a.mean() < 1.0  # props cast baked shadows
    # the texel under the middle of a pillar is shadowed; one far from every prop is lit
    size, extent = arena.floor.lightmap_size, arena.floor.size
    texel = lambda x, z: (int((z / extent + 0.5) * size), int((x / extent + 0.5) * size))  # noqa: E731
    assert a[texel(-9.0, -9.0)] == 0.0 and a[texel(25.0, -25.0)] == 1.0
    # the shadow falls away from the sun: beside a pillar, on the side opposite the sun
    sun = arena.sun.dir
    away = np.array([-9.0, -9.0]) - 2.0 * sun[[0, 2]] / np.linalg.norm(sun[[0, 2]])
    toward = np.array([-9.0, -9.0]) + 2.0 * sun[[0, 2]] / np.linalg.norm(sun[[0, 2]])
    assert a[texel(*away)] < 0.5 < a[texel(*toward)]
    monkeypatch.setenv("FIDELITY_LIGHTMAP_CACHE", str(tmp_path))
    lightmap._rgba8_cached.cache_clear()
    first = lightmap.lightmap_rgba8(arena)
    assert len(list(tmp_path.glob("*.bin"))) == 1
    lightmap._rgba8_cached.cache_clear()
    assert lightmap.lightmap_rgba8(arena) == first
    lightmap._rgba8_cached.cache_clear()
