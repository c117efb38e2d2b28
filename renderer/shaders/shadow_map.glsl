// Dynamic shadow map for moving objects: depth rendered from the sun, compared in a sampler2DShadow.
// With LINEAR filtering the hardware returns the bilinearly weighted fraction of the 2x2 texels that
// pass the depth test (the "4-tap PCF" at the cost of one fetch); with NEAREST it is a single tap.
// The filter is sampler state chosen by the tier (SHADOW_PCF), so one shader serves both.
uniform highp sampler2DShadow uShadowMap;

mediump float dynamicShadow(highp vec4 shadowCoord) {
    highp vec3 c = shadowCoord.xyz / shadowCoord.w;
    // outside the map's footprint nothing casts: lit
    if (any(greaterThan(abs(c.xy - 0.5), vec2(0.5)))) {
        return 1.0;
    }
    return texture(uShadowMap, c);
}
