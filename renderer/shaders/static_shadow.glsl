// Units' static shadow (lit.frag.glsl with STATIC_SHADOW_VERTEX): the floor lightmap's baked sun
// visibility under the vertex, read in the vertex stage (one read per vertex instead of per fragment;
// a unit is small beside the baked shadows, so its vertices interpolate them well enough).
uniform mediump sampler2D uLightmap;
uniform highp vec4 uLightmapTransform;  // world xz -> lightmap uv: xz * xy + zw
out mediump float vStaticSun;

mediump float staticSunAt(highp vec3 p) {
    return textureLod(uLightmap, p.xz * uLightmapTransform.xy + uLightmapTransform.zw, 0.0).a;
}
