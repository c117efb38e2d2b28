// Colour space, selected by GAMMA_MODE (the tier's `gamma` knob):
//   0 gamma space:    no conversion; lighting on sRGB-encoded values (cheapest, wrong falloff)
//   1 gamma 2.0:      decode c*c on fetch, encode sqrt(c) at the end: the exact inverse of the decode,
//                     and closer to sRGB than the talk's pow (Spellsouls' path for GPUs without sRGB
//                     textures/framebuffers; the default "gamma-2.0")
//   2 gamma 2.0, the talk's literal encode pow(c, 1/2.2) after the c*c decode: a round trip of
//                     c^0.91 that lifts mid-tones ("gamma-2.0-pow", kept selectable)
//   3 true sRGB:      sRGB textures decode and an sRGB framebuffer encodes in hardware: no shader math
//   4 exact sRGB in the shader: the piecewise IEC 61966-2-1 curves on fetch and at the end, into plain
//                     RGBA8 textures and framebuffer: the reference for devices without sRGB formats
mediump vec3 decodeColor(mediump vec3 c) {
#if GAMMA_MODE == 1 || GAMMA_MODE == 2
    return c * c;
#elif GAMMA_MODE == 4
    return mix(c * (1.0 / 12.92), pow((c + 0.055) * (1.0 / 1.055), vec3(2.4)), step(vec3(0.04045), c));
#else
    return c;
#endif
}

mediump vec3 encodeColor(mediump vec3 c) {
#if GAMMA_MODE == 1
    return sqrt(c);
#elif GAMMA_MODE == 2
    return pow(c, vec3(1.0 / 2.2));
#elif GAMMA_MODE == 4
    mediump vec3 l = clamp(c, 0.0, 1.0);
    return mix(l * 12.92, 1.055 * pow(l, vec3(1.0 / 2.4)) - 0.055, step(vec3(0.0031308), l));
#else
    return c;
#endif
}
