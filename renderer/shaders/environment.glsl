// Environment light: the reflection vector R = reflect(-V, N) looks up an environment cube map,
// blurrier with roughness: mip level = roughness * ENV_MAX_LOD (the mip chain is the pre-blurred map).
// Scaled by the material's reflectivity and tinted by the specular colour (toward albedo with metalness).
uniform mediump samplerCube uEnvMap;
uniform mediump float uEnvIntensity;

mediump vec3 environmentLight(mediump vec3 R, mediump float roughness) {
    return decodeColor(textureLod(uEnvMap, R, roughness * ENV_MAX_LOD).rgb) * uEnvIntensity;
}
