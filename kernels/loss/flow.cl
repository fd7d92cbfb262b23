// Owns: the flow / track reprojection loss (METHOD.md). For the query points of frame t1 (tracks of query
// frame t1, [T,N,4]: x, y, visible, confidence), the rendered position-at-t2 channels (extras planes 0, 1)
// at the query pixel, divided by the pixel's alpha (the channels blend with weights that sum to alpha, so
// u / alpha is the weighted mean position of what is drawn there; alpha is a constant of this loss, as
// attribute channels detach opacity), are compared with where the track is at t2: residual
// r = (|du| + |dv|) / 2, only where alpha >= min_alpha, weight
// w = confidence(t2) exp(-2 |t2 - t1| / T); only points visible at t1 and t2; the worst 2% of the valid
// residuals are dropped; L = sum w r / (kept points) / max(H, W). Launches: residuals (and sort keys),
// the sort, the threshold (a binary search), the sums (loss/group_sum.h: work-group partials and a
// one-work-group finish, fixed order), the gradient (per pixel: several query points can share one, e.g. imported tracks at a smaller
// working size; the points grouped by pixel once per query frame).

__kernel void flow_residuals(const uint npts, const int width, const int height, const int t1, const int t2,
                             __global const float* tracks,    // [T,N,4] of query frame t1
                             __global const float* extras,    // [C,H,W] rendered; planes 0,1 = u2, v2
                             __global const float* alpha,     // [H,W] rendered
                             const float min_alpha,
                             __global float* resid,           // [N] residual, or -1 when not valid
                             __global uint* keys,             // [N] sortable residual bits (~0 invalid)
                             __global uint* index) {          // [N] identity (the sort's values)
    const uint n = get_global_id(0);
    if (n >= npts) return;
    index[n] = n;
    const float4 a = vload4((size_t)t1 * npts + n, tracks);
    const float4 b = vload4((size_t)t2 * npts + n, tracks);
    const int px = (int)rint(a.x), py = (int)rint(a.y);
    float r = -1.f;
    if (a.z > 0.5f && b.z > 0.5f && px >= 0 && py >= 0 && px < width && py < height) {
        const int pix = py * width + px;
        const float al = alpha[pix];
        if (al >= min_alpha) {
            const float du = extras[pix] / al - b.x, dv = extras[width * height + pix] / al - b.y;
            r = 0.5f * (fabs(du) + fabs(dv));
        }
    }
    resid[n] = r;
    keys[n] = r >= 0.f ? as_uint(r) : 0xffffffffu;
}

// One work-item, no loop over the points: the number of valid residuals by binary search of the sorted keys
// (invalid keys ~0 sort last) and the threshold at the 98% rank of the valid ones.
// out: [2] threshold, [3] valid points ([0], [1] come from flow_finish).
__kernel void flow_threshold(const uint npts,
                             __global const uint* sorted_keys,  // [N]
                             __global float* out) {             // [4]
    if (get_global_id(0) != 0) return;
    uint lo = 0, hi = npts;  // first index holding ~0
    while (lo < hi) {
        const uint mid = lo + (hi - lo) / 2;
        if (sorted_keys[mid] != 0xffffffffu) lo = mid + 1;
        else hi = mid;
    }
    const uint valid = lo;
    float thr = -1.f;
    if (valid > 0) {
        uint k = (uint)floor(0.98f * (float)valid);
        if (k >= valid) k = valid - 1;
        thr = as_float(sorted_keys[k]);
    }
    out[2] = thr;
    out[3] = (float)valid;
}

#ifndef FLOW_WG
#define FLOW_WG 64
#endif
#define WG FLOW_WG
#include "loss/group_sum.h"

// Per work-group sums over the kept points (r valid and <= threshold) of w r and of 1 (group_sum3, whose
// third row is unused).
__kernel void flow_partials(const uint npts, const int t1, const int t2, const int frames,
                            __global const float* tracks,   // [T,N,4]
                            __global const float* resid,    // [N]
                            __global const float* stats,    // [4] threshold in [2]
                            __global float* partials) {     // [3,G]
    __local float red[3][WG];
    const uint n = get_global_id(0);
    const float thr = stats[2];
    const float decay = exp(-2.f * fabs((float)(t2 - t1)) / (float)frames);
    float v = 0.f, c = 0.f;
    if (n < npts) {
        const float r = resid[n];
        if (r >= 0.f && r <= thr) {
            v = tracks[((size_t)t2 * npts + n) * 4 + 3] * decay * r;
            c = 1.f;
        }
    }
    group_sum3(red, get_local_id(0), v, c, 0.f, get_num_groups(0), get_group_id(0), partials);
}

// One work-group of FLOW_WG: the partial sums in a fixed order -> out[0] loss (before the weight), out[1]
// kept points (partials_mean).
__kernel void flow_finish(const uint groups, const int width, const int height,
                          __global const float* partials,  // [3,G]
                          __global float* out) {           // [4]
    __local float rs[WG], rc[WG];
    partials_mean(groups, width, height, partials, out, rs, rc);
}

// The query pixel of each point of query frame t1 as a sort key (~0 when not visible at t1 or outside), for
// grouping the points that share a pixel (built once per query frame).
__kernel void flow_pixel_keys(const uint npts, const int width, const int height, const int t1,
                              __global const float* tracks,  // [T,N,4]
                              __global uint* keys,           // [N]
                              __global uint* index) {        // [N] identity
    const uint n = get_global_id(0);
    if (n >= npts) return;
    index[n] = n;
    const float4 a = vload4((size_t)t1 * npts + n, tracks);
    const int px = (int)rint(a.x), py = (int)rint(a.y);
    keys[n] = (a.z > 0.5f && px >= 0 && py >= 0 && px < width && py < height) ? (uint)(py * width + px) : 0xffffffffu;
}

// dL/d(extras planes 0, 1) at each kept query pixel (1/alpha times the sign), times `weight`, added to
// v_extras. One work-item per position of the points sorted by pixel (stable, so in point order within a
// pixel); the first of each pixel's run sums the run and writes once: no lost updates, bitwise repeatable.
__kernel void flow_grad(const uint npts, const int width, const int height, const int t1, const int t2,
                        const int frames, const float weight,
                        __global const float* tracks,      // [T,N,4]
                        __global const uint* pixel_keys,   // [N] sorted query pixels (~0 last)
                        __global const uint* pixel_points, // [N] the points in that order
                        __global const float* extras,      // [C,H,W]
                        __global const float* alpha,       // [H,W]
                        __global const float* resid,       // [N]
                        __global const float* stats,       // [4] from flow_finish / flow_threshold
                        __global float* v_extras) {        // [C,H,W]
    const uint i = get_global_id(0);
    if (i >= npts) return;
    const uint pix = pixel_keys[i];
    if (pix == 0xffffffffu || (i > 0 && pixel_keys[i - 1] == pix)) return;
    const float kept = stats[1], thr = stats[2];
    if (kept <= 0.f) return;
    const float decay = exp(-2.f * fabs((float)(t2 - t1)) / (float)frames);
    const float norm = weight * decay * 0.5f / (kept * (float)max(width, height));
    const float al = alpha[pix];
    const int hw = width * height;
    float gu = 0.f, gv = 0.f;
    for (uint j = i; j < npts && pixel_keys[j] == pix; ++j) {
        const uint n = pixel_points[j];
        const float r = resid[n];
        if (r < 0.f || r > thr) continue;
        const float4 b = vload4((size_t)t2 * npts + n, tracks);
        const float g = b.w * norm / al;
        const float du = extras[pix] / al - b.x, dv = extras[hw + pix] / al - b.y;
        gu += g * (du > 0.f ? 1.f : (du < 0.f ? -1.f : 0.f));
        gv += g * (dv > 0.f ? 1.f : (dv < 0.f ? -1.f : 0.f));
    }
    v_extras[pix] += gu;
    v_extras[hw + pix] += gv;
}
