// Material model shared by every lit pass. The material texture carries
//   R = roughness, G = metalness, B = reflectivity (scales the environment reflection).
// Metalness tints the specular and reflection colour toward the albedo and removes diffuse:
//   specColor = mix(0.04, albedo, metalness), diffuse = albedo * (1 - metalness).
// Direct light (sun, point lights): color * N.L * (diffuse + F * specular), pi folded into the light
// colour; the specular lobe is normalized Blinn-Phong, or GGX when SHADING_GGX is set, and F is the
// same Fresnel for both.
struct Surface {
    mediump vec3 diffuse;
    mediump vec3 specColor;
    mediump float roughness;
    mediump float reflectivity;
    mediump vec3 N;
    mediump vec3 V;
};

Surface makeSurface(mediump vec3 albedo, mediump vec3 material, mediump vec3 N, mediump vec3 V) {
    Surface s;
    s.diffuse = albedo * (1.0 - material.g);
    s.specColor = mix(vec3(0.04), albedo, material.g);
    s.roughness = clamp(material.r, 0.05, 1.0);
    s.reflectivity = material.b;
    s.N = N;
    s.V = V;
    return s;
}

// Fresnel, Schlick's approximation with f90 = 1 (FRESNEL, the tiers that afford it):
//   F = f0 + (1 - f0) (1 - cos)^5, the fifth power as two squares and a multiply.
// Without FRESNEL, F = f0: the specular colour at normal incidence, at every angle.
mediump vec3 fresnel(mediump vec3 f0, mediump float cosTheta) {
#if FRESNEL
    // clamped: mediump rounding can put V.H a hair above 1
    mediump float m = clamp(1.0 - cosTheta, 0.0, 1.0);
    mediump float m2 = m * m;
    return f0 + (1.0 - f0) * (m2 * m2 * m);
#else
    return f0;
#endif
}

// The environment's Fresnel, at N.V: Schlick whose grazing value falls with roughness, max(1 - r, f0)
// (Lagarde 2011), so rough surfaces do not glow at their silhouettes.
mediump vec3 fresnelEnvironment(mediump vec3 f0, mediump float NdotV, mediump float roughness) {
#if FRESNEL
    mediump float m = clamp(1.0 - NdotV, 0.0, 1.0);
    mediump float m2 = m * m;
    return f0 + (max(vec3(1.0 - roughness), f0) - f0) * (m2 * m2 * m);
#else
    return f0;
#endif
}

// 1 - N.H for unit N and H, from |N x H|^2 = (1 - N.H)(1 + N.H): where a sharp lobe lives N x H is
// small and keeps fp16's relative precision, while N.H itself has rounded to 1 (blinn_phong.glsl).
mediump float oneMinusNdotH(mediump vec3 N, mediump vec3 H) {
    mediump vec3 c = cross(N, H);
    return dot(c, c) / max(1.0 + dot(N, H), 1e-4);
}

// Specular only (N.L applied by the caller), so the floor's shadow combine can reuse it. The GGX
// reference stays highp until N.L multiplies it: its visibility term alone overflows fp16 at grazing
// angles (the kind of trap the talk's "mediump where it suffices" rule is about).
#if SHADING_GGX
highp vec3 specularTerm(Surface s, mediump vec3 L) {
    highp vec3 H = normalize(L + s.V);
    highp vec3 c = cross(s.N, H);
    return fresnel(s.specColor, max(dot(s.V, H), 0.0)) * ggxSpecular(dot(c, c), max(dot(s.N, L), 1e-4),
                                                                     max(dot(s.N, s.V), 1e-4), s.roughness);
}
#else
mediump vec3 specularTerm(Surface s, mediump vec3 L) {
    mediump vec3 H = normalize(L + s.V);
    return fresnel(s.specColor, dot(s.V, H)) * normalizedBlinnPhong(oneMinusNdotH(s.N, H), s.roughness);
}
#endif

mediump vec3 directLight(Surface s, mediump vec3 L, mediump vec3 color) {
    mediump float NdotL = max(dot(s.N, L), 0.0);
#if SPECULAR
    return color * NdotL * (s.diffuse + specularTerm(s, L));
#else
    return color * NdotL * s.diffuse;
#endif
}
