// Normalized Blinn-Phong specular (Spellsouls, GDC 2018), used instead of GGX on every tier:
//   specularPower n = pow(512, 1 - roughness) = exp2(9 * (1 - roughness))
//   specular = (1.04 - roughness) * (n + 8) / 8 * pow(N.H, n)
// (n + 8) / 8 is the energy normalisation (n + 8) / (8 pi) with pi folded into the light intensity,
// the same convention as the diffuse term albedo * N.L. Range fits mediump (n <= 512, the
// normalisation <= 65); resolution does not: near the peak N.H rounds to 1 in fp16 steps of 2^-11,
// and pow(N.H, n) makes each step n times larger (8 rings of 14 % at roughness 0.08). So the lobe
// takes x = 1 - N.H, which the caller gets from |N x H|^2 (small where the lobe is sharp, so fp16
// keeps its relative precision: surface.glsl), and raises 1 - x to n in highp; the lobe (0..1) leaves
// as mediump, which resolves it finely, and the rest is mediump.
mediump float normalizedBlinnPhong(highp float oneMinusNdotH, mediump float roughness) {
    mediump float n = exp2(9.0 * (1.0 - roughness));
    mediump float lobe = pow(max(1.0 - oneMinusNdotH, 0.0), n);
    return (1.04 - roughness) * (n + 8.0) * 0.125 * lobe;
}
