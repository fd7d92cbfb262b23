// Owns: backward rasterization, "tile" variant for CPU devices. One work-item per 16x16 tile (work-group
// of 1) walks the tile's list front to back once, replaying the forward for all 256 pixels as 16 rows of
// NSEG segments of LW lanes (splat/lanes.h, lane = column), and sums each entry's gradient components over
// the segments its alpha >= 1/255 box reaches, in SIMD registers; it then writes the entry's record
// (kernels/common/splat_constants.h) at its emission index. Entries are read from the per-entry rows
// (splat/entry.h) that gather_entries wrote for the forward. Same records as rasterize_backward
// (rasterize_bwd.cl), no barriers, no local memory; GRAD_ATOMIC as there.
// Defines: CHANNELS, LW, DEPTH_DETACHED, ATT0, NATT (the attached extra channels; as rasterize_bwd.cl).
#ifndef DEPTH_DETACHED
#define DEPTH_DETACHED 0
#endif
#include "splat/entry.h"
#include "splat/grad_record.h"
#include "splat/lanes.h"

#define TS VGR_TILE_SIZE
#define NS (TS * NSEG)  // segments of the tile: i = r * NSEG + q

// Segment q of row `py` of a [H,W] plane whose tile starts at column x0, zero past the image's right edge.
inline VF load_seg(__global const float* plane, int py, int x0, int q, int width, bool full) {
    const int c0 = x0 + q * LW;
    if (full) return VLOAD(0, plane + py * width + c0);
    float v[LW];
    for (int l = 0; l < LW; ++l) v[l] = c0 + l < width ? plane[py * width + c0 + l] : 0.f;
    return VLOAD(0, v);
}

__kernel void rasterize_backward_tile(const int width, const int height, const int tiles_x,
                                      __global const uint* ranges,      // [tiles,2]
                                      __global const uint* sorted_k,    // [M]
                                      __global const float* entries,    // [M,16] (splat/entry.h)
                                      __global const float* extras,     // [N,C] (attached channels only)
                                      __global const float* out_color,  // [3,H,W] forward output
                                      __global const float* out_depth,  // [H,W]
                                      __global const float* out_T,      // [H,W]
                                      __global const uint* out_ncontrib,// [H,W]
                                      __global const float* out_extras, // [C,H,W] forward output (attached)
                                      __global const float* v_color,    // [3,H,W]
                                      __global const float* v_depth,    // [H,W]
                                      __global const float* v_alpha,    // [H,W]
                                      __global const float* v_extras,   // [C,H,W]
                                      __global float* records,                // [M,REC0] (grad_record.h)
                                      __global float* records1,               // [M,REC_CG] channel groups 1..3
                                      __global float* records2,               //   (REC_GROUPS > 1; else unused)
                                      __global float* records3) {
    const int tx = get_global_id(0), ty = get_global_id(1);
    const int tiles_y = (height + TS - 1) / TS;
    if (tx >= tiles_x || ty >= tiles_y) return;
    const uint tile = (uint)(ty * tiles_x + tx);
    const uint start = ranges[2 * tile], end = ranges[2 * tile + 1];
    const uint n = end > start ? end - start : 0u;
    const int x0 = tx * TS, y0 = ty * TS;
    const int hw = width * height;
    const bool full = x0 + TS <= width;
    VF xs[NSEG];
    for (int q = 0; q < NSEG; ++q) xs[q] = LANE_X + (float)(x0 + q * LW);
    const int rows = min(TS, height - y0);

    // Per pixel: the colour and depth upstream, T in front of the entry, and
    // Q = vC . (C - A) + vD (D - A_d) + vE . (S_e - A_e) - vA T_final, the upstream-weighted sums of what lies
    // behind the entries walked so far (A: their front sums), so that an entry's dL/dalpha is T P - Q / (1 - alpha)
    // with P its own upstream-weighted colour.
    VF vCr[NS], vCg[NS], vCb[NS], vD[NS], Q[NS], T[NS];
    VU nc[NS];
#if NATT > 0
    VF vEa[NS][NATT];
#endif
    uint max_walk = 0;
#if CHANNELS > 0 && CHANNELS <= 4
    VF vE[NS][CHANNELS];  // the extras' upstream segments, loaded once (few channels)
#endif
    for (int i = 0; i < rows * NSEG; ++i) {
        const int r = i / NSEG, q = i % NSEG;
        const int py = y0 + r;
#if CHANNELS > 0 && CHANNELS <= 4
        for (int c = 0; c < CHANNELS; ++c) vE[i][c] = load_seg(v_extras + c * hw, py, x0, q, width, full);
#endif
        const VF Tf = load_seg(out_T, py, x0, q, width, full);
        vCr[i] = load_seg(v_color, py, x0, q, width, full);
        vCg[i] = load_seg(v_color + hw, py, x0, q, width, full);
        vCb[i] = load_seg(v_color + 2 * hw, py, x0, q, width, full);
        vD[i] = load_seg(v_depth, py, x0, q, width, full);
        VF qi = vCr[i] * load_seg(out_color, py, x0, q, width, full) +
                vCg[i] * load_seg(out_color + hw, py, x0, q, width, full) +
                vCb[i] * load_seg(out_color + 2 * hw, py, x0, q, width, full) -
                load_seg(v_alpha, py, x0, q, width, full) * Tf;
#if !DEPTH_DETACHED
        qi += vD[i] * load_seg(out_depth, py, x0, q, width, full);
#endif
        uint w[LW];
        for (int l = 0; l < LW; ++l) {
            const int px = x0 + q * LW + l;
            w[l] = px < width ? out_ncontrib[py * width + px] : 0u;
            max_walk = max(max_walk, w[l]);
        }
        nc[i] = VLOAD(0, w);
        T[i] = (VF)(1.f);
#if NATT > 0
        for (int c = 0; c < NATT; ++c) {
            vEa[i][c] = load_seg(v_extras + (ATT0 + c) * hw, py, x0, q, width, full);
            qi += vEa[i][c] * load_seg(out_extras + (ATT0 + c) * hw, py, x0, q, width, full);
        }
#endif
        Q[i] = qi;
    }
    const uint walk = min(max_walk, n);

    for (uint idx = 0; idx < walk; ++idx) {
        const float16 en = vload16(start + idx, entries);
        const uint g = ENTRY_GID(en);
        const float2 mu = ENTRY_UV(en);
        const float2 ext = ENTRY_EXT(en);
        const size_t row = GRAD_ATOMIC ? (size_t)g : (size_t)sorted_k[start + idx];
        if (mu.x + ext.x < (float)x0 || mu.x - ext.x > (float)(x0 + TS - 1) || mu.y + ext.y < (float)y0 ||
            mu.y - ext.y > (float)(y0 + TS - 1)) {
            // No pixel of the tile can reach alpha >= 1/255.
            if (!GRAD_ATOMIC) ZERO_RECORD(row);
            continue;
        }
        int r_lo, r_hi, q_lo, q_hi;
        row_span(mu.y, ext.y, y0, rows, &r_lo, &r_hi);
        seg_span(mu.x, ext.x, x0, &q_lo, &q_hi);
        const float3 co = ENTRY_CONIC(en);
        const float op = ENTRY_OPACITY(en);
        const float3 col = ENTRY_COLOR(en);
        const float z = ENTRY_DEPTH(en);
#if NATT > 0
        float ea[NATT];
        for (int c = 0; c < NATT; ++c) ea[c] = ENTRY_EXTRA(en, ATT0 + c, extras);
#endif
        // The sums over the tile, one accumulator each for all segments (added across lanes at the end): 10
        // accumulators and the segments' dx stay in registers on 16-register SIMD units.
        VF dx[NSEG];
        VF s_r = (VF)(0.f), s_g = (VF)(0.f), s_b = (VF)(0.f), s_d = (VF)(0.f);
        VF m0 = (VF)(0.f), m1 = (VF)(0.f), m2 = (VF)(0.f), m3 = (VF)(0.f), m4 = (VF)(0.f), m5 = (VF)(0.f);
#if CHANNELS > 0
        VF s_e[CHANNELS];
        for (int c = 0; c < CHANNELS; ++c) s_e[c] = (VF)(0.f);
#endif
        const float hx = 0.5f * co.x;
        for (int q = 0; q < NSEG; ++q) dx[q] = xs[q] - mu.x;
        for (int r = r_lo; r < r_hi; ++r) {
            const float dy = (float)(y0 + r) - mu.y;
            const float cdy = 0.5f * co.z * dy * dy;
            for (int q = q_lo; q <= q_hi; ++q) {
                const int i = r * NSEG + q;
                const VI active = nc[i] > (VU)(idx);
                if (!seg_any(active)) continue;
                const VF d = dx[q];
                const VF sigma = hx * d * d + cdy + (co.y * d) * dy;  // as the forward computes it
                // No lane can reach 1/255: skip the exp (the same results). The opacity's own cut, as the forward
                // uses, measured no faster here (a log per entry walked).
                if (!seg_any(active & (sigma <= VGR_SIGMA_CUT))) continue;
                const VF a0 = op * exp(-sigma);
                const VF alpha = fmin((VF)(VGR_MAX_ALPHA), a0);
                const VI ok = active & (sigma >= 0.f) & (alpha >= VGR_MIN_ALPHA);
                if (!seg_any(ok)) continue;
                const VF w = select((VF)(0.f), alpha * T[i], ok);
#if DEPTH_DETACHED
                VF P = vCr[i] * col.x + vCg[i] * col.y + vCb[i] * col.z;
#else
                VF P = vCr[i] * col.x + vCg[i] * col.y + vCb[i] * col.z + vD[i] * z;
#endif
#if NATT > 0
                for (int c = 0; c < NATT; ++c) P += vEa[i][c] * ea[c];
#endif
                Q[i] -= w * P;
                const VF v_al = T[i] * P - Q[i] / (1.f - alpha);
                const VF vs = select((VF)(0.f), -v_al * alpha, ok & (a0 < VGR_MAX_ALPHA));
                T[i] = select(T[i], T[i] * (1.f - alpha), ok);
                s_r += w * vCr[i];
                s_g += w * vCg[i];
                s_b += w * vCb[i];
                s_d += w * vD[i];
                const VF vsdx = vs * d;
                m0 += vs;
                m1 += vsdx;
                m2 += vs * dy;
                m3 += vsdx * d;
                m4 += vsdx * dy;
                m5 += vs * (dy * dy);
#if CHANNELS > 0 && CHANNELS <= 4
                for (int c = 0; c < CHANNELS; ++c) s_e[c] += w * vE[i][c];
#elif CHANNELS > 0
                for (int c = 0; c < CHANNELS; ++c) s_e[c] += w * load_seg(v_extras + c * hw, y0 + r, x0, q, width, full);
#endif
            }
        }
        const float M0 = hsum_vf(m0), M1 = hsum_vf(m1), M2 = hsum_vf(m2);
        PUT(row, VGR_REC_UV + 0, -(co.x * M1 + co.y * M2));
        PUT(row, VGR_REC_UV + 1, -(co.y * M1 + co.z * M2));
        PUT(row, VGR_REC_CONIC + 0, 0.5f * hsum_vf(m3));
        PUT(row, VGR_REC_CONIC + 1, hsum_vf(m4));
        PUT(row, VGR_REC_CONIC + 2, 0.5f * hsum_vf(m5));
        PUT(row, VGR_REC_OPACITY, op > 0.f ? -M0 / op : 0.f);
        PUT(row, VGR_REC_COLOR + 0, hsum_vf(s_r));
        PUT(row, VGR_REC_COLOR + 1, hsum_vf(s_g));
        PUT(row, VGR_REC_COLOR + 2, hsum_vf(s_b));
        PUT(row, VGR_REC_DEPTH, hsum_vf(s_d));
#if CHANNELS > 0
        for (int c = 0; c < CHANNELS; ++c) PUT(row, VGR_REC_EXTRAS + c, hsum_vf(s_e[c]));
#endif
    }
    for (uint idx = walk; !GRAD_ATOMIC && idx < n; ++idx) {
        ZERO_RECORD(sorted_k[start + idx]);
    }
}
