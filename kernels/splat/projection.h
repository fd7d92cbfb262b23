// Owns: the per-Gaussian math shared by the projection's forward (project.cl) and backward
// (project_bwd.cl): the trajectory at the frame's basis and the orthographic EWA covariance
// (docs/conventions.md), computed the same way in both so the backward differentiates exactly what the
// forward rendered. Defines: TRAJ_P, TRAJ_L (common/camera.h).
#ifndef VGR_PROJECTION_H
#define VGR_PROJECTION_H

#include "common/camera.h"
#include "common/quat.h"
#include "common/splat_constants.h"

// sum_j basis_j row_j over a row [NB_ROT,4] of rotation coefficients, four basis values a pass in two float8
// accumulators (as traj_sum3 in common/camera.h), then the tail.
inline float4 traj_sum4(__global const float* row, __global const float* basis) {
    float8 a0 = (float8)(0.f), a1 = (float8)(0.f);
    int j = 0;
    for (; j + 4 <= TRAJ_NB_ROT; j += 4) {
        const float4 b = vload4(0, basis + j);
        a0 += b.s00001111 * vload8(0, row + 4 * j);
        a1 += b.s22223333 * vload8(0, row + 4 * j + 8);
    }
    const float8 a = a0 + a1;
    float4 s = a.lo + a.hi;
    for (; j < TRAJ_NB_ROT; ++j) s += basis[j] * vload4(j, row);
    return s;
}

// mu(tau) = mean + sum_j basis_j pos_coefs_j; q(tau) = quat + sum_{j < NB_ROT} basis_j rot_coefs_j (unnormalised).
inline void trajectory_at(uint i, __global const float* means, __global const float* quats,
                          __global const float* pos_coefs, __global const float* rot_coefs,
                          __global const float* basis, float3* mu_out, float4* q_out) {
    *mu_out = position_at(i, means, pos_coefs, basis);
    *q_out = vload4(i, quats) + traj_sum4(rot_coefs + (size_t)i * (TRAJ_NB_ROT * 4), basis);
}

// Sigma = Rv R S S^T R^T Rv^T and cov2d = J Sigma J^T + lowpass, J = diag(W/2, H/2).
typedef struct {
    float4 qh;           // normalised quaternion
    float qn;            // 1 / |q|
    float R[9];          // rotation of qh, row-major
    float Wm[9];         // Rv R
    float U[9];          // Rv R S
    float s[3];          // exp(log_scales)
    float c00, c01, c11;  // 2D covariance
    float det;
} EwaCovariance;

// The screen covariance (low-passed) and its determinant from U = the first two rows of W R S (e->U, [6]
// values of type T: float, or float8 in projection_lanes.h), for an image of width x height. One definition
// for the scalar and the lanes EWA: the same math in either type.
#define VGR_EWA_SCREEN_COV(T, e, width, height)                                                               \
    do {                                                                                                    \
        const T* U_ = (e)->U;                                                                               \
        const T sxx_ = U_[0] * U_[0] + U_[1] * U_[1] + U_[2] * U_[2];                                         \
        const T sxy_ = U_[0] * U_[3] + U_[1] * U_[4] + U_[2] * U_[5];                                         \
        const T syy_ = U_[3] * U_[3] + U_[4] * U_[4] + U_[5] * U_[5];                                         \
        const float fx_ = 0.5f * (float)(width), fy_ = 0.5f * (float)(height);                              \
        (e)->c00 = fx_ * fx_ * sxx_ + VGR_LOWPASS;                                                          \
        (e)->c01 = fx_ * fy_ * sxy_;                                                                        \
        (e)->c11 = fy_ * fy_ * syy_ + VGR_LOWPASS;                                                          \
        (e)->det = (e)->c00 * (e)->c11 - (e)->c01 * (e)->c01;                                               \
    } while (0)

inline void ewa_covariance(float4 q, float3 log_scale, const float* V, int width, int height, EwaCovariance* e) {
    e->qn = rsqrt(max(dot(q, q), 1e-30f));
    e->qh = q * e->qn;
    quat_to_rot(e->qh.s0, e->qh.s1, e->qh.s2, e->qh.s3, e->R);
    const float3 s3 = exp(log_scale);
    e->s[0] = s3.x;
    e->s[1] = s3.y;
    e->s[2] = s3.z;
    for (int a = 0; a < 3; ++a)
        for (int c = 0; c < 3; ++c) {
            e->Wm[a * 3 + c] = V[a * 3 + 0] * e->R[0 * 3 + c] + V[a * 3 + 1] * e->R[1 * 3 + c] + V[a * 3 + 2] * e->R[2 * 3 + c];
            e->U[a * 3 + c] = e->Wm[a * 3 + c] * e->s[c];
        }
    VGR_EWA_SCREEN_COV(float, e, width, height);
}

// What project_forward (and its lanes form) writes for a culled Gaussian i besides its depth: no splat,
// no tiles, a depth key that sorts last.
inline void store_culled(uint i, __global float* out_uv, __global float* out_conic, __global float* out_extent,
                         __global float* out_opacity, __global int* out_rect, __global uint* out_ntiles,
                         __global uint* out_tile_mask, __global uint* out_depth_key) {
    vstore2((float2)(0.f, 0.f), i, out_uv);
    vstore3((float3)(0.f, 0.f, 0.f), i, out_conic);
    vstore2((float2)(-1.f, -1.f), i, out_extent);
    out_opacity[i] = 0.f;
    vstore4((int4)(0, 0, 0, 0), i, out_rect);
    out_ntiles[i] = 0u;
    out_tile_mask[i] = 0u;
    out_depth_key[i] = 0xffffffffu;
}

// The sigma up to which alpha = o exp(-sigma) can reach 1/255, with margins that cover the float rounding
// of sigma: log(255 o) (1 + 1e-3) + 1e-3 (<= 0: nowhere).
inline float alpha_reach(float o) {
    const float t = log(255.f * o);
    return t > 0.f ? t * 1.001f + 1e-3f : t;
}

// sigma = 0.5 co.x dx^2 + co.y dx dy + 0.5 co.z dy^2 (co.x, co.z > 0) minimised over dx in [ax, bx], dy in
// [ay, by]: 0 when the centre lies inside, else the smallest of the four edges' minima (along an edge
// with the other coordinate fixed at f, at d = -co.y f / co.x clamped to the edge). inv = 1 / co.x, 1 / co.z.
inline float sigma_edge_min(float a, float b, float c, float inv_a, float f, float lo, float hi) {
    const float d = clamp(-b * f * inv_a, lo, hi);
    return 0.5f * a * d * d + b * f * d + 0.5f * c * f * f;
}
inline float sigma_min_rect(float3 co, float2 inv, float ax, float bx, float ay, float by) {
    if (ax <= 0.f && bx >= 0.f && ay <= 0.f && by >= 0.f) return 0.f;
    float m = sigma_edge_min(co.x, co.y, co.z, inv.x, ay, ax, bx);    // dy = ay, dx along the edge
    m = min(m, sigma_edge_min(co.x, co.y, co.z, inv.x, by, ax, bx));  // dy = by
    m = min(m, sigma_edge_min(co.z, co.y, co.x, inv.y, ax, ay, by));  // dx = ax, dy along the edge
    m = min(m, sigma_edge_min(co.z, co.y, co.x, inv.y, bx, ay, by));  // dx = bx
    return m;
}

// Whether the splat at mu can reach alpha >= 1/255 (sigma <= reach, alpha_reach) at a pixel centre of
// tile (tx, ty). Its tile lists hold only such tiles, so a tile that only a corner of the splat's box
// overlaps costs no entry (about an eighth of a fitted model's entries).
inline bool splat_reaches_tile(float2 mu, float3 co, float2 inv, float reach, int tx, int ty) {
    const float x0 = (float)(tx * VGR_TILE_SIZE), y0 = (float)(ty * VGR_TILE_SIZE);
    const float span = (float)(VGR_TILE_SIZE - 1);
    return sigma_min_rect(co, inv, x0 - mu.x, x0 + span - mu.x, y0 - mu.y, y0 + span - mu.y) <= reach;
}

// The tiles of a splat's tile rectangle it reaches: project_forward writes them as a mask (bit
// (ty - rect.y) width + (tx - rect.x)) when the rectangle has at most 32 tiles, and emit_intersections
// follows the mask, or tests the tiles of a larger rectangle itself.
#define VGR_MASK_TILES 32
inline float2 conic_inv(float3 co) { return (float2)(1.f / co.x, 1.f / co.z); }
inline uint splat_tile_mask(int4 rect, float2 mu, float3 co, float reach) {
    const float2 inv = conic_inv(co);
    uint mask = 0u, bit = 1u;
    for (int ty = rect.y; ty < rect.w; ++ty)
        for (int tx = rect.x; tx < rect.z; ++tx, bit <<= 1)
            if (splat_reaches_tile(mu, co, inv, reach, tx, ty)) mask |= bit;
    return mask;
}
// How many tiles of the rectangle the splat reaches (any size of rectangle).
inline uint splat_tile_count(int4 rect, float2 mu, float3 co, float reach) {
    const float2 inv = conic_inv(co);
    uint count = 0u;
    for (int ty = rect.y; ty < rect.w; ++ty)
        for (int tx = rect.x; tx < rect.z; ++tx) count += splat_reaches_tile(mu, co, inv, reach, tx, ty) ? 1u : 0u;
    return count;
}

#endif
