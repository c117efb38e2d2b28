// Skinning from baked animation textures (vertex stage): matrix palette (SKINNING == 1) or dual
// quaternions (SKINNING == 2), 4 influences per vertex, pose read at a per-instance U.
//
// Textures (renderer/skinning/bake.py): U = time sample (texels; U = clip start texel + tau * rate,
// computed on the CPU per instance, so no rate uniform is needed), V = joint.
//   uniform highp sampler2D uSkin0, uSkin1, uSkin2;
//       SKINNING 1: rows 0, 1, 2 of each joint's 3x4 skinning matrix;
//       SKINNING 2: real part, dual part, (SKIN_DQ_SCALE) stretch diagonal (sx, sy, sz, 1).
//   uniform highp vec2 uSkinSize;  // texture width, height in texels
// Matrix palette, texel fetches (6 reads per influence, the talk's count):
//   f = floor(U), a = U - f, row_r = mix(fetch_r(f, j), fetch_r(min(f + 1, width - 1), j), a)
// SKIN_MP_FILTERED: the same interpolation by the hardware filter, 3 reads per influence, at
//   uv = ((U + 0.5) / width, (j + 0.5) / height); LINEAR filtering, weights of ~8 fractional bits on GPUs.
// LBS: M = sum_k w_k M_jk; p' = M (p, 1); n' = normalize(M3x3 n).
// Dual quaternions: 2 filtered reads per influence (3 with SKIN_DQ_SCALE). Kavan et al. 2007:
//   s_k = sign(dot(r_k, r_0)) (antipodality against the first influence),
//   b = sum_k w_k s_k (r_k, d_k), (r, d) = b / |b.real|,
//   p' = p + 2 r.xyz x (r.xyz x p + r.w p) + 2 (r.w d.xyz - d.w r.xyz + r.xyz x d.xyz), n' likewise rotated.
//   SKIN_DQ_SCALE: S = sum_k w_k s_k(diag) is applied first: p := S p, n := n / S.
// SKIN_BLEND: two animations per instance (U0, U1, weight b): each joint's pose is mix(pose(U0), pose(U1), b)
//   (DQ: pose(U1) sign-aligned to pose(U0) first); every read is done twice.
// All of it is highp: mediump is real fp16 on llvmpipe and many GPUs, and mobile vertex stages run
// fp32 anyway; a 2^-11 error on a weight or a matrix term would move a vertex by ~|p| / 1000.

uniform highp sampler2D uSkin0;
uniform highp sampler2D uSkin1;
#if SKINNING == 1 || SKIN_DQ_SCALE
uniform highp sampler2D uSkin2;
#endif
uniform highp vec2 uSkinSize;

// SKIN_INFLUENCES (1, 2 or 4): bones read per vertex, strongest first (the loader sorts them), like
// engines' "skin weights" quality setting; fewer cut the reads on low tiers. The weights used are
// renormalised (the matrix palette divides by their sum; the DQ blend is normalised anyway).
#ifndef SKIN_INFLUENCES
#define SKIN_INFLUENCES 4
#endif

highp vec2 skinUV(highp float u, int joint) {
    return vec2((u + 0.5) / uSkinSize.x, (float(joint) + 0.5) / uSkinSize.y);
}

#if SKINNING == 1
// One joint's 3x4 matrix rows at U.
void skinRows(highp float u, int joint, out highp vec4 r0, out highp vec4 r1, out highp vec4 r2) {
#if SKIN_MP_FILTERED
    highp vec2 uv = skinUV(u, joint);
    r0 = texture(uSkin0, uv);
    r1 = texture(uSkin1, uv);
    r2 = texture(uSkin2, uv);
#else
    highp float f = floor(u);
    highp float a = u - f;
    int i0 = int(f);
    int i1 = min(i0 + 1, int(uSkinSize.x) - 1);
    r0 = mix(texelFetch(uSkin0, ivec2(i0, joint), 0), texelFetch(uSkin0, ivec2(i1, joint), 0), a);
    r1 = mix(texelFetch(uSkin1, ivec2(i0, joint), 0), texelFetch(uSkin1, ivec2(i1, joint), 0), a);
    r2 = mix(texelFetch(uSkin2, ivec2(i0, joint), 0), texelFetch(uSkin2, ivec2(i1, joint), 0), a);
#endif
}

// One influence added to the blended matrix rows. The influences are unrolled by hand below (as
// mobile compilers do with constant trip counts) so every counter sees the per-vertex work.
void addRows(highp vec3 anim, highp float joint, highp float weight, inout highp vec4 m0,
             inout highp vec4 m1, inout highp vec4 m2) {
    int j = int(joint + 0.5);
    highp vec4 r0, r1, r2;
    skinRows(anim.x, j, r0, r1, r2);
#if SKIN_BLEND
    highp vec4 q0, q1, q2;
    skinRows(anim.y, j, q0, q1, q2);
    r0 = mix(r0, q0, anim.z);
    r1 = mix(r1, q1, anim.z);
    r2 = mix(r2, q2, anim.z);
#endif
    m0 += weight * r0;
    m1 += weight * r1;
    m2 += weight * r2;
}

// anim = (U0, U1, blend weight); U1 and the weight are read only with SKIN_BLEND.
void skinCore(highp vec3 pos, highp vec3 nrm, highp vec4 joints, highp vec4 weights, highp vec3 anim,
              out highp vec3 outPos, out highp vec3 outNrm) {
    highp vec4 m0 = vec4(0.0);
    highp vec4 m1 = vec4(0.0);
    highp vec4 m2 = vec4(0.0);
    addRows(anim, joints.x, weights.x, m0, m1, m2);
    highp float wsum = weights.x;
#if SKIN_INFLUENCES > 1
    addRows(anim, joints.y, weights.y, m0, m1, m2);
    wsum += weights.y;
#endif
#if SKIN_INFLUENCES > 2
    addRows(anim, joints.z, weights.z, m0, m1, m2);
    addRows(anim, joints.w, weights.w, m0, m1, m2);
    wsum += weights.z + weights.w;
#endif
#if SKIN_INFLUENCES < 4
    m0 /= wsum;
    m1 /= wsum;
    m2 /= wsum;
#endif
    highp vec4 p = vec4(pos, 1.0);
    outPos = vec3(dot(m0, p), dot(m1, p), dot(m2, p));
    outNrm = normalize(vec3(dot(m0.xyz, nrm), dot(m1.xyz, nrm), dot(m2.xyz, nrm)));
}
#endif

#if SKINNING == 2
// One joint's filtered dual quaternion (and stretch) at U; not unit between samples.
void skinDQ(highp float u, int joint, out highp vec4 real, out highp vec4 dual, out highp vec3 stretch) {
    highp vec2 uv = skinUV(u, joint);
    real = texture(uSkin0, uv);
    dual = texture(uSkin1, uv);
#if SKIN_DQ_SCALE
    stretch = texture(uSkin2, uv).xyz;
#else
    stretch = vec3(1.0);
#endif
}

void skinPose(highp vec3 anim, int joint, out highp vec4 real, out highp vec4 dual, out highp vec3 stretch) {
    skinDQ(anim.x, joint, real, dual, stretch);
#if SKIN_BLEND
    highp vec4 real1, dual1;
    highp vec3 stretch1;
    skinDQ(anim.y, joint, real1, dual1, stretch1);
    // the second clip's sample may sit in the other hemisphere: align before mixing
    highp float s = dot(real, real1) < 0.0 ? -1.0 : 1.0;
    real = mix(real, s * real1, anim.z);
    dual = mix(dual, s * dual1, anim.z);
    stretch = mix(stretch, stretch1, anim.z);
#endif
}

// One more influence, sign-fixed against the first one's real part r0 (antipodality).
void addDQ(highp vec3 anim, highp float joint, highp float weight, highp vec4 r0, inout highp vec4 br,
           inout highp vec4 bd, inout highp vec3 bs) {
    highp vec4 r, d;
    highp vec3 s;
    skinPose(anim, int(joint + 0.5), r, d, s);
    highp float w = dot(r, r0) < 0.0 ? -weight : weight;
    br += w * r;
    bd += w * d;
    bs += weight * s;
}

void skinCore(highp vec3 pos, highp vec3 nrm, highp vec4 joints, highp vec4 weights, highp vec3 anim,
              out highp vec3 outPos, out highp vec3 outNrm) {
    highp vec4 r0, d0;
    highp vec3 s0;
    skinPose(anim, int(joints.x + 0.5), r0, d0, s0);
    highp vec4 br = weights.x * r0;
    highp vec4 bd = weights.x * d0;
    highp vec3 bs = weights.x * s0;
    highp float wsum = weights.x;
#if SKIN_INFLUENCES > 1
    addDQ(anim, joints.y, weights.y, r0, br, bd, bs);
    wsum += weights.y;
#endif
#if SKIN_INFLUENCES > 2
    addDQ(anim, joints.z, weights.z, r0, br, bd, bs);
    addDQ(anim, joints.w, weights.w, r0, br, bd, bs);
    wsum += weights.z + weights.w;
#endif
    bs /= wsum;
    highp float len = length(br);
    br /= len;
    bd /= len;
#if SKIN_DQ_SCALE
    highp vec3 p = pos * bs;
    highp vec3 n = nrm / bs;
#else
    highp vec3 p = pos;
    highp vec3 n = nrm;
#endif
    outPos = p + 2.0 * cross(br.xyz, cross(br.xyz, p) + br.w * p)
           + 2.0 * (br.w * bd.xyz - bd.w * br.xyz + cross(br.xyz, bd.xyz));
    outNrm = normalize(n + 2.0 * cross(br.xyz, cross(br.xyz, n) + br.w * n));
}
#endif

// The entry points: one pose at U, or (SKIN_BLEND) two poses at U0, U1 mixed by `blend`.
void skinVertex(highp vec3 pos, highp vec3 nrm, highp vec4 joints, highp vec4 weights, highp float u,
                out highp vec3 outPos, out highp vec3 outNrm) {
    skinCore(pos, nrm, joints, weights, vec3(u, u, 0.0), outPos, outNrm);
}

#if SKIN_BLEND
void skinVertexBlend(highp vec3 pos, highp vec3 nrm, highp vec4 joints, highp vec4 weights, highp float u0,
                     highp float u1, highp float blend, out highp vec3 outPos, out highp vec3 outNrm) {
    skinCore(pos, nrm, joints, weights, vec3(u0, u1, blend), outPos, outNrm);
}
#endif
