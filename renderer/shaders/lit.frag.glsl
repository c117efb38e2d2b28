// Props and units: the floor's shadow combine with their own static shadow, dynamic shadow, normalized
// Blinn-Phong specular, environment reflection, rim light and the tile-culled point lights.
// Static shadow (the baked sun visibility, lightmap.a, and the baked light, lightmap.rgb):
//   LIGHTMAP 2 (props): per fragment, from the props' lightmap atlas (renderer/lightmap.py);
//   STATIC_SHADOW_VERTEX 1 (units): the floor lightmap (sky light and sun visibility) where each
//   vertex's sun ray meets the floor, read in the vertex stage (units move, so nothing is baked for
//   them; their light is the floor's: static_shadow.glsl); else lit.
// The sun then enters as lightmap.a * min(N.L, dynamic shadow), exactly as on the floor.
precision mediump float;

#include "lit_inputs.glsl"
#if LIGHTMAP
in highp vec2 vLightmapUV;
uniform mediump sampler2D uLightmap;
#elif STATIC_SHADOW_VERTEX
in mediump vec4 vStaticLight;
#endif

#include "gamma.glsl"
#include "blinn_phong.glsl"
#if SHADING_GGX
#include "ggx.glsl"
#endif
#include "surface.glsl"
#include "shadow_combine.glsl"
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
#if LIGHTMAP
    mediump vec4 lightmap = texture(uLightmap, vLightmapUV);
#elif STATIC_SHADOW_VERTEX
    mediump vec4 lightmap = vStaticLight;
#else
    mediump vec4 lightmap = vec4(1.0);
#endif
    mediump vec3 N = normalize(vNormal);
    mediump vec3 V = normalize(uCameraPos - vWorldPos);
    Surface s = makeSurface(albedo, material, N, V);
    mediump float NdotL = max(dot(N, uSunDir), 0.0);
#if SHADOW_DYNAMIC
    mediump float shadow = dynamicShadow(vShadowCoord);
#else
    mediump float shadow = 1.0;
#endif
    mediump vec3 color = combineShadows(s.diffuse, lightmap, NdotL, shadow, uSunColor, uShadowColor);
#if SPECULAR
    color += uSunColor * specularTerm(s, uSunDir) * sunVisibility(lightmap, NdotL, shadow);
#endif
    mediump float NdotV = max(dot(N, V), 0.0);
#if ENV_REFLECTION
    color += environmentLight(reflect(-V, N), s.roughness) * fresnelEnvironment(s.specColor, NdotV, s.roughness)
             * s.reflectivity;
#endif
#if RIM
    color += rimLight(NdotV) * albedo;
#endif
#if POINT_LIGHTS > 0
    color += pointLights(s, vWorldPos);
#endif
    fragColor = vec4(encodeColor(color), 1.0);
}
