// Owns: forward rasterization, "tile" variant for CPU devices. One work-item per 16x16 tile (work-group
// of 1): for each block of RB rows it walks the tile's list front to back once, and each entry updates the
// rows of the block and the row segments (splat/lanes.h: LW lanes, lane = column) its alpha >= 1/255 box
// reaches, so the math runs in SIMD registers without barriers or local memory; a segment stops as soon as
// its pixels are done, the block when all its segments are. RB is 16 with few extra channels (one walk of
// the list per tile: walking it once per row took 1.2 to 1.5 times as long, docs/RESULTS.md) and smaller
// with many, so that the per-work-item state (RB rows of 5 + C accumulators) stays small. Same outputs and
// semantics as rasterize_forward (rasterize_fwd.cl); the host picks the variant per device. The entries are
// read as rows of their own (splat/entry.h, gather_entries in intersect.cl), in the tile's order.
// Defines: CHANNELS, LW (splat/lanes.h), RB (optional).
#include "splat/entry.h"
#include "splat/lanes.h"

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
                                     __global const float* entries,    // [M,16] (splat/entry.h)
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
    VF xs[NSEG];
    VI lane_ok[NSEG];  // -1 where the column is inside
    for (int q = 0; q < NSEG; ++q) {
        xs[q] = LANE_X + (float)(x0 + q * LW);
        lane_ok[q] = xs[q] < (float)width;
    }

    const uint n = end > start ? end - start : 0u;
    const int hw = width * height;
    const float xlo = (float)x0, xhi = (float)(x0 + TS - 1);
    for (int b0 = 0; b0 < TS; b0 += RB) {
        const int yb = y0 + b0;
        if (yb >= height) break;
        const int nrows = min(RB, height - yb);
        // Segment i = r * NSEG + q: row r of the block, columns [q LW, (q + 1) LW).
        VF T[RB * NSEG], accR[RB * NSEG], accG[RB * NSEG], accB[RB * NSEG], accD[RB * NSEG];
        VI live[RB * NSEG];  // -1 while the pixel still composites
        VU walked[RB * NSEG];
#if CHANNELS > 0
        VF accE[RB * NSEG][CHANNELS];
#endif
        int segs_live = 0;
        for (int i = 0; i < RB * NSEG; ++i) {
            const int r = i / NSEG, q = i % NSEG;
            T[i] = (VF)(1.f);
            accR[i] = accG[i] = accB[i] = accD[i] = (VF)(0.f);
            live[i] = r < nrows ? lane_ok[q] : (VI)(0);
            segs_live += seg_any(live[i]) ? 1 : 0;
            walked[i] = (VU)(n);
#if CHANNELS > 0
            for (int c = 0; c < CHANNELS; ++c) accE[i][c] = (VF)(0.f);
#endif
        }
        const float ylo = (float)yb, yhi = (float)(yb + nrows - 1);
        for (uint e = start; e < end && segs_live > 0; ++e) {
            const float16 en = vload16(e, entries);
            const float2 mu = ENTRY_UV(en);
            const float2 ext = ENTRY_EXT(en);
            if (mu.y + ext.y < ylo || mu.y - ext.y > yhi || mu.x + ext.x < xlo || mu.x - ext.x > xhi) continue;
            // The rows of the block and the segments of a row within the alpha >= 1/255 box.
            int r_lo, r_hi, q_lo, q_hi;
            row_span(mu.y, ext.y, yb, nrows, &r_lo, &r_hi);
            seg_span(mu.x, ext.x, x0, &q_lo, &q_hi);
            const float3 co = ENTRY_CONIC(en);
            const float op = ENTRY_OPACITY(en);
            const float cut = sigma_cut(op);
            const float3 col = ENTRY_COLOR(en);
            const float z = ENTRY_DEPTH(en);
            VF adx2[NSEG], bdx[NSEG];
            for (int q = q_lo; q <= q_hi; ++q) {
                const VF dx = xs[q] - mu.x;
                adx2[q] = 0.5f * co.x * dx * dx;
                bdx[q] = co.y * dx;
            }
            for (int r = r_lo; r < r_hi; ++r) {
                const float dy = (float)(yb + r) - mu.y;
                const float cdy = 0.5f * co.z * dy * dy;
                for (int q = q_lo; q <= q_hi; ++q) {
                    const int i = r * NSEG + q;
                    if (!seg_any(live[i])) continue;
                    const VF sigma = adx2[q] + cdy + bdx[q] * dy;
                    // No lane can reach 1/255: skip the exp (the same results, sigma_cut).
                    if (!seg_any(live[i] & (sigma <= cut))) continue;
                    const VF alpha = fmin((VF)(VGR_MAX_ALPHA), op * exp(-sigma));
                    const VI ok = live[i] & (sigma >= 0.f) & (alpha >= VGR_MIN_ALPHA);
                    if (!seg_any(ok)) continue;
                    const VF next_T = T[i] * (1.f - alpha);
                    const VI stop = ok & (next_T < VGR_MIN_TRANSMITTANCE);
                    const VI comp = ok & ~stop;
                    const VF w = select((VF)(0.f), alpha * T[i], comp);
                    accR[i] += w * col.x;
                    accG[i] += w * col.y;
                    accB[i] += w * col.z;
                    accD[i] += w * z;
#if CHANNELS > 0
                    for (int c = 0; c < CHANNELS; ++c) accE[i][c] += w * ENTRY_EXTRA(en, c, extras);
#endif
                    T[i] = select(T[i], next_T, comp);
                    walked[i] = select(walked[i], (VU)(e - start), stop);
                    live[i] &= ~stop;
                    if (!seg_any(live[i])) --segs_live;
                }
            }
        }
        for (int r = 0; r < nrows; ++r) {
            const int py = yb + r;
            float tr[TS], cr[TS], cg[TS], cb[TS], cd[TS];
            uint wr[TS];
            for (int q = 0; q < NSEG; ++q) {
                const int i = r * NSEG + q;
                VSTORE(T[i], q, tr);
                VSTORE(accR[i], q, cr);
                VSTORE(accG[i], q, cg);
                VSTORE(accB[i], q, cb);
                VSTORE(accD[i], q, cd);
                VSTORE(walked[i], q, wr);
            }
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
                for (int q = 0; q < NSEG; ++q) VSTORE(accE[r * NSEG + q][c], q, ev);
                for (int l = 0; l < TS && x0 + l < width; ++l) out_extras[c * hw + py * width + x0 + l] = ev[l];
            }
#endif
        }
    }
}
