// Normalized Blinn-Phong specular (Spellsouls, GDC 2018), used instead of GGX on every tier:
//   specularPower n = pow(512, 1 - roughness) = exp2(9 * (1 - roughness))
//   specular = (1.04 - roughness) * (n + 8) / 8 * pow(N.H, n)
// (n + 8) / 8 is the energy normalisation (n + 8) / (8 pi) with pi folded into the light intensity,
// the same convention as the diffuse term albedo * N.L. Every value fits mediump: n <= 512 and the
// normalisation <= 65, far below fp16's 65504.
mediump float normalizedBlinnPhong(mediump float NdotH, mediump float roughness) {
    mediump float n = exp2(9.0 * (1.0 - roughness));
    return (1.04 - roughness) * (n + 8.0) * 0.125 * pow(NdotH, n);
}
