// Owns: the weights pass of the rasterizer — the compositing weights of the last forward at chosen pixels
// (for reading tracks out of a model, docs/tracking.md). One work-item per point: the tile's list walked
// front to back at the pixel the point rounds to, with the forward's exact rules (alpha = min(0.99,
// opacity exp(-sigma)), skipped below 1/255, stop before the transmittance would fall under 1e-4), so
// sum_k w_k colour_k + T background is the rendered colour of that pixel. Up to K (Gaussian, weight) pairs
// in compositing order; the rest of the row is ~0 / 0.
#include "common/splat_constants.h"

__kernel void point_weights(const uint nq, const int width, const int height, const int tiles_x, const int K,
                            __global const float* points,     // [Q,2] x, y in pixels
                            __global const uint* ranges,      // [tiles,2]
                            __global const uint* sorted_k,    // [M]
                            __global const uint* isect_gid,   // [M]
                            __global const float* uv,         // [N,2]
                            __global const float* conic,      // [N,3]
                            __global const float* opacity,    // [N]
                            __global uint* out_ids,           // [Q,K]
                            __global float* out_w,            // [Q,K]
                            __global uint* out_count) {       // [Q] pairs written
    const uint q = get_global_id(0);
    if (q >= nq) return;
    const int px = clamp((int)rint(points[2 * q]), 0, width - 1), py = clamp((int)rint(points[2 * q + 1]), 0, height - 1);
    const uint tile = (uint)((py / VGR_TILE_SIZE) * tiles_x + px / VGR_TILE_SIZE);
    const uint start = ranges[2 * tile], end = ranges[2 * tile + 1];
    float T = 1.f;
    int c = 0;
    for (uint e = start; e < end && c < K; ++e) {
        const uint g = isect_gid[sorted_k[e]];
        const float2 mu = vload2(g, uv);
        const float3 co = vload3(g, conic);
        const float dx = (float)px - mu.x, dy = (float)py - mu.y;
        const float sigma = 0.5f * co.x * dx * dx + 0.5f * co.z * dy * dy + co.y * dx * dy;
        if (sigma < 0.f) continue;
        const float alpha = fmin(VGR_MAX_ALPHA, opacity[g] * exp(-sigma));
        if (alpha < VGR_MIN_ALPHA) continue;
        const float next_T = T * (1.f - alpha);
        if (next_T < VGR_MIN_TRANSMITTANCE) break;
        out_ids[(size_t)q * K + c] = g;
        out_w[(size_t)q * K + c] = alpha * T;
        ++c;
        T = next_T;
    }
    out_count[q] = (uint)c;
    for (int k = c; k < K; ++k) {
        out_ids[(size_t)q * K + k] = 0xffffffffu;
        out_w[(size_t)q * K + k] = 0.f;
    }
}
