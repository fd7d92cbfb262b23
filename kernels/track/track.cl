// Owns: the dense-tracking read-out of a fitted model (METHOD.md, "dense tracking"; docs/tracking.md). The
// rasterizer's weights pass (splat/weights.cl) gives, at each query pixel, the Gaussians composited there
// and their weights; track_blend averages their projected trajectories (u, v in pixels, z) with those
// weights at every frame, track_blend_robust takes the trimmed mean of their motion around its weighted
// median instead (the default read-out, docs/tracking.md "The blend"); track_sample reads rendered maps
// (depth, alpha) at tracked positions.
// Defines: TRAJ_P, TRAJ_L.
#include "common/camera.h"
#include "track/track_constants.h"

// Bilinear samples of C planes and one more plane (alpha, or depth) at Q points; positions are clamped to
// the image. out[q, c] for c < C from maps, out[q, C] from last.
__kernel void track_sample(const uint nq, const int C, const int width, const int height,
                           __global const float* points,  // [Q,2] x, y in pixels
                           __global const float* maps,    // [C,H,W]
                           __global const float* last,    // [H,W]
                           __global float* out) {         // [Q,C+1]
    const uint q = get_global_id(0);
    if (q >= nq) return;
    const float x = clamp(points[2 * q], 0.f, (float)(width - 1));
    const float y = clamp(points[2 * q + 1], 0.f, (float)(height - 1));
    const int x0 = min((int)floor(x), width - 1), y0 = min((int)floor(y), height - 1);
    const int x1 = min(x0 + 1, width - 1), y1 = min(y0 + 1, height - 1);
    const float fx = x - (float)x0, fy = y - (float)y0;
    const float w00 = (1.f - fx) * (1.f - fy), w10 = fx * (1.f - fy), w01 = (1.f - fx) * fy, w11 = fx * fy;
    const size_t hw = (size_t)width * height;
    const size_t p00 = (size_t)y0 * width + x0, p10 = (size_t)y0 * width + x1;
    const size_t p01 = (size_t)y1 * width + x0, p11 = (size_t)y1 * width + x1;
    for (int c = 0; c <= C; ++c) {
        __global const float* m = c < C ? maps + (size_t)c * hw : last;
        out[(size_t)q * (C + 1) + c] = w00 * m[p00] + w10 * m[p10] + w01 * m[p01] + w11 * m[p11];
    }
}

// A position's pixel (u, v) and depth: the model's orthographic camera, pixel centres at integers.
inline float3 track_pixel(const float3 mu, const int width, const int height) {
    return (float3)((mu.x + 1.f) * 0.5f * (float)width - 0.5f, (mu.y + 1.f) * 0.5f * (float)height - 0.5f, mu.z);
}

// The weighted mean trajectory of each query's Gaussians (weights from the weights pass, gated on the host;
// 0 = left out): out[q, t] = sum_k w_k (u, v, z)_k(t) / sum_k w_k, or (0, 0, 0, 0) when no weight is left.
// out's 4th value is sum_k w_k. One work-item per (query, target time).
__kernel void track_blend(const uint nq, const int K, const int T, const int width, const int height,
                          __global const uint* ids,         // [Q,K]
                          __global const float* weights,    // [Q,K]
                          __global const float* means,      // [N,3]
                          __global const float* pos_coefs,  // [N,NB,3]
                          __global const float* basis,      // [T,NB]
                          __global float* out) {            // [Q,T,4]
    const uint q = get_global_id(0);
    const int t = get_global_id(1);
    if (q >= nq || t >= T) return;
    float3 acc = (float3)(0.f, 0.f, 0.f);
    float ws = 0.f;
    for (int k = 0; k < K; ++k) {
        const float w = weights[(size_t)q * K + k];
        if (w <= 0.f) continue;
        const uint i = ids[(size_t)q * K + k];
        const float3 mu = position_at(i, means, pos_coefs, basis + (size_t)t * TRAJ_NB);
        acc += w * track_pixel(mu, width, height);
        ws += w;
    }
    const float inv = ws > 0.f ? 1.f / ws : 0.f;
    vstore4((float4)(acc * inv, ws), (size_t)q * T + t, out);
}

// The weighted median of v[0..n) (weights w, total wsum > 0): the smallest value at which the weight of
// the values up to it reaches half the total. order[] is scratch.
inline float weighted_median(const int n, const float* v, const float* w, const float wsum, int* order) {
    for (int k = 0; k < n; ++k) {  // insertion sort of the indices by value (n <= VGR_TRACK_MAX_K)
        int j = k;
        while (j > 0 && v[order[j - 1]] > v[k]) {
            order[j] = order[j - 1];
            --j;
        }
        order[j] = k;
    }
    float c = 0.f;
    for (int k = 0; k < n; ++k) {
        c += w[order[k]];
        if (c >= 0.5f * wsum) return v[order[k]];
    }
    return v[order[n - 1]];
}

// The robust blend of each query's Gaussians (weights from the weights pass, gated on the host; 0 = left
// out). Per (query, frame t): the Gaussians' motion from the query's frame, d_k = (u, v)_k(t) - (u, v)_k(t_q)
// in pixels (qframe < 0: their positions (u, v)_k(t) instead); m = the weighted median of the d_k, per
// axis; the inliers are the d_k within `trim` px of m. out[q, t] = (the inliers' weighted mean d, their
// weighted mean depth z_k(t), their weight), or (m, the weighted median z, the total weight) when trim <= 0;
// (0, 0, 0, 0) when no weight is left. A minority of Gaussians drawn at the query that move another way
// (a fit's stray or background ones) then does not drag the point between the two motions, as the weighted
// mean (track_blend) does. One work-item per (query, target time); K <= VGR_TRACK_MAX_K. Its private arrays
// (1.3 KB a work-item) live in scratch memory on GPUs: it runs once per query and frame of a read-out, not in
// a training step.
__kernel void track_blend_robust(const uint nq, const int K, const int T, const int width, const int height,
                                 const float trim,
                                 __global const uint* ids,         // [Q,K]
                                 __global const float* weights,    // [Q,K]
                                 __global const int* qframes,      // [Q] query frame, or -1 (positions)
                                 __global const float* means,      // [N,3]
                                 __global const float* pos_coefs,  // [N,NB,3]
                                 __global const float* basis,      // [T,NB]
                                 __global float* out) {            // [Q,T,4]
    const uint q = get_global_id(0);
    const int t = get_global_id(1);
    if (q >= nq || t >= T) return;
    float du[VGR_TRACK_MAX_K], dv[VGR_TRACK_MAX_K], dz[VGR_TRACK_MAX_K], w[VGR_TRACK_MAX_K];
    int order[VGR_TRACK_MAX_K];
    const int tq = qframes[q];
    int n = 0;
    float wsum = 0.f;
    for (int k = 0; k < K && k < VGR_TRACK_MAX_K; ++k) {
        const float wk = weights[(size_t)q * K + k];
        if (wk <= 0.f) continue;
        const uint i = ids[(size_t)q * K + k];
        const float3 p = track_pixel(position_at(i, means, pos_coefs, basis + (size_t)t * TRAJ_NB), width, height);
        const float3 p0 = tq >= 0 ? track_pixel(position_at(i, means, pos_coefs, basis + (size_t)tq * TRAJ_NB), width, height)
                                  : (float3)(0.f, 0.f, 0.f);
        du[n] = p.x - p0.x;
        dv[n] = p.y - p0.y;
        dz[n] = p.z;
        w[n] = wk;
        wsum += wk;
        ++n;
    }
    float4 r = (float4)(0.f, 0.f, 0.f, 0.f);
    if (n > 0) {
        const float mu_ = weighted_median(n, du, w, wsum, order), mv = weighted_median(n, dv, w, wsum, order);
        if (trim > 0.f) {
            float su = 0.f, sv = 0.f, sz = 0.f, sw = 0.f;
            for (int k = 0; k < n; ++k) {
                const float eu = du[k] - mu_, ev = dv[k] - mv;
                if (eu * eu + ev * ev > trim * trim) continue;
                su += w[k] * du[k];
                sv += w[k] * dv[k];
                sz += w[k] * dz[k];
                sw += w[k];
            }
            // The median lies within the data's range per axis, not always at a point: with no inlier, the median.
            r = sw > 0.f ? (float4)(su / sw, sv / sw, sz / sw, sw) : (float4)(mu_, mv, weighted_median(n, dz, w, wsum, order), wsum);
        } else {
            r = (float4)(mu_, mv, weighted_median(n, dz, w, wsum, order), wsum);
        }
    }
    vstore4(r, (size_t)q * T + t, out);
}
