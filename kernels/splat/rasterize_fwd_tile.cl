// Owns: forward rasterization, "tile" variant for CPU devices. One work-item per 16x16 tile (work-group
// of 1): for each of the tile's 16 rows it walks the tile's list front to back, updating the row's 16
// pixels as one float16 (lane = column), so the math runs in SIMD registers without barriers or local
// memory, and a row stops as soon as its 16 pixels are done. Rows go outermost so the per-work-item
// state stays small (one row of accumulators), which rusticl needs with many extra channels. Same outputs and
// semantics as rasterize_forward (rasterize_fwd.cl); the host picks the variant per device.
// Defines: CHANNELS.
#include "common/splat_constants.h"

#define TS VGR_TILE_SIZE

__kernel void rasterize_forward_tile(const int width, const int height, const int tiles_x,
                                     const float4 background,          // r, g, b, depth
                                     __global const uint* ranges,      // [tiles,2]
                                     __global const uint* sorted_k,    // [M]
                                     __global const uint* isect_gid,   // [M]
                                     __global const float* uv,         // [N,2]
                                     __global const float* depth,      // [N]
                                     __global const float* conic,      // [N,3]
                                     __global const float* extent,     // [N,2]
                                     __global const float* opacity,    // [N]
                                     __global const float* colors,     // [N,3]
                                     __global const float* extras,     // [N,C]
                                     __global float* out_color,        // [3,H,W]
                                     __global float* out_depth,        // [H,W]
                                     __global float* out_alpha,        // [H,W]
                                     __global float* out_extras,       // [C,H,W]
                                     __global float* out_T,            // [H,W]
                                     __global uint* out_ncontrib) {    // [H,W]
    const int tx = get_global_id(0), ty = get_global_id(1);
    const int tiles_y = (height + TS - 1) / TS;
    if (tx >= tiles_x || ty >= tiles_y) return;
    const uint tile = (uint)(ty * tiles_x + tx);
    const uint start = ranges[2 * tile], end = ranges[2 * tile + 1];
    const int x0 = tx * TS, y0 = ty * TS;
    const float16 xs = (float16)(0.f, 1.f, 2.f, 3.f, 4.f, 5.f, 6.f, 7.f, 8.f, 9.f, 10.f, 11.f, 12.f, 13.f, 14.f,
                                 15.f) + (float)x0;
    const int16 lane_ok = xs < (float)width;  // -1 where the column is inside

    const uint n = end > start ? end - start : 0u;
    const int hw = width * height;
    const float xlo = (float)x0, xhi = (float)(x0 + TS - 1);
    for (int r = 0; r < TS; ++r) {
        const int py = y0 + r;
        if (py >= height) break;
        const float fy = (float)py;
        float16 T = (float16)(1.f), accR = (float16)(0.f), accG = (float16)(0.f), accB = (float16)(0.f),
                accD = (float16)(0.f);
        int16 live = lane_ok;  // -1 while the pixel still composites
        uint16 walked = (uint16)(n);
#if CHANNELS > 0
        float16 accE[CHANNELS];
        for (int c = 0; c < CHANNELS; ++c) accE[c] = (float16)(0.f);
#endif
        for (uint e = start; e < end; ++e) {
            const uint g = isect_gid[sorted_k[e]];
            const float2 mu = vload2(g, uv);
            const float2 ext = vload2(g, extent);
            const float dy = fy - mu.y;
            if (fabs(dy) > ext.y || mu.x + ext.x < xlo || mu.x - ext.x > xhi) continue;
            const float3 co = vload3(g, conic);
            const float16 dx = xs - mu.x;
            const float16 sigma = 0.5f * co.x * dx * dx + 0.5f * co.z * dy * dy + co.y * dx * dy;
            const float16 alpha = fmin((float16)(VGR_MAX_ALPHA), opacity[g] * exp(-sigma));
            const int16 ok = live & (sigma >= 0.f) & (alpha >= VGR_MIN_ALPHA);
            if (!any(ok)) continue;
            const float16 next_T = T * (1.f - alpha);
            const int16 stop = ok & (next_T < VGR_MIN_TRANSMITTANCE);
            const int16 comp = ok & ~stop;
            const float16 w = select((float16)(0.f), alpha * T, comp);
            const float3 col = vload3(g, colors);
            accR += w * col.x;
            accG += w * col.y;
            accB += w * col.z;
            accD += w * depth[g];
#if CHANNELS > 0
            for (int c = 0; c < CHANNELS; ++c) accE[c] += w * extras[g * CHANNELS + c];
#endif
            T = select(T, next_T, comp);
            walked = select(walked, (uint16)(e - start), stop);
            live &= ~stop;
            if (!any(live)) break;
        }
        float tr[TS], cr[TS], cg[TS], cb[TS], cd[TS];
        uint wr[TS];
        vstore16(T, 0, tr);
        vstore16(accR, 0, cr);
        vstore16(accG, 0, cg);
        vstore16(accB, 0, cb);
        vstore16(accD, 0, cd);
        vstore16(walked, 0, wr);
        for (int l = 0; l < TS; ++l) {
            const int px = x0 + l;
            if (px >= width) break;
            const int pix = py * width + px;
            out_color[pix] = cr[l] + tr[l] * background.x;
            out_color[hw + pix] = cg[l] + tr[l] * background.y;
            out_color[2 * hw + pix] = cb[l] + tr[l] * background.z;
            out_depth[pix] = cd[l] + tr[l] * background.w;
            out_alpha[pix] = 1.f - tr[l];
            out_T[pix] = tr[l];
            out_ncontrib[pix] = wr[l];
        }
#if CHANNELS > 0
        for (int c = 0; c < CHANNELS; ++c) {
            float ev[TS];
            vstore16(accE[c], 0, ev);
            for (int l = 0; l < TS && x0 + l < width; ++l) out_extras[c * hw + py * width + x0 + l] = ev[l];
        }
#endif
    }
}
