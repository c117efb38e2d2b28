// The talk's no-op example (Spellsouls, GDC 2018, profiler slide), version 2: both bone matrices are
// copied into locals before the blend ("removed 180 no-ops, 20 % faster" on the talk's device).
// Otherwise identical to bones_direct.vert.glsl; renderer/shader_stats/noop_example.py compares them.
precision highp float;

in highp vec3 aPosition;
in mediump vec3 aNormal;
in highp uvec2 aBones;    // two bone indices per vertex
in highp vec2 aWeights;   // their weights, summing to 1

uniform highp mat4 uBones[32];
uniform highp mat4 uViewProj;

out mediump vec3 vNormal;

void main() {
    highp mat4 bone0 = uBones[aBones.x];
    highp mat4 bone1 = uBones[aBones.y];
    highp mat4 skin = bone0 * aWeights.x + bone1 * aWeights.y;
    gl_Position = uViewProj * (skin * vec4(aPosition, 1.0));
    vNormal = mat3(skin) * aNormal;
}
