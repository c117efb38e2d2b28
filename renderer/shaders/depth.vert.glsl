// Shadow-map pass: unit depth from the sun (orthographic), the same placement as the lit pass.
precision highp float;

in highp vec3 aPosition;
#if INSTANCED
in highp vec4 aInstance;
#include "instancing.glsl"
#endif

uniform highp mat4 uLightViewProj;

void main() {
#if INSTANCED
    highp vec3 p = placeUnit(aPosition, aInstance);
#else
    highp vec3 p = aPosition;
#endif
    gl_Position = uLightViewProj * vec4(p, 1.0);
}
