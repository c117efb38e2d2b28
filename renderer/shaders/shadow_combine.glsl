// Shadow combine (Spellsouls), on the floor, props and units: static shadow from the lightmap, dynamic
// shadow from the map:
//   color = albedo.rgb * lightmap.rgb * lerp(shadowColor, lightColor, lightmap.a * min(N.L, dynamicShadow))
// Reading chosen: lightmap.a stores the baked sun VISIBILITY (1 = lit, 0 = in a static shadow), so
// t = 1 (lit by both) gives lightColor and t = 0 gives shadowColor; the slide's
// lerp(lightColor, shadowColor, ...) is the same formula with the ends written the other way round.
// A unit's shadow falling inside a static shadow does not darken twice: t is already 0 there and
// min() (not a product of shadow terms) keeps it at shadowColor.
mediump vec3 combineShadows(mediump vec3 albedo, mediump vec4 lightmap, mediump float NdotL,
                            mediump float dynShadow, mediump vec3 lightColor, mediump vec3 shadowColor) {
    mediump float t = lightmap.a * min(NdotL, dynShadow);
    return albedo * lightmap.rgb * mix(shadowColor, lightColor, t);
}

// The same visibility, for terms that the sun drives on top of the combine (its specular).
mediump float sunVisibility(mediump vec4 lightmap, mediump float NdotL, mediump float dynShadow) {
    return lightmap.a * min(NdotL, dynShadow);
}
