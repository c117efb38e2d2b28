// Rim light: rim = pow(1 - N.V, rimPower) * rimCoeff, written as exp2(log2(1 - N.V) * rimPower) the way
// the talk's profiler shows it compiled. It fakes back-lighting on silhouettes for top-down cameras.
uniform mediump float uRimPower;
uniform mediump vec3 uRimColor;

mediump vec3 rimLight(mediump float NdotV) {
    return exp2(log2(max(1.0 - NdotV, 1e-4)) * uRimPower) * uRimColor;
}
