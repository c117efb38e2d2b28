// Vertex stage of skinned units (skinning.glsl): SKIN_DRAW 0 captures the skinned model-space
// position and normal of every vertex of every instance by transform feedback (vSkinPos, vSkinNrm);
// SKIN_DRAW 1 draws the instanced crowd, placed by instancing.glsl, with mesh.vert.glsl's varyings
// so the lit and depth fragment stages pair with it (SHADOW_DYNAMIC: vShadowCoord too). SKINNING 0 is
// the CPU baseline's stage: the vertices arrive skinned and placed. Per instance: aInstance = (x, z,
// yaw, U), (SKIN_BLEND) aBlend = (U1, weight), (SKIN_TINT) aTint, uploaded once, not per frame.
// STATIC_SHADOW_VERTEX: the floor lightmap where the placed vertex's sun ray meets the floor
// (static_shadow.glsl).
precision highp float;

in highp vec3 aPosition;
in highp vec3 aNormal;
#if SKIN_DRAW
in highp vec2 aUV;
#endif
#if SKINNING
in highp vec4 aJoints;
in highp vec4 aWeights;
in highp vec4 aInstance;
#if SKIN_BLEND
in highp vec2 aBlend;
#endif
#include "skinning.glsl"
#if SKIN_DRAW
#include "instancing.glsl"
#endif
#endif

#if SKIN_DRAW && SKIN_TINT
in mediump vec4 aTint;
#endif

#if SKIN_DRAW
uniform highp mat4 uViewProj;
#if SHADOW_DYNAMIC
uniform highp mat4 uShadowMatrix;
out highp vec4 vShadowCoord;
#endif
out highp vec3 vWorldPos;
out mediump vec3 vNormal;
out highp vec2 vUV;
out mediump vec3 vTint;
#if STATIC_SHADOW_VERTEX
#include "static_shadow.glsl"
#endif
#else
out highp vec3 vSkinPos;
out highp vec3 vSkinNrm;
#endif

void main() {
#if SKINNING
    highp vec3 p;
    highp vec3 n;
#if SKIN_BLEND
    skinVertexBlend(aPosition, aNormal, aJoints, aWeights, aInstance.w, aBlend.x, aBlend.y, p, n);
#else
    skinVertex(aPosition, aNormal, aJoints, aWeights, aInstance.w, p, n);
#endif
#else
    highp vec3 p = aPosition;
    highp vec3 n = aNormal;
#endif
#if SKIN_DRAW
#if SKINNING
    p = placeUnit(p, aInstance);
    n = rotateUnit(n, aInstance);
#endif
    vWorldPos = p;
    vNormal = n;
    vUV = aUV;
#if SKIN_TINT
    vTint = aTint.rgb;
#else
    vTint = vec3(1.0);
#endif
#if SHADOW_DYNAMIC
    vShadowCoord = uShadowMatrix * vec4(p, 1.0);
#endif
#if STATIC_SHADOW_VERTEX
    vStaticLight = staticLightAt(p);
#endif
    gl_Position = uViewProj * vec4(p, 1.0);
#else
    vSkinPos = p;
    vSkinNrm = n;
    gl_Position = vec4(p, 1.0);
#endif
}
