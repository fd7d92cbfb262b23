// Owns: backward rasterization, atomic-free. One work-group per 16x16 tile, 256 work-items.
// The tile's list is walked front to back in batches of BWD_BATCH Gaussians (B), in three phases:
//  1. one work-item per pixel replays the forward compositing for the batch (same T as the forward) and
//     stores, per (Gaussian, pixel) pair, the blend weight w = alpha*T and v_sigma = dL/dsigma in local
//     memory (l_w, l_vs: [B,256]). dL/dalpha = T P - Q / (1 - alpha), with P the Gaussian's colour (and
//     depth, attached extras) dotted with the pixel's upstream gradients and Q the same dot product of what
//     lies behind it, vC . (C_out - A_inclusive) - vA T_final: one running value per pixel, started from
//     the forward's outputs and lowered by w P at each Gaussian.
//  2. work-item (b, lane) of (B, 256/B) sums over the tile's 256 pixels the components k = lane,
//     lane + 256/B, ... of Gaussian b: colour (3), depth (1), extras (C) from w and the upstream gradients,
//     and six moments of v_sigma (1, dx, dy, dx^2, dx dy, dy^2), into l_comp [B, NCOMP].
//  3. work-item b < B turns them into the entry's gradient record (v_uv, v_conic, v_opacity, v_colour,
//     v_depth, v_extras; kernels/common/splat_constants.h) and writes it at the entry's emission index.
// Extras are blended with opacity detached: they add nothing to v_sigma — except channels [ATT0, ATT0 + NATT)
// (attached: labels in the trainer), whose gradient reaches the weights as colour's does (their background is 0,
// and their part of Q starts from the forward's extras output).
// Default (GRAD_ATOMIC=0), no atomics: every entry's record is written exactly once, and project_backward
// sums each Gaussian's records in a fixed order, so gradients are deterministic on every device. With
// GRAD_ATOMIC=1 the records are added into per-Gaussian accumulators instead (atomics.h), which needs no
// [M,REC] buffer; the host picks that where the device has native float atomics.
// Defines: CHANNELS (C), BWD_BATCH (B, a power of two dividing 256; chosen from the device's local memory),
// DEPTH_DETACHED (1: the depth map's gradient reaches each Gaussian's depth only, not its weights — depth
// blended with opacity detached, like the extra channels; docs/conventions.md), ATT0 and NATT (the attached
// extra channels; NATT 0: none, at most 8).
#ifndef DEPTH_DETACHED
#define DEPTH_DETACHED 0
#endif
#include "splat/grad_record.h"

#define NCOMP (10 + CHANNELS)
#define LANES (VGR_TILE_PIXELS / BWD_BATCH)

__kernel __attribute__((reqd_work_group_size(VGR_TILE_SIZE, VGR_TILE_SIZE, 1)))
void rasterize_backward(const int width, const int height, const int tiles_x,
                        __global const uint* ranges,           // [tiles,2]
                        __global const uint* sorted_k,         // [M]
                        __global const uint* isect_gid,        // [M]
                        __global const float* uv,              // [N,2]
                        __global const float* depth,           // [N]
                        __global const float* conic,           // [N,3]
                        __global const float* opacity,         // [N]
                        __global const float* colors,          // [N,3]
                        __global const float* extras,          // [N,C] (read for the attached channels only)
                        __global const float* out_color,       // [3,H,W] forward output
                        __global const float* out_depth,       // [H,W]   forward output
                        __global const float* out_T,           // [H,W]   forward output
                        __global const uint* out_ncontrib,     // [H,W]   forward output
                        __global const float* out_extras,      // [C,H,W] forward output (attached channels)
                        __global const float* v_color,         // [3,H,W]
                        __global const float* v_depth,         // [H,W]
                        __global const float* v_alpha,         // [H,W]
                        __global const float* v_extras,        // [C,H,W]
                        __global float* records,                // [M,REC0] by emission index (grad_record.h)
                        __global float* records1,               // [M,REC_CG] channel groups 1..3
                        __global float* records2,               //   (REC_GROUPS > 1; else unused)
                        __global float* records3) {
    __local float2 l_uv[BWD_BATCH];
    __local float4 l_co[BWD_BATCH];  // conic a, b, c, opacity
    __local float4 l_cz[BWD_BATCH];  // colour, depth
    __local float l_ea[BWD_BATCH * NATT1];  // attached extras
    __local float l_w[BWD_BATCH * VGR_TILE_PIXELS];
    __local float l_vs[BWD_BATCH * VGR_TILE_PIXELS];
    __local float4 l_up[VGR_TILE_PIXELS];  // upstream v_colour, v_depth per pixel (0 outside the image)
    __local float l_comp[BWD_BATCH * NCOMP];
    __local uint l_max;

    const int lx = get_local_id(0), ly = get_local_id(1);
    const int lid = ly * VGR_TILE_SIZE + lx;
    const int tx = get_group_id(0), ty = get_group_id(1);
    const int px = tx * VGR_TILE_SIZE + lx, py = ty * VGR_TILE_SIZE + ly;
    const bool inside = px < width && py < height;
    const uint tile = (uint)(ty * tiles_x + tx);
    const uint start = ranges[2 * tile], end = ranges[2 * tile + 1];
    const uint n = end > start ? end - start : 0u;
    const int hw = width * height;
    const int pix = py * width + px;

    // Per-pixel state from the forward.
    float vD = 0.f, Q = 0.f;
    float3 vC = (float3)(0.f, 0.f, 0.f);
    uint ncontrib = 0;
    if (inside) {
        ncontrib = out_ncontrib[pix];
        vC = (float3)(v_color[pix], v_color[hw + pix], v_color[2 * hw + pix]);
        vD = v_depth[pix];
        Q = dot(vC, (float3)(out_color[pix], out_color[hw + pix], out_color[2 * hw + pix])) -
            v_alpha[pix] * out_T[pix];
#if !DEPTH_DETACHED
        Q += vD * out_depth[pix];
#endif
    }
    float vE_a[NATT1];
    for (int c = 0; c < NATT; ++c) {
        vE_a[c] = inside ? v_extras[(ATT0 + c) * hw + pix] : 0.f;
        if (inside) Q += vE_a[c] * out_extras[(ATT0 + c) * hw + pix];
    }
    l_up[lid] = (float4)(vC, vD);
    if (lid == 0) l_max = 0;
    barrier(CLK_LOCAL_MEM_FENCE);
    atomic_max(&l_max, ncontrib);
    barrier(CLK_LOCAL_MEM_FENCE);
    const uint walk = min(l_max, n);

    float T = 1.f;
    const float fx = (float)px, fy = (float)py;

    for (uint base = 0; base < walk; base += BWD_BATCH) {
        barrier(CLK_LOCAL_MEM_FENCE);
        if (lid < BWD_BATCH) {
            const uint idx = base + (uint)lid;
            if (idx < n) {
                const uint g = isect_gid[sorted_k[start + idx]];
                l_uv[lid] = vload2(g, uv);
                l_co[lid] = (float4)(vload3(g, conic), opacity[g]);
                l_cz[lid] = (float4)(vload3(g, colors), depth[g]);
                for (int c = 0; c < NATT; ++c) l_ea[lid * NATT1 + c] = extras[(size_t)g * CHANNELS + ATT0 + c];
            } else {
                for (int c = 0; c < NATT; ++c) l_ea[lid * NATT1 + c] = 0.f;
                l_uv[lid] = (float2)(0.f, 0.f);
                l_co[lid] = (float4)(0.f, 0.f, 0.f, 0.f);
                l_cz[lid] = (float4)(0.f, 0.f, 0.f, 0.f);
            }
        }
        barrier(CLK_LOCAL_MEM_FENCE);

        // Phase 1: per pixel, replay the batch.
        for (int j = 0; j < BWD_BATCH; ++j) {
            float w = 0.f, vs = 0.f;
            if (base + (uint)j < ncontrib) {
                const float2 d = (float2)(fx, fy) - l_uv[j];
                const float4 co = l_co[j];
                const float sigma = 0.5f * (co.x * d.x * d.x + co.z * d.y * d.y) + co.y * d.x * d.y;
                if (sigma >= 0.f) {
                    const float a0 = co.w * exp(-sigma);
                    const float alpha = min(VGR_MAX_ALPHA, a0);
                    if (alpha >= VGR_MIN_ALPHA) {
                        const float4 cz = l_cz[j];
                        w = alpha * T;
#if DEPTH_DETACHED
                        float P = dot(vC, cz.xyz);
#else
                        float P = dot(vC, cz.xyz) + vD * cz.w;
#endif
                        for (int c = 0; c < NATT; ++c) P += vE_a[c] * l_ea[j * NATT1 + c];
                        Q -= w * P;
                        const float v_al = T * P - Q / (1.f - alpha);
                        vs = a0 < VGR_MAX_ALPHA ? -v_al * alpha : 0.f;
                        T *= (1.f - alpha);
                    }
                }
            }
            l_w[j * VGR_TILE_PIXELS + lid] = w;
            l_vs[j * VGR_TILE_PIXELS + lid] = vs;
        }
        barrier(CLK_LOCAL_MEM_FENCE);

        // Phase 2: per (Gaussian, lane), sum components over the tile's pixels.
        {
            const int b = lid / LANES, lane = lid % LANES;
            const float2 mu = l_uv[b];
            for (int k = lane; k < NCOMP; k += LANES) {
                float sum = 0.f;
                const __local float* wv = l_w + b * VGR_TILE_PIXELS;
                const __local float* sv = l_vs + b * VGR_TILE_PIXELS;
                if (k < 4) {
                    for (int p = 0; p < VGR_TILE_PIXELS; ++p) sum += wv[p] * ((__local float*)&l_up[p])[k];
                } else if (k < 4 + CHANNELS) {
                    const int c = k - 4;
                    for (int p = 0; p < VGR_TILE_PIXELS; ++p) {
                        const float wp = wv[p];
                        if (wp != 0.f) {
                            const int qx = tx * VGR_TILE_SIZE + (p % VGR_TILE_SIZE);
                            const int qy = ty * VGR_TILE_SIZE + (p / VGR_TILE_SIZE);
                            sum += wp * v_extras[c * hw + qy * width + qx];
                        }
                    }
                } else {
                    const int m = k - 4 - CHANNELS;  // 0: 1, 1: dx, 2: dy, 3: dx^2, 4: dx dy, 5: dy^2
                    for (int p = 0; p < VGR_TILE_PIXELS; ++p) {
                        const float dx = (float)(tx * VGR_TILE_SIZE + (p % VGR_TILE_SIZE)) - mu.x;
                        const float dy = (float)(ty * VGR_TILE_SIZE + (p / VGR_TILE_SIZE)) - mu.y;
                        const float f = m == 0 ? 1.f : m == 1 ? dx : m == 2 ? dy : m == 3 ? dx * dx : m == 4 ? dx * dy : dy * dy;
                        sum += sv[p] * f;
                    }
                }
                l_comp[b * NCOMP + k] = sum;
            }
        }
        barrier(CLK_LOCAL_MEM_FENCE);

        // Phase 3: one work-item per Gaussian writes its entry's record.
        if (lid < BWD_BATCH && base + (uint)lid < n) {
            const int b = lid;
            const uint k = sorted_k[start + base + b];
            const uint g = isect_gid[k];
            const __local float* cp = l_comp + b * NCOMP;
            const float4 co = l_co[b];
            const float m0 = cp[4 + CHANNELS], m1 = cp[5 + CHANNELS], m2 = cp[6 + CHANNELS];
            const float m3 = cp[7 + CHANNELS], m4 = cp[8 + CHANNELS], m5 = cp[9 + CHANNELS];
            const size_t row = GRAD_ATOMIC ? (size_t)g : (size_t)k;
            PUT(row, VGR_REC_UV + 0, -(co.x * m1 + co.y * m2));
            PUT(row, VGR_REC_UV + 1, -(co.y * m1 + co.z * m2));
            PUT(row, VGR_REC_CONIC + 0, 0.5f * m3);
            PUT(row, VGR_REC_CONIC + 1, m4);
            PUT(row, VGR_REC_CONIC + 2, 0.5f * m5);
            PUT(row, VGR_REC_OPACITY, co.w > 0.f ? -m0 / co.w : 0.f);
            PUT(row, VGR_REC_COLOR + 0, cp[0]);
            PUT(row, VGR_REC_COLOR + 1, cp[1]);
            PUT(row, VGR_REC_COLOR + 2, cp[2]);
            PUT(row, VGR_REC_DEPTH, cp[3]);
            for (int c = 0; c < CHANNELS; ++c) PUT(row, VGR_REC_EXTRAS + c, cp[4 + c]);
        }
    }

    // Entries no pixel walked get a zero record (the atomic accumulators start at zero).
    for (uint idx = walk + (uint)lid; !GRAD_ATOMIC && idx < n; idx += VGR_TILE_PIXELS) {
        ZERO_RECORD(sorted_k[start + idx]);
    }
}
