// Four point lights with CPU tile culling (the talk's simplified Forward+, no depth pre-pass):
// the CPU projects each light's bounding sphere (circle or screen AABB), sets bit i of a byte per
// 64x64-pixel tile when light i may touch that tile, and uploads the bytes as an R8UI texture; the
// loop runs the lighting of this fragment's tile only. Falloff: att = (1 - d^2 / r^2)^2, exactly zero
// at the culling radius r, so the culling sphere is the light's whole area.
uniform highp usampler2D uLightMask;
uniform highp vec4 uPointLight[POINT_LIGHTS];      // xyz = world position, w = radius
uniform mediump vec3 uPointColor[POINT_LIGHTS];

mediump vec3 pointLight(Surface s, highp vec3 P, highp vec4 light, mediump vec3 color) {
    highp vec3 toLight = light.xyz - P;
    highp float d2 = dot(toLight, toLight);
    mediump float x = clamp(1.0 - d2 / (light.w * light.w), 0.0, 1.0);
    mediump vec3 L = toLight * inversesqrt(max(d2, 1e-6));
    return directLight(s, L, color * (x * x));
}

mediump vec3 pointLights(Surface s, highp vec3 P) {
    highp uint mask = texelFetch(uLightMask, ivec2(gl_FragCoord.xy) / TILE_SIZE, 0).r;
    mediump vec3 sum = vec3(0.0);
    for (int i = 0; i < POINT_LIGHTS; ++i) {
        if ((mask & (1u << uint(i))) != 0u) {
            sum += pointLight(s, P, uPointLight[i], uPointColor[i]);
        }
    }
    return sum;
}
