// Inputs shared by the lit fragment stages: interpolants, textures and the sun.
in highp vec3 vWorldPos;
in mediump vec3 vNormal;
in highp vec2 vUV;
in mediump vec3 vTint;
#if SHADOW_DYNAMIC
in highp vec4 vShadowCoord;
#endif

uniform mediump sampler2D uAlbedo;
uniform mediump sampler2D uMaterial;
uniform highp vec3 uCameraPos;
uniform mediump vec3 uSunDir;       // toward the sun
uniform mediump vec3 uSunColor;     // the combine's lightColor
uniform mediump vec3 uShadowColor;  // the combine's shadowColor (sky light in shadow)

out mediump vec4 fragColor;
