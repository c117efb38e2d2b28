// Vertex stage of every lit mesh: world placement (static geometry as is, units instanced), camera
// projection, sun shadow-map coordinates (SHADOW_DYNAMIC), lightmap coordinates (LIGHTMAP 1: the floor's,
// from world xz; LIGHTMAP 2: the props' atlas, per vertex) and the units' static shadow (STATIC_SHADOW_VERTEX).
precision highp float;

in highp vec3 aPosition;
in mediump vec3 aNormal;
in highp vec2 aUV;
#if INSTANCED
in highp vec4 aInstance;
in mediump vec4 aTint;
#include "instancing.glsl"
#endif

uniform highp mat4 uViewProj;
#if SHADOW_DYNAMIC
uniform highp mat4 uShadowMatrix;
out highp vec4 vShadowCoord;
#endif
#if LIGHTMAP == 1
uniform highp vec4 uLightmapTransform;  // world xz -> lightmap uv: xz * xy + zw
out highp vec2 vLightmapUV;
#elif LIGHTMAP == 2
in highp vec2 aLightmapUV;
out highp vec2 vLightmapUV;
#endif
#if STATIC_SHADOW_VERTEX
#include "static_shadow.glsl"
#endif

out highp vec3 vWorldPos;
out mediump vec3 vNormal;
out highp vec2 vUV;
out mediump vec3 vTint;

void main() {
#if INSTANCED
    highp vec3 p = placeUnit(aPosition, aInstance);
    vNormal = rotateUnit(aNormal, aInstance);
    vTint = aTint.rgb;
#else
    highp vec3 p = aPosition;
    vNormal = aNormal;
    vTint = vec3(1.0);
#endif
    vWorldPos = p;
    vUV = aUV;
#if SHADOW_DYNAMIC
    vShadowCoord = uShadowMatrix * vec4(p, 1.0);
#endif
#if LIGHTMAP == 1
    vLightmapUV = p.xz * uLightmapTransform.xy + uLightmapTransform.zw;
#elif LIGHTMAP == 2
    vLightmapUV = aLightmapUV;
#endif
#if STATIC_SHADOW_VERTEX
    vStaticLight = staticLightAt(p);
#endif
    gl_Position = uViewProj * vec4(p, 1.0);
}
