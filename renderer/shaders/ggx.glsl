// GGX reference (no tier uses it; SHADING_GGX = 1 builds it for comparison with normalized Blinn-Phong):
//   D = a^2 / (pi ((N.H)^2 (a^2 - 1) + 1)^2), with a = sqrt(2 / (n + 2)) from the Blinn-Phong exponent
//       n = 2^(9 (1 - roughness)) so both lobes have the same width (Unity SRP core's mapping)
//   V = 0.5 / (N.L sqrt((N.V)^2 (1 - a^2) + a^2) + N.V sqrt((N.L)^2 (1 - a^2) + a^2))  (height-correlated Smith)
//   F = f0 + (1 - f0) (1 - V.H)^5                                                (Schlick, f90 = 1)
//   specular = pi * D * V * F: pi folded into the light intensity like the Blinn-Phong path.
// highp throughout: it is the reference, not a mobile path.
highp vec3 ggxSpecular(highp float NdotH, highp float NdotL, highp float NdotV, highp float VdotH,
                       highp float roughness, highp vec3 f0) {
    highp float n = exp2(9.0 * (1.0 - roughness));
    highp float a2 = 2.0 / (n + 2.0);
    highp float d = NdotH * NdotH * (a2 - 1.0) + 1.0;
    highp float D = a2 / (3.14159265 * d * d);
    highp float gv = NdotL * sqrt(NdotV * NdotV * (1.0 - a2) + a2);
    highp float gl = NdotV * sqrt(NdotL * NdotL * (1.0 - a2) + a2);
    highp float V = 0.5 / max(gv + gl, 1e-5);
    // clamped: mediump N and V can give V.H a hair above 1, and pow of a negative base is undefined
    highp vec3 F = f0 + (1.0 - f0) * pow(clamp(1.0 - VdotH, 0.0, 1.0), 5.0);
    return 3.14159265 * D * V * F;
}
