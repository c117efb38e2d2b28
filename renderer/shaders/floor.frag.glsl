// Floor: lightmapped ground. Diffuse sun and static/dynamic shadows through the shadow combine, then
// sun specular (shadowed the same way), environment reflection and the tile-culled point lights.
precision mediump float;

#include "lit_inputs.glsl"
in highp vec2 vLightmapUV;
uniform mediump sampler2D uLightmap;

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
#if POINT_LIGHTS > 0
#include "point_lights.glsl"
#endif

void main() {
    mediump vec3 albedo = decodeColor(texture(uAlbedo, vUV).rgb);
    mediump vec3 material = texture(uMaterial, vUV).rgb;
    mediump vec4 lightmap = texture(uLightmap, vLightmapUV);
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
#if ENV_REFLECTION
    color += environmentLight(reflect(-V, N), s.roughness)
             * fresnelEnvironment(s.specColor, max(dot(N, V), 0.0), s.roughness) * s.reflectivity;
#endif
#if POINT_LIGHTS > 0
    color += pointLights(s, vWorldPos);
#endif
    fragColor = vec4(encodeColor(color), 1.0);
}
