"""What a mobile GPU would show (issue 18): fp16 highlight banding, texture formats GLES 3.0 can filter,
baked shadows on units and props, Fresnel, the gamma-2.0 encode. Each on a real GL context, where Mesa
runs mediump as IEEE half floats like a phone GPU."""

from __future__ import annotations

from collections import Counter
from collections.abc import Iterator
from contextlib import contextmanager

import moderngl
import numpy as np
import pytest

from .gl_helpers import run_fragment

# a floor patch lit by the arena's sun (renderer/arena.toml) with its mirror point in view: N = +y, an
# eye 14 m up (not one of the arena's cameras: the lobe is evaluated along a line, not in a frame)
_SUN = np.array([0.42, 0.78, 0.46]) / np.linalg.norm([0.42, 0.78, 0.46])
_EYE = np.array([0.0, 14.0, 12.0])


def _highlight_line(n: int = 1024) -> tuple[np.ndarray, np.ndarray]:
    """Floor points along a line through the sun's mirror point, and the exact (float64) lobe there."""
    # the mirror point: where the reflection of the sun reaches the eye (H = N)
    r = _SUN * np.array([-1.0, 1.0, -1.0])  # reflect(-L, N) for N = +y
    mirror = _EYE - r * (_EYE[1] / r[1])
    t = np.linspace(-9.0, 9.0, n)  # metres: the lobe falls to a few % of its peak at either end
    pts = np.stack([mirror[0] + t, np.zeros(n), mirror[2] + 0.3 * t], axis=-1)
    return pts, t


def _lobe_exact(pts: np.ndarray, roughness: float) -> np.ndarray:
    v = _EYE - pts
    v /= np.linalg.norm(v, axis=-1, keepdims=True)
    h = v + _SUN
    h /= np.linalg.norm(h, axis=-1, keepdims=True)
    n = 2.0 ** (9.0 * (1.0 - roughness))
    return (1.04 - roughness) * (n + 8.0) / 8.0 * np.maximum(h[:, 1], 0.0) ** n


def test_glossy_highlight_has_smooth_levels_in_fp16_not_bands(gl: moderngl.Context) -> None:
    """The floor's wet patches (roughness 0.08) through the production specular path: mediump N, V
    and H as the lit passes have them. The lobe's argument must keep its precision: in fp16 N.H rounds
    to 1 in steps of 2^-11, which pow(N.H, 310) turns into a handful of 14 % rings."""
    roughness = 0.08
    pts, _ = _highlight_line()
    inputs = np.zeros((1, len(pts), 4), "f4")
    inputs[0, :, :3] = pts
    body = """
    mediump vec3 N = vec3(0.0, 1.0, 0.0);
    mediump vec3 V = normalize(uEye - x.xyz);
    Surface s = makeSurface(vec3(1.0), vec3(uRough, 0.0, 0.0), N, V);
    result = vec4(specularTerm(s, uSun) / s.specColor, 0.0);
    """
    prelude = "uniform highp vec3 uEye; uniform mediump vec3 uSun; uniform mediump float uRough;"
    out = run_fragment(gl, body, inputs, includes=("blinn_phong.glsl", "surface.glsl"), prelude=prelude,
                       defines={"SPECULAR": 1, "SHADING_GGX": 0, "FRESNEL": 0},
                       uniforms={"uEye": tuple(_EYE), "uSun": tuple(_SUN), "uRough": roughness})[0, :, 0]
    exact = _lobe_exact(pts, roughness)
    lit = exact > 0.02 * exact.max()  # the visible highlight
    assert lit.sum() > 200
    levels = len(np.unique(out[lit]))
    exact_levels = len(np.unique(exact[lit].astype(np.float32)))
    print(f"highlight levels: {levels} in fp16 vs {exact_levels} exact, over {int(lit.sum())} pixels")
    assert levels >= 0.5 * exact_levels
    # and no step between neighbouring pixels is a visible ring: within 2 % of the peak
    assert np.abs(np.diff(out[lit])).max() <= 0.02 * exact.max()
    np.testing.assert_allclose(out[lit], exact[lit], rtol=0.03, atol=0.005 * exact.max())


def test_glossy_highlight_on_a_curved_surface_has_no_speckle(gl: moderngl.Context) -> None:
    """On units and props the normal is interpolated and normalised in mediump, so |N| is 1 only to
    fp16's 2^-11. A lobe argument 1 - N.H taken in highp from that N (H and N.H highp, the rest as is)
    passes the flat floor's test above but is off by up to 22 % of the peak here, in pixel-to-pixel
    speckle: 1 - N.H ~ 1e-3 at the peak, and |N| - 1 is as large. |N x H|^2 scales with |N|^2
    instead, a relative error of 1e-3 of a small number (surface.glsl)."""
    rough = 0.08
    n = 2.0 ** (9.0 * (1.0 - rough))
    v = np.array([-0.3, 0.6, -0.74]) / np.linalg.norm([-0.3, 0.6, -0.74])
    h = (v + _SUN) / np.linalg.norm(v + _SUN)
    a = np.cross(h, [0.0, 0.0, 1.0])
    a /= np.linalg.norm(a)
    t = np.linspace(-0.25, 0.25, 2048)  # the normal sweeps 0.5 rad through H, as over a curved mirror
    n_raw = 0.8 * (h[None] * np.cos(t)[:, None] + a[None] * np.sin(t)[:, None])  # interpolated: not unit
    n_unit = n_raw / np.linalg.norm(n_raw, axis=-1, keepdims=True)
    exact = (1.04 - rough) * (n + 8.0) / 8.0 * np.maximum(n_unit @ h, 0.0) ** n
    inputs = np.zeros((1, len(t), 4), "f4")
    inputs[0, :, :3] = n_raw
    body = """
    mediump vec3 interpolated = x.xyz;
    mediump vec3 N = normalize(interpolated);
    Surface s = makeSurface(vec3(1.0), vec3(uRough, 0.0, 0.0), N, uV);
    result = vec4(specularTerm(s, uSun) / s.specColor, 0.0);
    """
    prelude = "uniform mediump vec3 uV; uniform mediump vec3 uSun; uniform mediump float uRough;"
    out = run_fragment(gl, body, inputs, includes=("blinn_phong.glsl", "surface.glsl"), prelude=prelude,
                       defines={"SPECULAR": 1, "SHADING_GGX": 0, "FRESNEL": 0},
                       uniforms={"uV": tuple(v), "uSun": tuple(_SUN), "uRough": rough})[0, :, 0]
    lit = exact > 0.02 * exact.max()
    assert lit.sum() > 500
    err = np.abs(out[lit] - exact[lit]).max() / exact.max()
    speckle = np.abs(np.diff(out[lit], 2)).max() / exact.max()  # a smooth lobe's is ~0 at this sampling
    print(f"curved highlight: max error {err:.4f}, max second difference {speckle:.4f} of the peak")
    assert err < 0.01 and speckle < 0.01


def test_the_glint_camera_holds_the_floors_sun_highlight(gl: moderngl.Context) -> None:
    """The contact sheet could not show banding: no camera of the arena saw the sun's reflection on the
    floor (at the battle view's mirror point the lobe is 2.9e-3 of its peak). The `glint` camera, which
    the contact sheet shows, looks at the sun's mirror point on a wet patch: the specular there is most
    of the pixel, over a highlight of several percent of the frame."""
    from renderer.arena_renderer import ArenaRenderer
    from renderer.contact_sheet import GLINT_CAMERA
    from renderer.scene import load_arena
    from renderer.textures import floor_textures
    from renderer.tiers import get_tier

    arena = load_arena()
    eye = np.asarray(arena.camera(GLINT_CAMERA).eye, float)
    r_sun = arena.sun.dir * np.array([-1.0, 1.0, -1.0])  # the sun's ray reflected by the floor
    mirror = eye - r_sun * (eye[1] / r_sun[1])
    _, material = floor_textures(arena.seed)
    f, size = arena.floor, material.shape[0]
    u, v = ((mirror[[0, 2]] / f.size + 0.5) * f.uv_repeat) % 1.0  # geometry.plane's uv
    assert material[int(v * size), int(u * size), 0] / 255.0 < 0.15  # a wet patch (roughness 0.08..)
    w, h = 320, 180
    frames = {}
    for specular in (True, False):
        tier = get_tier("ultra").model_copy(update={"msaa": 1, "specular": specular})
        r = ArenaRenderer(gl, tier, (w, h))
        try:
            view, proj, _ = r.camera_matrices(GLINT_CAMERA)
            frames[specular] = r.render(1.0, GLINT_CAMERA).image.astype(int)
        finally:
            r.release()
    clip = proj @ view @ np.array([*mirror, 1.0])
    ndc = clip[:2] / clip[3]
    assert np.abs(ndc).max() < 0.8  # in the frame, clear of its edges
    x, y = int((ndc[0] + 1) / 2 * w), int((1 - ndc[1]) / 2 * h)
    highlight = (frames[True] - frames[False]).max(axis=-1)
    assert highlight[y - 1 : y + 2, x - 1 : x + 2].min() > 100
    assert (highlight > 40).mean() > 0.02


def _frame(gl: moderngl.Context, tier, arena, lightmap_alpha: int | None = None) -> np.ndarray:
    from renderer.arena_renderer import ArenaRenderer

    r = ArenaRenderer(gl, tier, (320, 180), arena=arena)
    try:
        if lightmap_alpha is not None:  # every texel of both lightmaps says "in a static shadow" (or lit)
            for tex in (r.lightmap, r.props_lightmap):
                data = np.frombuffer(tex.read(), np.uint8).reshape(-1, 4).copy()
                data[:, 3] = lightmap_alpha
                tex.write(data.tobytes())
        return r.render(2.0, "close").image.astype(int)
    finally:
        r.release()


def test_units_and_props_receive_the_baked_static_shadow(gl: moderngl.Context) -> None:
    """Before, only the floor combined the lightmap: a unit standing in a baked shadow was drawn fully
    sunlit. Now units read the floor's sun visibility under their vertices and props their own atlas,
    so a lightmap that says "shadow everywhere" darkens them too, to the same shadowColor."""
    from renderer.scene import load_arena
    from renderer.tiers import get_tier

    # no dynamic shadow map (the static shadow alone), rigid units so the test is quick
    tier = get_tier("low").model_copy(update={"skinning": "rigid", "point_lights": 0})
    arena = load_arena()
    lit = _frame(gl, tier, arena, lightmap_alpha=255)
    shadowed = _frame(gl, tier, arena, lightmap_alpha=0)
    no_units = _frame(gl, tier, arena.model_copy(update={"units": 0}), lightmap_alpha=255)
    units = np.abs(lit - no_units).sum(axis=-1) > 30  # where units cover the floor
    assert units.sum() > 500
    unit_drop = (lit - shadowed).sum(axis=-1)[units]
    assert np.median(unit_drop) > 30  # the sunlit side of a unit goes to the shadow colour
    from renderer.lightmap import props_atlas

    size, atlas = props_atlas(arena)
    a = np.frombuffer(atlas, np.uint8).reshape(size, size, 4)[..., 3]
    # faces toward the sun are lit unless another prop shadows them; faces away never are; some are
    # partly shadowed (the pillars' and the crates' shadows on their neighbours)
    assert a.min() == 0 and a.max() == 255 and ((a > 0) & (a < 255)).any()


_LIT_VS = """#version 300 es
precision highp float;
in vec2 aPos;
out highp vec3 vWorldPos;
out mediump vec3 vNormal;
out highp vec2 vUV;
out mediump vec3 vTint;
out highp vec4 vShadowCoord;
#if LIGHTMAP
out highp vec2 vLightmapUV;
#elif STATIC_SHADOW_VERTEX
out mediump vec4 vStaticLight;
uniform mediump vec4 uStaticLight;
#endif
void main() {
    vWorldPos = vec3(0.0);
    vNormal = vec3(0.0, 1.0, 0.0);
    vUV = vec2(0.5);
    vTint = vec3(1.0);
    vShadowCoord = vec4(0.5, 0.5, 0.5, 1.0);  // the 2x2 shadow map's centre: 2 of its 4 texels pass
#if LIGHTMAP
    vLightmapUV = vec2(0.5);
#elif STATIC_SHADOW_VERTEX
    vStaticLight = uStaticLight;
#endif
    gl_Position = vec4(aPos, 0.0, 1.0);
}
"""


def _sun_factor(gl: moderngl.Context, name: str, n_dot_l: float, half_shadow: bool,
                static_light: tuple[float, float, float, float] = (1.0, 1.0, 1.0, 1.0)) -> float:
    """One fragment of the pass's own fragment shader (the ultra variant: PCF on) with white albedo, no
    metal, sunColor 1 and shadowColor 0 and only the combine switched on: what it writes is the sun
    factor lightmap.rgb * lightmap.a * min(N.L, dynamic shadow)."""
    from renderer.shader_source import assemble
    from renderer.tiers import get_tier
    from renderer.variants import tier_programs

    v = next(p for p in tier_programs(get_tier("ultra")) if p.name == name)
    defines = {**v.defines, "SPECULAR": 0, "ENV_REFLECTION": 0, "RIM": 0, "POINT_LIGHTS": 0, "GAMMA_MODE": 0}
    vs = _LIT_VS.replace("precision highp float;", "precision highp float;\n" + "\n".join(
        f"#define {k} {defines.get(k, 0)}" for k in ("LIGHTMAP", "STATIC_SHADOW_VERTEX")), 1)
    prog = gl.program(vertex_shader=vs, fragment_shader=assemble(v.fragment, defines))
    white = gl.texture((1, 1), 4, bytes([255, 255, 255, 255]))
    material = gl.texture((1, 1), 4, bytes([255, 0, 0, 255]))  # rough, not metal, no reflection
    shadow = gl.depth_texture((2, 2), np.array([0, 0, 1, 1] if half_shadow else [1] * 4, "f4").tobytes())
    shadow.compare_func = "<="
    shadow.filter = (moderngl.LINEAR, moderngl.LINEAR)
    target = gl.texture((1, 1), 4, dtype="f4")
    fbo = gl.framebuffer([target])
    vbo = gl.buffer(np.array([-1, -1, 3, -1, -1, 3], "f4").tobytes())
    vao = gl.vertex_array(prog, [(vbo, "2f", "aPos")])
    sun = (float(np.sqrt(1 - n_dot_l ** 2)), n_dot_l, 0.0)
    values = {"uAlbedo": 0, "uMaterial": 1, "uLightmap": 0, "uShadowMap": 2, "uSunDir": sun,
              "uSunColor": (1.0, 1.0, 1.0), "uShadowColor": (0.0, 0.0, 0.0), "uCameraPos": (0.0, 5.0, 5.0),
              "uStaticLight": static_light}
    try:
        white.use(0)
        material.use(1)
        shadow.use(2)
        for key, value in values.items():
            if key in prog:
                prog[key].value = value  # type: ignore[union-attr]
        fbo.use()
        gl.disable(moderngl.DEPTH_TEST | moderngl.BLEND | moderngl.CULL_FACE)
        vao.render(moderngl.TRIANGLES)
        out = np.frombuffer(target.read(), "f4")
        assert gl.error == "GL_NO_ERROR"
        return float(out[0])
    finally:
        gl.detect_framebuffer(0).use()
        for obj in (vao, vbo, fbo, target, shadow, material, white, prog):
            obj.release()


@pytest.mark.parametrize("name", ["units", "props", "floor"])
def test_sun_term_takes_the_min_of_n_dot_l_and_the_dynamic_shadow(gl: moderngl.Context, name: str) -> None:
    """lit.frag.glsl multiplied N.L by the dynamic shadow where the floor takes their min: with both at
    0.5 a unit got a quarter of the sun and the floor half. Rendered through each pass's own fragment
    shader: N.L = 0.5 with the hardware PCF at 0.5 gives 0.5, as either alone does."""
    assert _sun_factor(gl, name, 1.0, False) == pytest.approx(1.0, abs=2e-3)
    assert _sun_factor(gl, name, 0.5, False) == pytest.approx(0.5, abs=2e-3)
    assert _sun_factor(gl, name, 1.0, True) == pytest.approx(0.5, abs=0.02)  # PCF: 2 of 4 texels pass
    assert _sun_factor(gl, name, 0.5, True) == pytest.approx(0.5, abs=0.02)  # the product gave 0.25


def test_units_take_the_floor_lightmaps_rgb_as_their_light(gl: moderngl.Context) -> None:
    """Units took the lightmap's RGB as 1 (vec4(1, 1, 1, vStaticSun)): their sky light did not fall near
    walls as the floor's does (down to 106/255). The vertex stage's whole lightmap read reaches the
    combine: RGB scales the light, A the sun."""
    assert _sun_factor(gl, "units", 1.0, False, (0.6, 0.6, 0.6, 1.0)) == pytest.approx(0.6, abs=2e-3)
    assert _sun_factor(gl, "units", 0.5, True, (0.6, 0.6, 0.6, 0.5)) == pytest.approx(0.15, abs=0.01)


def test_unit_static_light_is_read_where_the_sun_ray_meets_the_floor(gl: moderngl.Context) -> None:
    """static_shadow.glsl read the sun visibility straight below each vertex: a unit's head 1.8 m up
    was 1.4 m from where its sun ray meets the floor, so a unit beside a baked shadow's edge was lit
    where it should be shadowed. Now the read is at p.xz - p.y L.xz / L.y (and returns RGB and A),
    checked on a lightmap whose left half is in shadow with dim sky light."""
    from renderer.scene import load_arena

    from .gl_helpers import run_vertex

    size, extent = 64, 4.0  # texels over world x, z in [-4, 4]
    dark, lit = (106, 120, 140, 0), (250, 245, 240, 255)
    lm = np.zeros((size, size, 4), np.uint8)
    lm[:, : size // 2], lm[:, size // 2 :] = dark, lit  # columns are u, i.e. world x: x < 0 is shadowed
    tex = gl.texture((size, size), 4, lm.tobytes())
    tex.filter = (moderngl.LINEAR, moderngl.LINEAR)
    tex.repeat_x = tex.repeat_y = False
    sun = load_arena().sun.dir
    shear = np.array([sun[0], sun[2]]) / sun[1]
    rng = np.random.default_rng(3)
    p = np.stack([rng.uniform(-2.0, 3.5, 512), rng.uniform(0.0, 2.2, 512), rng.uniform(-1.5, 1.5, 512)], -1)
    p[:2] = [[0.5, 1.8, 0.5], [0.5, 0.0, 0.5]]  # straight below lit at both; the head's sun ray: shadow
    ground = p[:, [0, 2]] - shear * p[:, 1:2]
    p = p[np.abs(ground[:, 0]) > 0.2]  # clear of the edge's bilinear blend (a texel is 0.125 m)
    ground = p[:, [0, 2]] - shear * p[:, 1:2]
    inputs = np.zeros((1, len(p), 4), "f4")
    inputs[0, :, :3] = p
    try:
        out = run_vertex(gl, "result = staticLightAt(x.xyz);", inputs, includes=("static_shadow.glsl",),
                         bind={"uLightmap": tex},
                         uniforms={"uLightmapTransform": (0.5 / extent, 0.5 / extent, 0.5, 0.5),
                                   "uSunShear": tuple(float(v) for v in shear)})[0]
    finally:
        tex.release()
    want = np.where(ground[:, :1] < 0, np.array(dark), np.array(lit)) / 255.0
    np.testing.assert_allclose(out, want, atol=2e-3)
    assert out[0, 3] == pytest.approx(0.0, abs=2e-3) and out[1, 3] == pytest.approx(1.0, abs=2e-3)
    below = np.where(p[:, :1] < 0, 0.0, 1.0)[:, 0]  # the old read, straight below
    assert (below != want[:, 3]).sum() > 20  # the points where the two reads disagree are checked too


def _specular(gl: moderngl.Context, ggx: bool, fresnel: bool, v_dot_n: np.ndarray) -> np.ndarray:
    """specularTerm at the lobe's peak (H = N) for views at the given N.V, roughness 0.3, f0 = 0.04."""
    inputs = np.zeros((1, len(v_dot_n), 4), "f4")
    inputs[0, :, 0] = v_dot_n
    body = """
    mediump vec3 N = vec3(0.0, 0.0, 1.0);
    mediump vec3 V = vec3(sqrt(1.0 - x.x * x.x), 0.0, x.x);
    mediump vec3 L = vec3(-V.x, 0.0, V.z);  // mirror of V about N: H = N
    Surface s = makeSurface(vec3(0.0), vec3(0.3, 0.0, 1.0), N, V);
    result = vec4(specularTerm(s, L), 0.0);
    """
    includes = ("blinn_phong.glsl", *(("ggx.glsl",) if ggx else ()), "surface.glsl")
    return run_fragment(gl, body, inputs, includes=includes,
                        defines={"SPECULAR": 1, "SHADING_GGX": int(ggx), "FRESNEL": int(fresnel)})[0, :, 0]


def test_schlick_fresnel_on_specular_and_the_same_factors_on_the_ggx_reference(gl: moderngl.Context) -> None:
    cos = np.array([1.0, 0.7, 0.4, 0.15])  # V.H = N.V here
    schlick = 0.04 + 0.96 * (1 - cos) ** 5
    bp_off, bp_on = _specular(gl, False, False, cos), _specular(gl, False, True, cos)
    gg_off, gg_on = _specular(gl, True, False, cos), _specular(gl, True, True, cos)
    # Schlick multiplies the lobe: F / f0 grows toward grazing (11x at V.H = 0.15)
    np.testing.assert_allclose(bp_on / bp_off, schlick / 0.04, rtol=5e-3)
    np.testing.assert_allclose(gg_on / gg_off, schlick / 0.04, rtol=5e-3)
    # the GGX reference carries the same Fresnel and the same (1.04 - r): with the Fresnel switched
    # either way, GGX / Blinn-Phong is the lobes' ratio alone, the same number
    np.testing.assert_allclose(gg_on / bp_on, gg_off / bp_off, rtol=5e-3)


def test_environment_fresnel_rises_at_grazing_and_less_when_rough(gl: moderngl.Context) -> None:
    ndotv = np.array([1.0, 0.5, 0.1])
    inputs = np.zeros((2, 3, 4), "f4")
    inputs[..., 0] = ndotv
    inputs[0, :, 1], inputs[1, :, 1] = 0.1, 0.9  # roughness
    body = "result = vec4(fresnelEnvironment(vec3(0.04), x.x, x.y), 0.0);"
    out = run_fragment(gl, body, inputs, includes=("blinn_phong.glsl", "surface.glsl"),
                       defines={"FRESNEL": 1, "SHADING_GGX": 0, "SPECULAR": 1})[..., 0]
    m5 = (1 - ndotv) ** 5
    np.testing.assert_allclose(out[0], 0.04 + (0.9 - 0.04) * m5, atol=2e-3)
    np.testing.assert_allclose(out[1], 0.04 + (0.1 - 0.04) * m5, atol=2e-3)


def test_tier_knobs_of_the_mobile_review() -> None:
    """Fresnel where the tier affords the specular and rim (medium and up); every shadow map filtered,
    since the hardware 2x2 PCF is the same single fetch as one tap; gamma 2.0 encodes with sqrt."""
    from renderer.tiers import GAMMA_DEFINE, load_tiers

    for t in load_tiers().tiers:
        d = t.defines()
        assert d["FRESNEL"] == int(t.name in ("medium", "high", "ultra")), t.name
        if t.dynamic_shadows:
            assert t.shadow_pcf and d["SHADOW_PCF"] == 1, t.name
        if t.gamma == "gamma-2.0":
            assert d["GAMMA_MODE"] == GAMMA_DEFINE["gamma-2.0"] == 1  # gamma.glsl's sqrt encode


# format x filtered x use -> the extensions ES 3.0 needs for it (None: not legal at all)
ES3_RULES = [
    ("RGBA8", True, "sample", ()),
    ("SRGB8_ALPHA8", True, "sample", ()),
    ("SRGB8_ALPHA8", False, "render", ()),
    ("RGB8", True, "sample", ()),
    ("R8UI", False, "fetch", ()),
    ("R8UI", True, "fetch", None),  # an integer texture with LINEAR is incomplete: no extension helps
    ("RGBA16F", True, "sample", ()),
    ("RGBA16F", False, "render", ("GL_EXT_color_buffer_half_float",)),
    ("RGBA32F", False, "fetch", ()),
    ("RGBA32F", True, "sample", ("GL_OES_texture_float_linear",)),
    ("RGBA32F", True, "fetch", ("GL_OES_texture_float_linear",)),  # LINEAR makes it incomplete anyway
    ("DEPTH_COMPONENT24", True, "compare", ()),  # hardware PCF
    ("DEPTH_COMPONENT24", True, "sample", None),
    ("DEPTH_COMPONENT24", False, "depth", ()),
    ("RGBA8", False, "depth", None),
]


@pytest.mark.parametrize(("fmt", "filtered", "usage", "needs"), ES3_RULES)
def test_es3_format_rules(fmt: str, filtered: bool, usage: str, needs: tuple[str, ...] | None) -> None:
    from renderer.texture_formats import TextureFormatError, TextureUse, requirements

    use = TextureUse("t", fmt, filtered, usage)  # type: ignore[arg-type]
    if needs is None:
        with pytest.raises(TextureFormatError):
            requirements(use)
    else:
        assert requirements(use) == needs
    assert requirements(TextureUse("t", "RGBA8", True, "sample", anisotropic=True)) == (
        "GL_EXT_texture_filter_anisotropic",)


# a multisampled target: ES 3.0 multisamples renderbuffers (up to 4 samples everywhere); a
# multisampled texture is ES 3.1
MSAA_RULES = [
    ("SRGB8_ALPHA8", "render", 4, "renderbuffer", ()),
    ("RGBA8", "render", 4, "renderbuffer", ()),
    ("DEPTH_COMPONENT24", "depth", 4, "renderbuffer", ()),
    ("SRGB8_ALPHA8", "render", 4, "texture", ("OpenGL ES 3.1",)),
    ("DEPTH_COMPONENT24", "depth", 4, "texture", ("OpenGL ES 3.1",)),
    ("RGBA8", "render", 8, "renderbuffer", None),  # above what every ES 3.0 device has
    ("RGBA8", "sample", 4, "texture", None),  # a multisampled texture is never filtered-sampled
]


@pytest.mark.parametrize(("fmt", "usage", "samples", "storage", "needs"), MSAA_RULES)
def test_es3_multisample_rules(fmt: str, usage: str, samples: int, storage: str,
                               needs: tuple[str, ...] | None) -> None:
    from renderer.texture_formats import TextureFormatError, TextureUse, requirements

    use = TextureUse("t", fmt, False, usage, samples=samples, storage=storage)  # type: ignore[arg-type]
    if needs is None:
        with pytest.raises(TextureFormatError):
            requirements(use)
    else:
        assert requirements(use) == needs


# every texture and render target the arena creates, by name: (format, filtered, use[, samples,
# storage]). Anything else it creates, or any change of these, fails below until this table says it and
# ES 3.0 allows it.
ARENA_TEXTURES: dict[str, tuple[object, ...]] = {
    "floor albedo": ("RGBA8", True, "sample"), "floor material": ("RGBA8", True, "sample"),
    "props albedo": ("RGBA8", True, "sample"), "props material": ("RGBA8", True, "sample"),
    "units albedo": ("RGBA8", True, "sample"), "units material": ("RGBA8", True, "sample"),
    "floor lightmap": ("RGBA8", True, "sample"), "props lightmap": ("RGBA8", True, "sample"),
    "environment": ("RGBA8", True, "sample"), "tile light mask": ("R8UI", False, "fetch"),
    "shadow map": ("DEPTH_COMPONENT24", True, "compare"), "colour target": ("RGBA8", True, "render"),
    "vfx colour sheet": ("RGBA8", True, "sample"), "vfx motion sheet": ("RGB8", True, "sample"),
    # the animation bake: hardware-filtered DQ reads (the talk's "bilinear filtering" along time)
    "animation uSkin0": ("RGBA16F", True, "sample"), "animation uSkin1": ("RGBA16F", True, "sample"),
    "animation uSkin2": ("RGBA16F", True, "sample"),
    # the depth buffer, and ultra's 4x MSAA buffers (resolved into the colour target): renderbuffers,
    # the only multisampled storage of ES 3.0
    "depth target": ("DEPTH_COMPONENT24", False, "depth", 1, "renderbuffer"),
    "colour target (multisample)": ("RGBA8", False, "render", 4, "renderbuffer"),
    "depth target (multisample)": ("DEPTH_COMPONENT24", False, "depth", 4, "renderbuffer"),
}
_SRGB = {"floor albedo", "props albedo", "units albedo", "environment", "colour target", "vfx colour sheet",
         "colour target (multisample)"}


_CREATORS = ("texture", "texture_cube", "texture_array", "texture3d", "depth_texture", "renderbuffer",
             "depth_renderbuffer")


@contextmanager
def _counting_creations() -> Iterator[Counter[str]]:
    """Counts every texture and renderbuffer made through moderngl while the block runs."""
    created: Counter[str] = Counter()
    originals = {name: getattr(moderngl.Context, name) for name in _CREATORS}

    def counted(name: str):  # type: ignore[no-untyped-def]
        def make(self, *args, **kwargs):  # type: ignore[no-untyped-def]
            created[name] += 1
            return originals[name](self, *args, **kwargs)
        return make

    try:
        for name in _CREATORS:
            setattr(moderngl.Context, name, counted(name))
        yield created
    finally:
        for name, fn in originals.items():
            setattr(moderngl.Context, name, fn)


def test_every_texture_the_arena_creates_is_legal_in_es3(gl: moderngl.Context) -> None:
    """Table-driven: each tier's textures and render targets (and the sRGB and matrix-palette variants)
    are in the table above and legal in ES 3.0 core, save anisotropy, which names its extension and is
    only set where the context has it. Before, the crowd baked RGBA32F and sampled it with LINEAR
    filtering, and ultra-srgb multisampled a texture (ES 3.1) that no check saw."""
    from renderer.arena_renderer import ArenaRenderer
    from renderer.texture_formats import requirements
    from renderer.tiers import load_tiers

    tiers = list(load_tiers().tiers)
    ultra = tiers[-1]
    tiers += [ultra.model_copy(update={"gamma": "srgb", "name": "ultra-srgb"}),
              ultra.model_copy(update={"skinning": "matrix", "name": "ultra-matrix"})]
    seen: set[str] = set()
    for tier in tiers:
        with _counting_creations() as created:
            r = ArenaRenderer(gl, tier, (64, 36))
        try:
            uses = list(r.texture_uses)
        finally:
            r.release()
        # nothing is created without being recorded (the unchecked multisample texture was)
        assert sum(created.values()) == len(uses), (tier.name, dict(created), [u.name for u in uses])
        for use in uses:
            want = ARENA_TEXTURES.get(use.name)
            assert want is not None, f"{tier.name}: {use.name} is not in the table"
            fmt, filtered, usage, samples, storage = (*want, 1, "texture")[:5]
            if tier.gamma == "srgb" and use.name in _SRGB:
                fmt = "SRGB8_ALPHA8"
            assert (use.format, use.filtered, use.usage, use.samples, use.storage) == (
                fmt, filtered, usage, samples, storage), (tier.name, use)
            assert set(requirements(use)) <= {"GL_EXT_texture_filter_anisotropic"}, (tier.name, use)
            seen.add(use.name)
    assert seen == set(ARENA_TEXTURES)


def test_float32_animation_textures_need_the_filtering_extension(gl: moderngl.Context,
                                                                 monkeypatch: pytest.MonkeyPatch) -> None:
    from renderer import texture_formats
    from renderer.skinning import bake, gpu, models

    b = bake.bake(models.resolve("unit"), "dq", 15, half=False)
    # a context like a phone's without OES_texture_float_linear
    monkeypatch.setattr(texture_formats, "available_extensions", lambda ctx: frozenset())
    with pytest.raises(texture_formats.TextureFormatError, match="GL_OES_texture_float_linear"):
        gpu.BakeTextures(gl, b)
    monkeypatch.undo()
    ok = gpu.BakeTextures(gl, b)  # desktop GL filters 32-bit floats in core
    assert [u.format for u in ok.uses] == ["RGBA32F"] * len(b.textures)
    ok.release()


def test_animation_at_15_hz_is_what_the_tiers_can_afford_to_lose(gl: moderngl.Context) -> None:
    """The talk found 15 samples a second enough; high and ultra sampled at 30. Measured on the top tier:
    15 Hz against 30 Hz is far below what any tier's quality score resolves, so every tier bakes 15.
    The bound: the SSIM it loses is under a tenth of the smallest quality step between two tiers
    (0.028 today: 1 - SSIM must stay under 0.0028; the shared glTF rigs lose 0.0004, the generated
    ones, where the assets are absent, 0.0010), and PSNR over 42 dB."""
    from itertools import pairwise

    from contracts.workload import ARENA_WORKLOAD_FILE, load_workload
    from renderer.arena_renderer import ArenaRenderer
    from renderer.image_metrics import psnr, ssim
    from renderer.tiers import get_tier, load_tiers

    assert {t.anim_sample_rate for t in load_tiers().tiers} == {15}
    frames = []
    for rate in (15, 30):
        r = ArenaRenderer(gl, get_tier("ultra").model_copy(update={"anim_sample_rate": rate, "msaa": 1}),
                          (480, 270))
        try:
            frames.append(r.render(4.0, "close").image)
        finally:
            r.release()
    q = [tier.quality for tier in load_workload(ARENA_WORKLOAD_FILE).tiers]
    step = min(b - a for a, b in pairwise(q))
    assert 1.0 - ssim(frames[0], frames[1]) < 0.1 * step and psnr(frames[0], frames[1]) > 42


def test_msaa_on_the_top_tier_brings_edges_closer_to_supersampling(gl: moderngl.Context) -> None:
    """4x MSAA on ultra (resolved at the end of the frame): against a 2x2 supersampled frame of the same
    view, the thin limbs and silhouettes come closer; the fragments shaded stay per pixel."""
    from renderer.arena_renderer import ArenaRenderer
    from renderer.image_metrics import psnr
    from renderer.tiers import get_tier

    ultra = get_tier("ultra")
    assert ultra.msaa == 4 and all(get_tier(n).msaa == 1 for n in ("very-low", "low", "medium", "high"))
    out = {}
    for msaa, size in ((1, (320, 180)), (4, (320, 180)), (1, (640, 360))):
        r = ArenaRenderer(gl, ultra.model_copy(update={"msaa": msaa}), size)
        try:
            out[msaa, size] = r.render(4.0, "close")
        finally:
            r.release()
    ref = out[1, (640, 360)].image.reshape(180, 2, 320, 2, 3).mean(axis=(1, 3)) / 255.0
    one, four = out[1, (320, 180)], out[4, (320, 180)]
    e1 = psnr(one.image / 255.0, ref, data_range=1.0)
    e4 = psnr(four.image / 255.0, ref, data_range=1.0)
    print(f"against 2x2 supersampling: 1x {e1:.2f} dB, 4x MSAA {e4:.2f} dB")
    assert e4 > e1 + 1.0
    for a, b in zip(one.passes, four.passes, strict=True):
        assert abs(a.fragments - b.fragments) <= 0.05 * max(a.fragments, 1), a.name  # per pixel, not sample
