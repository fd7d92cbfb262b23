// Owns: forward rasterization. One work-group per 16x16 tile, one work-item per pixel, compositing the
// tile's list front to back (docs/conventions.md). Gaussians are loaded in batches of 256 into local memory
// (uv, conic, opacity, colour, depth); extra channels are read from global memory. The work-group stops
// early when every pixel is done (a local counter; no OpenCL 2 work-group functions needed).
// Saves for the backward: final transmittance T [H,W] and n_contrib [H,W] (list entries walked).
// Defines: CHANNELS (extra channels C, may be 0).
#include "common/splat_constants.h"

#define FWD_BATCH VGR_TILE_PIXELS

__kernel __attribute__((reqd_work_group_size(VGR_TILE_SIZE, VGR_TILE_SIZE, 1)))
void rasterize_forward(const int width, const int height, const int tiles_x,
                       const float4 background,               // r, g, b, depth
                       __global const uint* ranges,           // [tiles,2]
                       __global const uint* sorted_k,         // [M] entry index, tile-sorted
                       __global const uint* isect_gid,        // [M]
                       __global const float* uv,              // [N,2]
                       __global const float* depth,           // [N]
                       __global const float* conic,           // [N,3]
                       __global const float* opacity,         // [N]
                       __global const float* colors,          // [N,3]
                       __global const float* extras,          // [N,C]
                       __global float* out_color,             // [3,H,W]
                       __global float* out_depth,             // [H,W]
                       __global float* out_alpha,             // [H,W]
                       __global float* out_extras,            // [C,H,W]
                       __global float* out_T,                 // [H,W]
                       __global uint* out_ncontrib) {         // [H,W]
    __local float2 l_uv[FWD_BATCH];
    __local float4 l_co[FWD_BATCH];  // conic a, b, c, opacity
    __local float4 l_cz[FWD_BATCH];  // colour r, g, b, depth
    __local uint l_gid[FWD_BATCH];
    __local int l_done;

    const int lx = get_local_id(0), ly = get_local_id(1);
    const int lid = ly * VGR_TILE_SIZE + lx;
    const int tx = get_group_id(0), ty = get_group_id(1);
    const int px = tx * VGR_TILE_SIZE + lx, py = ty * VGR_TILE_SIZE + ly;
    const bool inside = px < width && py < height;
    const uint tile = (uint)(ty * tiles_x + tx);
    const uint start = ranges[2 * tile], end = ranges[2 * tile + 1];
    const uint n = end > start ? end - start : 0u;

    float T = 1.f;
    float3 acc = (float3)(0.f, 0.f, 0.f);
    float acc_d = 0.f;
#if CHANNELS > 0
    float acc_e[CHANNELS];
    for (int c = 0; c < CHANNELS; ++c) acc_e[c] = 0.f;
#endif
    bool done = !inside;
    uint walked = 0;
    const float fx = (float)px, fy = (float)py;

    for (uint base = 0; base < n; base += FWD_BATCH) {
        barrier(CLK_LOCAL_MEM_FENCE);
        if (lid == 0) l_done = 0;
        barrier(CLK_LOCAL_MEM_FENCE);
        if (done) atomic_inc(&l_done);
        const uint idx = base + (uint)lid;
        if (idx < n) {
            const uint g = isect_gid[sorted_k[start + idx]];
            l_gid[lid] = g;
            l_uv[lid] = vload2(g, uv);
            const float3 co = vload3(g, conic);
            l_co[lid] = (float4)(co, opacity[g]);
            l_cz[lid] = (float4)(vload3(g, colors), depth[g]);
        }
        barrier(CLK_LOCAL_MEM_FENCE);
        if (l_done == VGR_TILE_PIXELS) break;
        const uint count = min((uint)FWD_BATCH, n - base);
        for (uint j = 0; j < count && !done; ++j) {
            const float2 d = (float2)(fx, fy) - l_uv[j];
            const float4 co = l_co[j];
            const float sigma = 0.5f * (co.x * d.x * d.x + co.z * d.y * d.y) + co.y * d.x * d.y;
            if (sigma < 0.f) continue;
            const float alpha = min(VGR_MAX_ALPHA, co.w * exp(-sigma));
            if (alpha < VGR_MIN_ALPHA) continue;
            const float next_T = T * (1.f - alpha);
            if (next_T < VGR_MIN_TRANSMITTANCE) {
                done = true;
                walked = base + j;
                break;
            }
            const float w = alpha * T;
            const float4 cz = l_cz[j];
            acc += w * cz.xyz;
            acc_d += w * cz.w;
#if CHANNELS > 0
            const uint g = l_gid[j];
            for (int c = 0; c < CHANNELS; ++c) acc_e[c] += w * extras[g * CHANNELS + c];
#endif
            T = next_T;
        }
        if (!done) walked = base + count;
    }
    if (!inside) return;
    const int pix = py * width + px;
    const int hw = width * height;
    out_color[pix] = acc.x + T * background.x;
    out_color[hw + pix] = acc.y + T * background.y;
    out_color[2 * hw + pix] = acc.z + T * background.z;
    out_depth[pix] = acc_d + T * background.w;
    out_alpha[pix] = 1.f - T;
    out_T[pix] = T;
    out_ncontrib[pix] = walked;
#if CHANNELS > 0
    for (int c = 0; c < CHANNELS; ++c) out_extras[c * hw + pix] = acc_e[c];
#endif
}
