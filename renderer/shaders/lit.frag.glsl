// Props and units: sun diffuse between shadowColor and lightColor (the floor's convention without a
// lightmap), dynamic shadow, normalized Blinn-Phong specular, environment reflection, rim light and the
// tile-culled point lights.
precision mediump float;

#include "lit_inputs.glsl"

#include "gamma.glsl"
#include "blinn_phong.glsl"
#if SHADING_GGX
#include "ggx.glsl"
#endif
#include "surface.glsl"
#if SHADOW_DYNAMIC
#include "shadow_map.glsl"
#endif
#if ENV_REFLECTION
#include "environment.glsl"
#endif
#if RIM
#include "rim.glsl"
#endif
#if POINT_LIGHTS > 0
#include "point_lights.glsl"
#endif

void main() {
    mediump vec3 albedo = decodeColor(texture(uAlbedo, vUV).rgb) * vTint;
    mediump vec3 material = texture(uMaterial, vUV).rgb;
    mediump vec3 N = normalize(vNormal);
    mediump vec3 V = normalize(uCameraPos - vWorldPos);
    Surface s = makeSurface(albedo, material, N, V);
    mediump float NdotL = max(dot(N, uSunDir), 0.0);
#if SHADOW_DYNAMIC
    mediump float sun = NdotL * dynamicShadow(vShadowCoord);
#else
    mediump float sun = NdotL;
#endif
    mediump vec3 color = s.diffuse * mix(uShadowColor, uSunColor, sun);
#if SPECULAR
    color += uSunColor * specularTerm(s, uSunDir) * sun;
#endif
#if ENV_REFLECTION
    color += environmentLight(reflect(-V, N), s.roughness) * s.specColor * s.reflectivity;
#endif
#if RIM
    color += rimLight(max(dot(N, V), 0.0)) * albedo;
#endif
#if POINT_LIGHTS > 0
    color += pointLights(s, vWorldPos);
#endif
    fragColor = vec4(encodeColor(color), 1.0);
}
