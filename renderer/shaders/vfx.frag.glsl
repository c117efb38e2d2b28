// Flipbook VFX: alpha-blended (premultiplied, ONE / ONE_MINUS_SRC_ALPHA) spell effects, interpolated
// between flipbook frames by the tier's mode (flipbook.glsl): motion vectors or a cross-fade.
precision mediump float;

in highp vec2 vUV;
in highp float vPhase;

uniform mediump sampler2D uColorSheet;
uniform mediump sampler2D uMotionSheet;
uniform highp vec2 uGrid;
uniform highp float uFrames;
uniform highp float uMvScale;
uniform mediump float uIntensity;

out mediump vec4 fragColor;

#include "flipbook.glsl"

void main() {
    fragColor = flipbookSample(uColorSheet, uMotionSheet, vUV, vPhase, uGrid, uFrames, uMvScale) * uIntensity;
}
