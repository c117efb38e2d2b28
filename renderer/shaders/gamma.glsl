// Colour space, selected by GAMMA_MODE (the tier's `gamma` knob):
//   0 gamma space:   no conversion; lighting on sRGB-encoded values (cheapest, wrong falloff)
//   1 gamma 2.0:     decode c*c on fetch, encode pow(c, 1/2.2) at the end (Spellsouls, for GPUs
//                    without sRGB textures/framebuffers)
//   2 gamma 2.0 sqrt: decode c*c, encode sqrt(c) (the exact inverse of the decode, one op cheaper)
//   3 true sRGB:     sRGB textures decode and an sRGB framebuffer encodes in hardware: no shader math
mediump vec3 decodeColor(mediump vec3 c) {
#if GAMMA_MODE == 1 || GAMMA_MODE == 2
    return c * c;
#else
    return c;
#endif
}

mediump vec3 encodeColor(mediump vec3 c) {
#if GAMMA_MODE == 1
    return pow(c, vec3(1.0 / 2.2));
#elif GAMMA_MODE == 2
    return sqrt(c);
#else
    return c;
#endif
}
