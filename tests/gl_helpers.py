"""Tiny-framebuffer shader harness: run a GLSL ES 3.00 expression per texel on a real context, read f4.

Inputs go in as an RGBA32F texture read with texelFetch, outputs come back from an RGBA32F target,
so technique functions can be compared with numpy evaluations of the same formula (moderngl's own
test pattern).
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
        for unit, (name, t) in enumerate((bind or {}).items(), start=1):
            t.use(unit)
            prog[name].value = unit  # type: ignore[union-attr]
        for name, value in (uniforms or {}).items():
            prog[name].value = value  # type: ignore[union-attr]
        vao.render(moderngl.TRIANGLES)
        out = np.frombuffer(target.read(), dtype="f4").reshape(h, w, 4).copy()
        assert ctx.error == "GL_NO_ERROR"
        return out
    finally:
        ctx.detect_framebuffer(0).use()
        for obj in (vao, vbo, fbo, target, tex, prog):
            obj.release()
