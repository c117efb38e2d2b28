"""Tiny-framebuffer shader harness: run a GLSL ES 3.00 expression per texel on a real context, read f4.

Inputs go in as an RGBA32F texture read with texelFetch (`run_fragment`) or as one point per texel
whose vertex stage runs the expression (`run_vertex`, for vertex-stage techniques); outputs come back
from an RGBA32F target, so technique functions can be compared with numpy evaluations of the same
formula (moderngl's own test pattern).
"""

from __future__ import annotations

import moderngl
import numpy as np

from renderer.shader_source import SHADER_DIR

_VS = """#version 300 es
precision highp float;
in vec2 aPos;
void main() { gl_Position = vec4(aPos, 0.0, 1.0); }
"""


def _set_inputs(prog: moderngl.Program, bind: dict | None, uniforms: dict | None, first_unit: int) -> None:
    """Textures to units from `first_unit` on, each named sampler set to its unit; then the uniforms."""
    for unit, (name, tex) in enumerate((bind or {}).items(), start=first_unit):
        tex.use(unit)
        prog[name].value = unit  # type: ignore[union-attr]
    for name, value in (uniforms or {}).items():
        prog[name].value = value  # type: ignore[union-attr]


def run_fragment(ctx: moderngl.Context, body: str, inputs: np.ndarray, includes: tuple[str, ...] = (),
                 defines: dict[str, int | float] | None = None, prelude: str = "",
                 bind: dict[str, moderngl.Texture] | None = None,
                 uniforms: dict[str, object] | None = None) -> np.ndarray:
    """`body` assigns `vec4 result` from `vec4 x` (this texel's input). Returns (h, w, 4) float32."""
    h, w = inputs.shape[:2]
    lines = ["#version 300 es", "precision highp float;", "precision highp int;"]
    lines += [f"#define {k} {v}" for k, v in (defines or {}).items()]
    lines += ["uniform highp sampler2D uInput;", "out highp vec4 fragColor;", prelude]
    lines += [(SHADER_DIR / name).read_text() for name in includes]
    lines += ["void main() {", "  highp vec4 x = texelFetch(uInput, ivec2(gl_FragCoord.xy), 0);",
              "  highp vec4 result;", body, "  fragColor = result;", "}"]
    prog = ctx.program(vertex_shader=_VS, fragment_shader="\n".join(lines))
    tex = ctx.texture((w, h), 4, np.ascontiguousarray(inputs, dtype="f4").tobytes(), dtype="f4")
    tex.filter = (moderngl.NEAREST, moderngl.NEAREST)
    target = ctx.texture((w, h), 4, dtype="f4")
    fbo = ctx.framebuffer([target])
    vbo = ctx.buffer(np.array([-1, -1, 3, -1, -1, 3], dtype="f4").tobytes())
    vao = ctx.vertex_array(prog, [(vbo, "2f", "aPos")])
    try:
        fbo.use()
        ctx.disable(moderngl.DEPTH_TEST | moderngl.BLEND | moderngl.CULL_FACE)
        tex.use(0)
        if "uInput" in prog:
            prog["uInput"].value = 0  # type: ignore[union-attr]
        _set_inputs(prog, bind, uniforms, first_unit=1)
        vao.render(moderngl.TRIANGLES)
        out = np.frombuffer(target.read(), dtype="f4").reshape(h, w, 4).copy()
        assert ctx.error == "GL_NO_ERROR"
        return out
    finally:
        ctx.detect_framebuffer(0).use()
        for obj in (vao, vbo, fbo, target, tex, prog):
            obj.release()


_POINT_FS = """#version 300 es
precision highp float;
flat in highp vec4 vResult;
out highp vec4 fragColor;
void main() { fragColor = vResult; }
"""


def run_vertex(ctx: moderngl.Context, body: str, inputs: np.ndarray, includes: tuple[str, ...] = (),
               defines: dict[str, int | float] | None = None, prelude: str = "",
               bind: dict[str, moderngl.Texture] | None = None,
               uniforms: dict[str, object] | None = None) -> np.ndarray:
    """`body` assigns `vec4 result` from `vec4 x` in the vertex stage, one point per texel of `inputs`
    (h, w, 4). Returns (h, w, 4) float32."""
    h, w = inputs.shape[:2]
    lines = ["#version 300 es", "precision highp float;", "precision highp int;"]
    lines += [f"#define {k} {v}" for k, v in (defines or {}).items()]
    lines += ["in highp vec4 aX;", "in highp vec2 aPixel;", "flat out highp vec4 vResult;", prelude]
    lines += [(SHADER_DIR / name).read_text() for name in includes]
    lines += ["void main() {", "  highp vec4 x = aX;", "  highp vec4 result;", body, "  vResult = result;",
              f"  gl_Position = vec4((aPixel + 0.5) / vec2({w}.0, {h}.0) * 2.0 - 1.0, 0.0, 1.0);",
              "  gl_PointSize = 1.0;", "}"]
    prog = ctx.program(vertex_shader="\n".join(lines), fragment_shader=_POINT_FS)
    ys, xs = np.mgrid[0:h, 0:w]
    pix = np.stack([xs, ys], axis=-1).reshape(-1, 2).astype("f4")
    vx = ctx.buffer(np.ascontiguousarray(inputs, dtype="f4").reshape(-1, 4).tobytes())
    vp = ctx.buffer(pix.tobytes())
    vao = ctx.vertex_array(prog, [(vx, "4f", "aX"), (vp, "2f", "aPixel")])
    target = ctx.texture((w, h), 4, dtype="f4")
    fbo = ctx.framebuffer([target])
    try:
        fbo.use()
        fbo.clear(np.nan, np.nan, np.nan, np.nan)  # a point that did not land shows as NaN
        ctx.disable(moderngl.DEPTH_TEST | moderngl.BLEND | moderngl.CULL_FACE)
        ctx.enable(moderngl.PROGRAM_POINT_SIZE)
        _set_inputs(prog, bind, uniforms, first_unit=0)
        vao.render(moderngl.POINTS)
        out = np.frombuffer(target.read(), dtype="f4").reshape(h, w, 4).copy()
        assert ctx.error == "GL_NO_ERROR"
        return out
    finally:
        ctx.disable(moderngl.PROGRAM_POINT_SIZE)
        ctx.detect_framebuffer(0).use()
        for obj in (vao, vx, vp, fbo, target, prog):
            obj.release()
