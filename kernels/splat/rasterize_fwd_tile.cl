// Owns: forward rasterization, "tile" variant for CPU devices. One work-item per 16x16 tile (work-group
// of 1): for each block of RB rows it walks the tile's list front to back once, and each entry updates the
// rows of the block its alpha >= 1/255 box reaches, 16 pixels at a time as one float16 (lane = column), so
// the math runs in SIMD registers without barriers or local memory; a row stops as soon as its 16 pixels are
// done, the block when all its rows are. RB is 16 with few extra channels (one walk of the list per tile:
// walking it once per row took 1.2 to 1.5 times as long, docs/RESULTS.md) and smaller with many, so that the
// per-work-item state (RB rows of 5 + C accumulators) stays small. Same outputs and semantics as rasterize_forward (rasterize_fwd.cl); the
// host picks the variant per device.
// Defines: CHANNELS, RB (optional).
#include "common/splat_constants.h"

#define TS VGR_TILE_SIZE
#ifndef RB
#if CHANNELS <= 4
#define RB 16
#elif CHANNELS <= 12
#define RB 8
#elif CHANNELS <= 28
#define RB 4
#else
#define RB 2
#endif
#endif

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
    for (int b0 = 0; b0 < TS; b0 += RB) {
        const int yb = y0 + b0;
        if (yb >= height) break;
        const int nrows = min(RB, height - yb);
        float16 T[RB], accR[RB], accG[RB], accB[RB], accD[RB];
        int16 live[RB];  // -1 while the pixel still composites
        uint16 walked[RB];
#if CHANNELS > 0
        float16 accE[RB][CHANNELS];
#endif
        int rows_live = 0;
        for (int r = 0; r < RB; ++r) {
            T[r] = (float16)(1.f);
            accR[r] = accG[r] = accB[r] = accD[r] = (float16)(0.f);
            live[r] = r < nrows ? lane_ok : (int16)(0);
            rows_live += r < nrows ? 1 : 0;
            walked[r] = (uint16)(n);
#if CHANNELS > 0
            for (int c = 0; c < CHANNELS; ++c) accE[r][c] = (float16)(0.f);
#endif
        }
        const float ylo = (float)yb, yhi = (float)(yb + nrows - 1);
        for (uint e = start; e < end && rows_live > 0; ++e) {
            const uint g = isect_gid[sorted_k[e]];
            const float2 mu = vload2(g, uv);
            const float2 ext = vload2(g, extent);
            if (mu.y + ext.y < ylo || mu.y - ext.y > yhi || mu.x + ext.x < xlo || mu.x - ext.x > xhi) continue;
            // The rows of the block within the alpha >= 1/255 box (|y - mu.y| <= ext.y).
            const int r_lo = max(0, (int)ceil(mu.y - ext.y) - yb), r_hi = min(nrows, (int)floor(mu.y + ext.y) - yb + 1);
            const float3 co = vload3(g, conic);
            const float op = opacity[g];
            const float16 dx = xs - mu.x;
            const float16 adx2 = 0.5f * co.x * dx * dx;
            const float16 bdx = co.y * dx;
            for (int r = r_lo; r < r_hi; ++r) {
                if (!any(live[r])) continue;
                const float dy = (float)(yb + r) - mu.y;
                const float16 sigma = adx2 + 0.5f * co.z * dy * dy + bdx * dy;
                const float16 alpha = fmin((float16)(VGR_MAX_ALPHA), op * exp(-sigma));
                const int16 ok = live[r] & (sigma >= 0.f) & (alpha >= VGR_MIN_ALPHA);
                if (!any(ok)) continue;
                const float16 next_T = T[r] * (1.f - alpha);
                const int16 stop = ok & (next_T < VGR_MIN_TRANSMITTANCE);
                const int16 comp = ok & ~stop;
                const float16 w = select((float16)(0.f), alpha * T[r], comp);
                const float3 col = vload3(g, colors);
                accR[r] += w * col.x;
                accG[r] += w * col.y;
                accB[r] += w * col.z;
                accD[r] += w * depth[g];
#if CHANNELS > 0
                for (int c = 0; c < CHANNELS; ++c) accE[r][c] += w * extras[g * CHANNELS + c];
#endif
                T[r] = select(T[r], next_T, comp);
                walked[r] = select(walked[r], (uint16)(e - start), stop);
                live[r] &= ~stop;
                if (!any(live[r])) --rows_live;
            }
        }
        for (int r = 0; r < nrows; ++r) {
            const int py = yb + r;
            float tr[TS], cr[TS], cg[TS], cb[TS], cd[TS];
            uint wr[TS];
            vstore16(T[r], 0, tr);
            vstore16(accR[r], 0, cr);
            vstore16(accG[r], 0, cg);
            vstore16(accB[r], 0, cb);
            vstore16(accD[r], 0, cd);
            vstore16(walked[r], 0, wr);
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
                vstore16(accE[r][c], 0, ev);
                for (int l = 0; l < TS && x0 + l < width; ++l) out_extras[c * hw + py * width + x0 + l] = ev[l];
            }
#endif
        }
    }
}
