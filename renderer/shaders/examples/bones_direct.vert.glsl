// The talk's no-op example (Spellsouls, GDC 2018, profiler slide), version 1: the blend of two bone
// matrices indexes the uniform bone array in place. renderer/shader_stats/noop_example.py compiles it
// beside bones_local.vert.glsl, which differs only in copying both matrices into locals first.
precision highp float;

in highp vec3 aPosition;
in mediump vec3 aNormal;
in highp uvec2 aBones;    // two bone indices per vertex
in highp vec2 aWeights;   // their weights, summing to 1

uniform highp mat4 uBones[32];
uniform highp mat4 uViewProj;

out mediump vec3 vNormal;

void main() {
    highp mat4 skin = uBones[aBones.x] * aWeights.x + uBones[aBones.y] * aWeights.y;
    gl_Position = uViewProj * (skin * vec4(aPosition, 1.0));
    vNormal = mat3(skin) * aNormal;
}
