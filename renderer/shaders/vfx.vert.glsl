// Flipbook VFX: camera-facing quads, one instanced draw; per instance the centre and size (vec4) and
// the effect's phase (0..1 through its flipbook), so no vertex data is uploaded per frame.
precision highp float;

in highp vec2 aCorner;          // (-1..1, -1..1)
in highp vec4 aEffect;          // xyz = centre, w = size in metres
in highp float aPhase;

uniform highp mat4 uViewProj;
uniform highp vec3 uCameraRight;
uniform highp vec3 uCameraUp;

out highp vec2 vUV;
out highp float vPhase;

void main() {
    highp vec3 p = aEffect.xyz + (aCorner.x * uCameraRight + aCorner.y * uCameraUp) * (0.5 * aEffect.w);
    // v runs down the sheet's rows: top of the quad = v 0
    vUV = vec2(aCorner.x * 0.5 + 0.5, 0.5 - aCorner.y * 0.5);
    vPhase = aPhase;
    gl_Position = uViewProj * vec4(p, 1.0);
}
