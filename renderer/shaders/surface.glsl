// Material model shared by every lit pass. The material texture carries
//   R = roughness, G = metalness, B = reflectivity (scales the environment reflection).
// Metalness tints the specular and reflection colour toward the albedo and removes diffuse:
//   specColor = mix(0.04, albedo, metalness), diffuse = albedo * (1 - metalness).
// Direct light (sun, point lights): color * N.L * (diffuse + specColor * specular), pi folded into the
// light colour; the specular lobe is normalized Blinn-Phong, or GGX when SHADING_GGX is set.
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

// Specular only (N.L applied by the caller), so the floor's shadow combine can reuse it. The GGX
// reference stays highp until N.L multiplies it: its visibility term alone overflows fp16 at grazing
// angles (the kind of trap the talk's "mediump where it suffices" rule is about).
#if SHADING_GGX
highp vec3 specularTerm(Surface s, mediump vec3 L) {
    highp vec3 H = normalize(L + s.V);
    return ggxSpecular(max(dot(s.N, H), 0.0), max(dot(s.N, L), 1e-4), max(dot(s.N, s.V), 1e-4),
                       max(dot(s.V, H), 0.0), s.roughness, s.specColor);
}
#else
mediump vec3 specularTerm(Surface s, mediump vec3 L) {
    mediump vec3 H = normalize(L + s.V);
    return s.specColor * normalizedBlinnPhong(max(dot(s.N, H), 0.0), s.roughness);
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
