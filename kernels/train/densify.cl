// Owns: densification on the device (3DGS-style, METHOD.md): gradient statistics, the per-Gaussian
// decision (keep, prune, clone, split), the row copy into the new arrays at scanned offsets (Adam moments
// kept for survivors and zeroed for new Gaussians), the split children's positions and scales, and the
// opacity reset. No host copy of the parameters.
#include "common/quat.h"

#define ACT_PRUNE 0
#define ACT_KEEP 1
#define ACT_CLONE 2
#define ACT_SPLIT 3

// accum += grad2d_norm, denom += 1 where the Gaussian was visible (grad2d_norm > 0).
__kernel void densify_stats(const uint n,
                            __global const float* grad2d,  // [N]
                            __global float* accum,         // [N]
                            __global float* denom) {       // [N]
    const uint i = get_global_id(0);
    if (i >= n) return;
    const float g = grad2d[i];
    if (g > 0.f) {
        accum[i] += g;
        denom[i] += 1.f;
    }
}

__kernel void densify_decide(const uint n, const float grad_threshold, const float split_scale,
                             const float min_opacity, const float max_scale, const int grow,
                             __global const float* accum,           // [N]
                             __global const float* denom,           // [N]
                             __global const float* log_scales,      // [N,3]
                             __global const float* opacity_logits,  // [N]
                             __global uchar* action,                // [N]
                             __global uint* count) {                // [N] output rows of Gaussian i
    const uint i = get_global_id(0);
    if (i >= n) return;
    const float3 s = exp(vload3(i, log_scales));
    const float smax = fmax(s.x, fmax(s.y, s.z));
    const float o = 1.f / (1.f + exp(-opacity_logits[i]));
    uchar a = ACT_KEEP;
    if (o < min_opacity || smax > max_scale || !isfinite(smax) || !isfinite(o)) a = ACT_PRUNE;
    else if (grow && denom[i] > 0.f && accum[i] / denom[i] >= grad_threshold) a = smax <= split_scale ? ACT_CLONE : ACT_SPLIT;
    action[i] = a;
    count[i] = a == ACT_PRUNE ? 0u : (a == ACT_KEEP ? 1u : 2u);
}

// Copies row i of `in` [N,width] to its output rows of `out` [N',width]. moments != 0: an Adam moment array,
// zero for new rows (the clone's second row, both split children).
__kernel void densify_copy(const uint n, const int width, const int moments,
                           __global const uchar* action,   // [N]
                           __global const uint* offsets,   // [N] exclusive scan of count
                           __global const float* in,       // [N,width]
                           __global float* out) {          // [N',width]
    const uint i = get_global_id(0);
    if (i >= n) return;
    const uchar a = action[i];
    if (a == ACT_PRUNE) return;
    const uint o = offsets[i];
    const int rows = a == ACT_KEEP ? 1 : 2;
    for (int r = 0; r < rows; ++r) {
        const bool fresh = moments && (a == ACT_SPLIT || r == 1);
        for (int c = 0; c < width; ++c) out[(size_t)(o + r) * width + c] = fresh ? 0.f : in[(size_t)i * width + c];
    }
}

inline float hash_uniform(uint x) {
    x ^= x >> 16;
    x *= 0x7feb352dU;
    x ^= x >> 15;
    x *= 0x846ca68bU;
    x ^= x >> 16;
    return ((float)(x >> 8) + 0.5f) * (1.f / 16777216.f);
}

inline float hash_normal(uint a, uint b) {
    const float u1 = hash_uniform(a), u2 = hash_uniform(b);
    return sqrt(-2.f * log(u1)) * cos(6.2831853f * u2);
}

// Split children: centre drawn from the parent's Gaussian (mean + R S eps), scales / 1.6.
__kernel void densify_split(const uint n, const uint seed,
                            __global const uchar* action,     // [N]
                            __global const uint* offsets,     // [N]
                            __global float* means,            // [N',3] (new arrays)
                            __global const float* quats,      // [N',4]
                            __global float* log_scales) {     // [N',3]
    const uint i = get_global_id(0);
    if (i >= n || action[i] != ACT_SPLIT) return;
    const uint o = offsets[i];
    const float4 q = vload4(o, quats);
    const float qn = rsqrt(max(dot(q, q), 1e-30f));
    float R[9];
    quat_to_rot(q.s0 * qn, q.s1 * qn, q.s2 * qn, q.s3 * qn, R);
    const float3 s = exp(vload3(o, log_scales));
    for (int r = 0; r < 2; ++r) {
        const uint row = o + (uint)r;
        const uint base = (seed * 2654435761u) ^ (row * 0x9e3779b9u);
        const float3 e = (float3)(hash_normal(base + 1u, base + 2u), hash_normal(base + 3u, base + 4u),
                                  hash_normal(base + 5u, base + 6u)) * s;
        const float3 d = (float3)(R[0] * e.x + R[1] * e.y + R[2] * e.z, R[3] * e.x + R[4] * e.y + R[5] * e.z,
                                  R[6] * e.x + R[7] * e.y + R[8] * e.z);
        vstore3(vload3(row, means) + d, row, means);
        vstore3(vload3(row, log_scales) - log(1.6f), row, log_scales);
    }
}

__kernel void opacity_reset(const uint n, const float max_logit, __global float* opacity_logits) {  // [N]
    const uint i = get_global_id(0);
    if (i < n) opacity_logits[i] = fmin(opacity_logits[i], max_logit);
}
