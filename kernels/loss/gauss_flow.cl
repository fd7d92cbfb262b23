// Owns: the per-Gaussian motion term (docs/training.md, "Gaussian flow"). The pixel flow term (flow.cl)
// supervises blended positions at the query pixels only; this term reaches every Gaussian that is drawn on
// the visible surface at t1: its own motion from t1 to t2, (u2 - u1, v2 - v1), is compared with the motion
// prior's displacement at its pixel, interpolated bilinearly from the tracks whose query points lie in the
// surrounding cells of a grid over frame t1 (cells [GY,GX]: one track point each, or -1). A Gaussian counts
// when its pixel at t1 is drawn (alpha >= min_alpha) and its depth is not behind the rendered depth there
// by more than z_margin, and when the neighbouring tracks are visible at t1 and t2 and agree within
// max_spread px (no motion boundary). Residual r = (|du| + |dv|) / 2 of the motion error, weight
// w = confidence(t2) exp(-2 |t2 - t1| / T); L = sum w r / (counted Gaussians max(W, H)). The gradient reaches
// the trajectory coefficients through (basis2 - basis1): the term shapes motion, not where a Gaussian is.
// Three launches: residuals (and per-group sums), the total (one work-item, fixed order), the gradient.
// Positions at t1 and t2 come in evaluated (the render's at t1, the trainer's eval_positions at t2).
// Defines: WG (work-group size of gflow_residuals).

#ifndef WG
#define WG 64
#endif
#include "loss/group_sum.h"

inline float2 gflow_pixel(const float3 mu, const int width, const int height) {
    return (float2)((mu.x + 1.f) * 0.5f * (float)width - 0.5f, (mu.y + 1.f) * 0.5f * (float)height - 0.5f);
}

__kernel void gflow_residuals(const uint n, const int width, const int height, const int t1, const int t2,
                              const int frames, const uint npts, const int cell, const int gx, const int gy,
                              const float bg_depth, const float min_alpha, const float z_margin,
                              const float max_spread,
                              __global const float* pos1,       // [N,3] positions at t1 (the render's)
                              __global const float* pos2,       // [N,3] positions at t2
                              __global const float* tracks,     // [T,Np,4] of query frame t1
                              __global const int* cells,        // [GY,GX] track point per cell, or -1
                              __global const float* depth,      // [H,W] rendered at t1 (background filled)
                              __global const float* alpha,      // [H,W] rendered at t1
                              __global float* resid,            // [N,2] signed motion error du, dv (px)
                              __global float* wts,              // [N] weight w, 0 when not counted
                              __global float* partials) {       // [3,G] sum w r, count, 0
    __local float red[3][WG];
    const uint i = get_global_id(0);
    float wr = 0.f, cnt = 0.f, w = 0.f, du = 0.f, dv = 0.f;
    if (i < n) {
        const float3 mu1 = vload3(i, pos1), mu2 = vload3(i, pos2);
        const float2 p1 = gflow_pixel(mu1, width, height), p2 = gflow_pixel(mu2, width, height);
        const int px = (int)rint(p1.x), py = (int)rint(p1.y);
        if (px >= 0 && py >= 0 && px < width && py < height) {
            const int pix = py * width + px;
            const float a = alpha[pix];
            const float d = a > 0.f ? (depth[pix] - (1.f - a) * bg_depth) / a : bg_depth;
            if (a >= min_alpha && mu1.z <= d + z_margin) {
                // Bilinear weights over the four cell centres around p1.
                const float fx = (p1.x + 0.5f) / (float)cell - 0.5f, fy = (p1.y + 0.5f) / (float)cell - 0.5f;
                const int cx0 = (int)floor(fx), cy0 = (int)floor(fy);
                const float ax = fx - (float)cx0, ay = fy - (float)cy0;
                float2 disp[4];
                float bw[4], conf[4];
                float wsum = 0.f;
                int used = 0;
                for (int k = 0; k < 4; ++k) {
                    const int cx = clamp(cx0 + (k & 1), 0, gx - 1), cy = clamp(cy0 + (k >> 1), 0, gy - 1);
                    const float b = ((k & 1) ? ax : 1.f - ax) * ((k >> 1) ? ay : 1.f - ay);
                    const int j = cells[cy * gx + cx];
                    if (j < 0 || b <= 0.f) continue;
                    const float4 q1 = vload4((size_t)t1 * npts + j, tracks);
                    const float4 q2 = vload4((size_t)t2 * npts + j, tracks);
                    if (q1.z <= 0.5f || q2.z <= 0.5f) continue;
                    disp[used] = (float2)(q2.x - q1.x, q2.y - q1.y);
                    bw[used] = b;
                    conf[used] = q2.w;
                    wsum += b;
                    ++used;
                }
                if (used > 0 && wsum >= 0.5f) {
                    float2 mean = (float2)(0.f, 0.f);
                    float c = 0.f;
                    for (int k = 0; k < used; ++k) {
                        mean += bw[k] * disp[k];
                        c += bw[k] * conf[k];
                    }
                    mean /= wsum;
                    c /= wsum;
                    float spread = 0.f;
                    for (int k = 0; k < used; ++k) spread = fmax(spread, fabs(disp[k].x - mean.x) + fabs(disp[k].y - mean.y));
                    if (spread <= max_spread) {
                        du = (p2.x - p1.x) - mean.x;
                        dv = (p2.y - p1.y) - mean.y;
                        w = c * exp(-2.f * fabs((float)(t2 - t1)) / (float)frames);
                        wr = w * 0.5f * (fabs(du) + fabs(dv));
                        cnt = 1.f;
                    }
                }
            }
        }
        vstore2((float2)(du, dv), i, resid);
        wts[i] = w;
    }
    group_sum3(red, get_local_id(0), wr, cnt, 0.f, get_num_groups(0), get_group_id(0), partials);
}

// One work-group of WG: out[0] = sum w r / (count max(W, H)), out[1] = count (fixed order: repeatable).
__kernel void gflow_reduce(const uint groups, const int width, const int height,
                           __global const float* partials,  // [3,G]
                           __global float* out) {           // [2]
    __local float rs[WG], rc[WG];
    partials_mean(groups, width, height, partials, out, rs, rc);
}

// weight * dL/d(pos_coefs), added; the canonical means get none (u2 - u1 does not depend on them).
// The gradient on the motion from t1 to t2 is -g on the position at t1 and +g on the position at t2: the
// trainer's Adam carries both to the coefficients through the bases (b2 - b1) and to the means as g - g = 0.
__kernel void gflow_grad(const uint n, const int width, const int height, const float weight,
                         __global const float* resid,      // [N,2]
                         __global const float* wts,        // [N]
                         __global const float* stats,      // [2] from gflow_reduce
                         __global float* v_mu1,            // [N,3] added to
                         __global float* v_mu2) {          // [N,3] added to
    const uint i = get_global_id(0);
    if (i >= n) return;
    const float w = wts[i], cnt = stats[1];
    if (w <= 0.f || cnt <= 0.f) return;
    const float2 r = vload2(i, resid);
    const float g = weight * w * 0.5f / (cnt * (float)max(width, height));
    const float gu = g * (r.x > 0.f ? 1.f : (r.x < 0.f ? -1.f : 0.f)) * 0.5f * (float)width;
    const float gv = g * (r.y > 0.f ? 1.f : (r.y < 0.f ? -1.f : 0.f)) * 0.5f * (float)height;
    v_mu1[3 * i] -= gu;
    v_mu1[3 * i + 1] -= gv;
    v_mu2[3 * i] += gu;
    v_mu2[3 * i + 1] += gv;
}
