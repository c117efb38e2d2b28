// GGX reference (no tier uses it; SHADING_GGX = 1 builds it for comparison with normalized Blinn-Phong):
//   D = a^2 / (pi ((N.H)^2 (a^2 - 1) + 1)^2), with a = sqrt(2 / (n + 2)) from the Blinn-Phong exponent
//       n = 2^(9 (1 - roughness)) so both lobes have the same width (Unity SRP core's mapping);
//       (N.H)^2 (a^2 - 1) + 1 = a^2 + (1 - a^2) |N x H|^2, from |N x H|^2 for the reason blinn_phong.glsl
//       gives (Filament's D_GGX does the same)
//   V = 0.5 / (N.L sqrt((N.V)^2 (1 - a^2) + a^2) + N.V sqrt((N.L)^2 (1 - a^2) + a^2))  (height-correlated Smith)
//   specular = (1.04 - roughness) * pi * D * V, times the same Fresnel as the Blinn-Phong path
//   (surface.glsl: Schlick with FRESNEL, else f0): pi folded into the light intensity, and the talk's
//   (1.04 - roughness) on both, so "Blinn-Phong vs GGX" measures the lobe's shape and nothing else.
// highp throughout: it is the reference, not a mobile path.
highp float ggxSpecular(highp float oneMinusNdotH2, highp float NdotL, highp float NdotV,
                        highp float roughness) {
    highp float n = exp2(9.0 * (1.0 - roughness));
    highp float a2 = 2.0 / (n + 2.0);
    highp float d = a2 + (1.0 - a2) * oneMinusNdotH2;
    highp float D = a2 / (3.14159265 * d * d);
    highp float gv = NdotL * sqrt(NdotV * NdotV * (1.0 - a2) + a2);
    highp float gl = NdotV * sqrt(NdotL * NdotL * (1.0 - a2) + a2);
    highp float V = 0.5 / max(gv + gl, 1e-5);
    return (1.04 - roughness) * 3.14159265 * D * V;
}
