// Owns: backward rasterization, "tile" variant for CPU devices. One work-item per 16x16 tile (work-group
// of 1) walks the tile's list front to back once, replaying the forward for all 256 pixels as 16 rows of
// float16 (lane = column), and sums each entry's gradient components over the tile in SIMD registers; it
// then writes the entry's record (kernels/common/splat_constants.h) at its emission index. Same records
// as rasterize_backward (rasterize_bwd.cl), no barriers, no local memory; GRAD_ATOMIC as there.
// Defines: CHANNELS, DEPTH_DETACHED, ATT0, NATT (the attached extra channels; as rasterize_bwd.cl).
#ifndef DEPTH_DETACHED
#define DEPTH_DETACHED 0
#endif
#include "splat/grad_record.h"

#define TS VGR_TILE_SIZE

inline float hsum16(float16 v) {
    const float8 a = v.lo + v.hi;
    const float4 b = a.lo + a.hi;
    const float2 c = b.lo + b.hi;
    return c.x + c.y;
}

// Row `py` of a [H,W] plane starting at column x0, zero past the image's right edge.
inline float16 load_row(__global const float* plane, int py, int x0, int width, bool full) {
    if (full) return vload16(0, plane + py * width + x0);
    float v[TS];
    for (int l = 0; l < TS; ++l) v[l] = x0 + l < width ? plane[py * width + x0 + l] : 0.f;
    return vload16(0, v);
}

__kernel void rasterize_backward_tile(const int width, const int height, const int tiles_x,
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
    const float16 xs = (float16)(0.f, 1.f, 2.f, 3.f, 4.f, 5.f, 6.f, 7.f, 8.f, 9.f, 10.f, 11.f, 12.f, 13.f, 14.f,
                                 15.f) + (float)x0;
    const int rows = min(TS, height - y0);

    float16 Tf[TS], vCr[TS], vCg[TS], vCb[TS], vD[TS], vA[TS], Sr[TS], Sg[TS], Sb[TS], Sd[TS];
    uint16 nc[TS];
    float16 T[TS], Ar[TS], Ag[TS], Ab[TS], Ad[TS];
#if NATT > 0
    float16 Se[TS][NATT], Ae[TS][NATT], vEa[TS][NATT];  // attached channels: forward sum, front sum, upstream
#endif
    uint max_walk = 0;
#if CHANNELS > 0 && CHANNELS <= 4
    float16 vE[TS][CHANNELS];  // the extras' upstream rows, loaded once (few channels)
#endif
    for (int r = 0; r < rows; ++r) {
        const int py = y0 + r;
#if CHANNELS > 0 && CHANNELS <= 4
        for (int c = 0; c < CHANNELS; ++c) vE[r][c] = load_row(v_extras + c * hw, py, x0, width, full);
#endif
        Tf[r] = load_row(out_T, py, x0, width, full);
        vCr[r] = load_row(v_color, py, x0, width, full);
        vCg[r] = load_row(v_color + hw, py, x0, width, full);
        vCb[r] = load_row(v_color + 2 * hw, py, x0, width, full);
        vD[r] = load_row(v_depth, py, x0, width, full);
        vA[r] = load_row(v_alpha, py, x0, width, full);
        Sr[r] = load_row(out_color, py, x0, width, full) - Tf[r] * background.x;
        Sg[r] = load_row(out_color + hw, py, x0, width, full) - Tf[r] * background.y;
        Sb[r] = load_row(out_color + 2 * hw, py, x0, width, full) - Tf[r] * background.z;
        Sd[r] = load_row(out_depth, py, x0, width, full) - Tf[r] * background.w;
        uint w[TS];
        for (int l = 0; l < TS; ++l) {
            w[l] = x0 + l < width ? out_ncontrib[py * width + x0 + l] : 0u;
            max_walk = max(max_walk, w[l]);
        }
        nc[r] = vload16(0, w);
        T[r] = (float16)(1.f);
        Ar[r] = Ag[r] = Ab[r] = Ad[r] = (float16)(0.f);
#if NATT > 0
        for (int c = 0; c < NATT; ++c) {
            Se[r][c] = load_row(out_extras + (ATT0 + c) * hw, py, x0, width, full);
            vEa[r][c] = load_row(v_extras + (ATT0 + c) * hw, py, x0, width, full);
            Ae[r][c] = (float16)(0.f);
        }
#endif
    }
    const uint walk = min(max_walk, n);

    for (uint idx = 0; idx < walk; ++idx) {
        const uint k = sorted_k[start + idx];
        const uint g = isect_gid[k];
        const float2 mu = vload2(g, uv);
        const float2 ext = vload2(g, extent);
        const size_t row = GRAD_ATOMIC ? (size_t)g : (size_t)k;
        if (mu.x + ext.x < (float)x0 || mu.x - ext.x > (float)(x0 + TS - 1) || mu.y + ext.y < (float)y0 ||
            mu.y - ext.y > (float)(y0 + TS - 1)) {
            // No pixel of the tile can reach alpha >= 1/255.
            if (!GRAD_ATOMIC) ZERO_RECORD(row);
            continue;
        }
        const int r_lo = max(0, (int)ceil(mu.y - ext.y) - y0), r_hi = min(rows, (int)floor(mu.y + ext.y) - y0 + 1);
        const float3 co = vload3(g, conic);
        const float op = opacity[g];
        const float3 col = vload3(g, colors);
        const float z = depth[g];
#if NATT > 0
        float ea[NATT];
        for (int c = 0; c < NATT; ++c) ea[c] = extras[(size_t)g * CHANNELS + ATT0 + c];
#endif
        const float16 dx = xs - mu.x;
        const float16 adx2 = 0.5f * co.x * dx * dx;
        const float16 bdx = co.y * dx;
        float16 s_r = 0.f, s_g = 0.f, s_b = 0.f, s_d = 0.f;
        float16 m0 = 0.f, m1 = 0.f, m2 = 0.f, m3 = 0.f, m4 = 0.f, m5 = 0.f;
#if CHANNELS > 0
        float16 s_e[CHANNELS];
        for (int c = 0; c < CHANNELS; ++c) s_e[c] = 0.f;
#endif
        for (int r = r_lo; r < r_hi; ++r) {
            const int16 active = nc[r] > (uint16)(idx);
            if (!any(active)) continue;
            const float dy = (float)(y0 + r) - mu.y;
            const float16 sigma = adx2 + 0.5f * co.z * dy * dy + bdx * dy;
            const float16 a0 = op * exp(-sigma);
            const float16 alpha = fmin((float16)(VGR_MAX_ALPHA), a0);
            const int16 ok = active & (sigma >= 0.f) & (alpha >= VGR_MIN_ALPHA);
            if (!any(ok)) continue;
            const float16 w = select((float16)(0.f), alpha * T[r], ok);
            Ar[r] += w * col.x;
            Ag[r] += w * col.y;
            Ab[r] += w * col.z;
            Ad[r] += w * z;
            const float16 inv = 1.f / (1.f - alpha);
            const float16 Rr = Sr[r] - Ar[r] + Tf[r] * background.x;
            const float16 Rg = Sg[r] - Ag[r] + Tf[r] * background.y;
            const float16 Rb = Sb[r] - Ab[r] + Tf[r] * background.z;
            const float16 Rd = Sd[r] - Ad[r] + Tf[r] * background.w;
#if DEPTH_DETACHED
            (void)Rd;
            float16 v_al = vCr[r] * (col.x * T[r] - Rr * inv) + vCg[r] * (col.y * T[r] - Rg * inv) +
                           vCb[r] * (col.z * T[r] - Rb * inv) + vA[r] * Tf[r] * inv;
#else
            float16 v_al = vCr[r] * (col.x * T[r] - Rr * inv) + vCg[r] * (col.y * T[r] - Rg * inv) +
                           vCb[r] * (col.z * T[r] - Rb * inv) + vD[r] * (z * T[r] - Rd * inv) +
                           vA[r] * Tf[r] * inv;
#endif
#if NATT > 0
            for (int c = 0; c < NATT; ++c) {
                Ae[r][c] += w * ea[c];
                v_al += vEa[r][c] * (ea[c] * T[r] - (Se[r][c] - Ae[r][c]) * inv);
            }
#endif
            const float16 vs = select((float16)(0.f), -v_al * alpha, ok & (a0 < VGR_MAX_ALPHA));
            T[r] = select(T[r], T[r] * (1.f - alpha), ok);
            s_r += w * vCr[r];
            s_g += w * vCg[r];
            s_b += w * vCb[r];
            s_d += w * vD[r];
            const float16 vsdx = vs * dx;
            m0 += vs;
            m1 += vsdx;
            m2 += vs * dy;
            m3 += vsdx * dx;
            m4 += vsdx * dy;
            m5 += vs * (dy * dy);
#if CHANNELS > 0 && CHANNELS <= 4
            for (int c = 0; c < CHANNELS; ++c) s_e[c] += w * vE[r][c];
#elif CHANNELS > 0
            for (int c = 0; c < CHANNELS; ++c)
                s_e[c] += w * load_row(v_extras + c * hw, y0 + r, x0, width, full);
#endif
        }
        const float M0 = hsum16(m0), M1 = hsum16(m1), M2 = hsum16(m2);
        PUT(row, VGR_REC_UV + 0, -(co.x * M1 + co.y * M2));
        PUT(row, VGR_REC_UV + 1, -(co.y * M1 + co.z * M2));
        PUT(row, VGR_REC_CONIC + 0, 0.5f * hsum16(m3));
        PUT(row, VGR_REC_CONIC + 1, hsum16(m4));
        PUT(row, VGR_REC_CONIC + 2, 0.5f * hsum16(m5));
        PUT(row, VGR_REC_OPACITY, op > 0.f ? -M0 / op : 0.f);
        PUT(row, VGR_REC_COLOR + 0, hsum16(s_r));
        PUT(row, VGR_REC_COLOR + 1, hsum16(s_g));
        PUT(row, VGR_REC_COLOR + 2, hsum16(s_b));
        PUT(row, VGR_REC_DEPTH, hsum16(s_d));
#if CHANNELS > 0
        for (int c = 0; c < CHANNELS; ++c) PUT(row, VGR_REC_EXTRAS + c, hsum16(s_e[c]));
#endif
    }
    for (uint idx = walk; !GRAD_ATOMIC && idx < n; ++idx) {
        ZERO_RECORD(sorted_k[start + idx]);
    }
}
