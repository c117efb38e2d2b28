// Flipbook sampling with motion vectors (Spellsouls, GDC 2018: "spritesheets! ...at low FPS they
// stutter: motion vectors"). GLSL ES 3.00 functions without a version line: the includer prepends
// `#version 300 es`, its precision statements and the defines below. CPU reference and encoding:
// renderer/vfx/interpolate.py and renderer/vfx/bake.py.
//
//   t = clamp(phase, 0, 1) * (frames - 1);  f = min(floor(t), frames - 2);  b = t - f
//   d = (MV_f(uv).rg * 2 - 1) * MV_f(uv).b * mvScale     frame-UV offset to where this texel is in f + 1
//   VFX_MOTION_VECTORS, the talk's three steps:
//     1) c0 = C_f(uv), d from the same uv   2) uvNext = uv + (1 - b) * d   3) mix(c0, C_f+1(uvNext), b)
//   + VFX_MV_SYMMETRIC: the current frame is warped too, c0 = C_f(uv - b * d)
//   VFX_STEP: C_f(uv);   neither: cross-fade mix(C_f(uv), C_f+1(uv), b)
//
// Inputs: colorSheet (RGBA8, premultiplied alpha, LINEAR, CLAMP_TO_EDGE), motionSheet (RGB8, LINEAR,
// same layout; only read with VFX_MOTION_VECTORS, so its uniform is inactive otherwise), grid = (cols,
// rows) of the sheet, frames, mvScale (the JSON's mv_scale), uv in [0, 1] over one frame with v running
// in the sheet's row order. Every read is clamped half a texel inside its cell, so filtering and the
// warp never bleed a neighbouring frame in.

highp vec2 flipbookCellUV(highp vec2 uv, highp float frame, highp vec2 grid, highp vec2 cellTexels) {
    highp vec2 inset = 0.5 / cellTexels;
    highp float row = floor((frame + 0.5) / grid.x);  // +0.5: GPU division may round 6/3 below 2
    highp vec2 cell = vec2(frame - row * grid.x, row);
    return (cell + clamp(uv, inset, 1.0 - inset)) / grid;
}

// The blend weight at mediump: b is in [0, 1], where fp16 resolves 1/2048, far below the 8-bit output.
// Mixing two mediump colours with the highp b instead ran the mix at highp, converting both colours up
// and the result back down (the precision lint's finding).
mediump float mediumpWeight(highp float b) {
    mediump float w = b;
    return w;
}

mediump vec4 flipbookSample(mediump sampler2D colorSheet, mediump sampler2D motionSheet, highp vec2 uv,
                            highp float phase, highp vec2 grid, highp float frames, highp float mvScale) {
    highp vec2 cellTexels = vec2(textureSize(colorSheet, 0)) / grid;
    highp float t = clamp(phase, 0.0, 1.0) * (frames - 1.0);
    highp float f = min(floor(t), frames - 2.0);
    highp float b = t - f;
#if defined(VFX_STEP)
    return texture(colorSheet, flipbookCellUV(uv, f, grid, cellTexels));
#elif defined(VFX_MOTION_VECTORS)
    // 1) the current frame's vector (filtered, then decoded, as the CPU reference does). The decode stays
    // mediump (8-bit data, |dir| <= 1) and only the scaled offset joins the highp UV arithmetic: one
    // conversion instead of two (the precision lint)
    mediump vec3 enc = texture(motionSheet, flipbookCellUV(uv, f, grid, cellTexels)).rgb;
    mediump vec2 dir = (enc.rg * 2.0 - 1.0) * enc.b;
    highp vec2 d = dir * mvScale;
#if defined(VFX_MV_SYMMETRIC)
    mediump vec4 current = texture(colorSheet, flipbookCellUV(uv - b * d, f, grid, cellTexels));
#else
    mediump vec4 current = texture(colorSheet, flipbookCellUV(uv, f, grid, cellTexels));
#endif
    // 2) where the content under uv at time f + b sits in the next frame; 3) blend towards it
    mediump vec4 next = texture(colorSheet, flipbookCellUV(uv + (1.0 - b) * d, f + 1.0, grid, cellTexels));
    return mix(current, next, mediumpWeight(b));
#else
    mediump vec4 current = texture(colorSheet, flipbookCellUV(uv, f, grid, cellTexels));
    mediump vec4 next = texture(colorSheet, flipbookCellUV(uv, f + 1.0, grid, cellTexels));
    return mix(current, next, mediumpWeight(b));
#endif
}
