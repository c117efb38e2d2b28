// Units' static shadow and light (lit.frag.glsl with STATIC_SHADOW_VERTEX): the floor lightmap (RGB the
// baked sky light, A the baked sun visibility) where the sun ray through the vertex meets the floor:
//   ground = p.xz - p.y * L.xz / L.y   (uSunShear = L.xz / L.y, from the CPU: one MAD here)
// A vertex is in a static shadow when the floor point its sun ray reaches is: straight below it is
// |L.xz| / L.y * h off, 0.8 m per m of height under this arena's sun (1.4 m at a 1.8 m head). The sky
// light comes from the same read: it varies over metres (its falloff near walls), so one read serves
// both. Read in the vertex stage (one read per vertex instead of per fragment; a unit is small beside
// the baked shadows, so its vertices interpolate them well enough).
uniform mediump sampler2D uLightmap;
uniform highp vec4 uLightmapTransform;  // world xz -> lightmap uv: xz * xy + zw
uniform highp vec2 uSunShear;           // L.xz / L.y for L toward the sun
out mediump vec4 vStaticLight;

mediump vec4 staticLightAt(highp vec3 p) {
    highp vec2 ground = p.xz - uSunShear * p.y;
    return textureLod(uLightmap, ground * uLightmapTransform.xy + uLightmapTransform.zw, 0.0);
}
