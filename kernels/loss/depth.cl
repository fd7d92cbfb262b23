// Owns: the scale- and shift-invariant depth loss on [H,W] maps with an optional uint8 validity mask:
// the exact device median (radix select, 4 passes of 8 bits over order-preserving float keys, chunked,
// no atomics), the normalisation (X - median) / mean|X - median|, L = mean (Dn - Pn)^2 and dL/dD;
// and its metric form without the normalisation, L = mean (D - P)^2, for a prior of the depths themselves.
// Per-pixel kernels: global round_up(n, WG), local WG, per-work-group partial sums reduced by reduce.cl.
#include "loss/loss_constants.h"

#ifndef WG
#define WG 64
#endif
#include "loss/group_sum.h"
#define SEL_DIGITS 256
#define KEY_INVALID 0xFFFFFFFFu  // masked pixels sort after every finite value

// Order-preserving map float -> uint (negative values too) and its inverse.
inline uint float_key(const float f) {
    const uint b = as_uint(f);
    return (b & 0x80000000u) ? ~b : (b | 0x80000000u);
}
inline float key_float(const uint k) { return as_float((k & 0x80000000u) ? (k ^ 0x80000000u) : ~k); }

inline bool is_valid(const uint i, const int use_mask, __global const uchar* mask) {
    return !use_mask || mask[i] != 0;
}

// --- median: radix select --------------------------------------------------------------------------
// sel state: [0] key prefix found so far (the median's key after the last pass), [1] rank still sought
// within the prefix, [2] number of valid pixels.

// Work-item t of NT counts the 8-bit digit at `shift` of the keys in its chunk [t*chunk, (t+1)*chunk)
// that match the prefix above `shift`, and (every pass) its number of valid pixels.
__kernel void depth_select_count(const uint n, const uint chunk, const uint shift, const int use_mask,
                                 __global const float* X,      // [H,W]
                                 __global const uchar* mask,   // [H,W] (unused without use_mask)
                                 __global const uint* sel,     // [3]
                                 __global uint* counts,        // [NT,256]
                                 __global uint* nvalid) {      // [NT]
    const uint t = get_global_id(0);
    uint hist[SEL_DIGITS];
    for (int d = 0; d < SEL_DIGITS; ++d) hist[d] = 0;
    const uint high = shift >= 24 ? 0u : (0xFFFFFFFFu << (shift + 8));
    const uint prefix = sel[0] & high;
    const uint b = t * chunk, e = min(n, b + chunk);
    uint nv = 0;
    for (uint i = b; i < e; ++i) {
        const bool ok = is_valid(i, use_mask, mask);
        const uint key = ok ? float_key(X[i]) : KEY_INVALID;
        nv += ok ? 1u : 0u;
        if ((key & high) == prefix) hist[(key >> shift) & (SEL_DIGITS - 1)]++;
    }
    for (int d = 0; d < SEL_DIGITS; ++d) counts[(size_t)t * SEL_DIGITS + d] = hist[d];
    nvalid[t] = nv;
}

// Work-item d sums digit d over the NT chunks.
__kernel void depth_select_digits(const uint nt,
                                  __global const uint* counts,   // [NT,256]
                                  __global uint* digits) {       // [256]
    const uint d = get_global_id(0);
    if (d >= SEL_DIGITS) return;
    uint s = 0;
    for (uint t = 0; t < nt; ++t) s += counts[(size_t)t * SEL_DIGITS + d];
    digits[d] = s;
}

// One work-item: picks the digit that holds the sought rank. The first pass (shift 24) also counts the
// valid pixels and sets the rank of the lower median, (n - 1) / 2.
__kernel void depth_select_pick(const uint nt, const uint shift,
                                __global const uint* nvalid,   // [NT]
                                __global const uint* digits,   // [256]
                                __global uint* sel) {          // [3]
    if (get_global_id(0) != 0) return;
    uint prefix, rank;
    if (shift >= 24) {
        uint n = 0;
        for (uint t = 0; t < nt; ++t) n += nvalid[t];
        sel[2] = n;
        prefix = 0;
        rank = n > 0 ? (n - 1) / 2 : 0;
    } else {
        prefix = sel[0];
        rank = sel[1];
    }
    uint d = 0;
    for (; d < SEL_DIGITS - 1; ++d) {
        const uint c = digits[d];
        if (rank < c) break;
        rank -= c;
    }
    sel[0] = prefix | (d << shift);
    sel[1] = rank;
}

// --- statistics, normalisation, loss and gradient ---------------------------------------------------

// The scale the normalisation divides by: max(sum|X - m| / n, eps) (same expression in every kernel).
inline float norm_scale(const float sum_abs, const uint n) {
    return fmax(sum_abs / (float)max(n, 1u), VGR_DEPTH_SCALE_EPS);
}

// Partial sums over valid pixels of |X - m|, sign(X - m) and [key == median key] (ties at the median).
__kernel void depth_stats_a(const uint n, const int use_mask,
                            __global const float* X,      // [H,W]
                            __global const uchar* mask,   // [H,W]
                            __global const uint* sel,     // [3]
                            __global float* partials) {   // [3,G]
    __local float red[3][WG];
    const uint i = get_global_id(0), lid = get_local_id(0);
    const uint mkey = sel[0];
    const float m = key_float(mkey);
    float a = 0.0f, b = 0.0f, c = 0.0f;
    if (i < n && is_valid(i, use_mask, mask)) {
        const float xv = X[i];
        const float d = xv - m;
        a = fabs(d);
        b = sign(d);
        c = float_key(xv) == mkey ? 1.0f : 0.0f;
    }
    group_sum3(red, lid, a, b, c, get_num_groups(0), get_group_id(0), partials);
}

// Xn = (X - m) / s on valid pixels, 0 elsewhere; work-item 0 writes info = [median, scale, n_valid].
__kernel void depth_normalize(const uint n, const int use_mask,
                              __global const float* X,       // [H,W]
                              __global const uchar* mask,    // [H,W]
                              __global const uint* sel,      // [3]
                              __global const float* sums_a,  // [3] from depth_stats_a
                              __global float* Xn,            // [H,W]
                              __global float* info) {        // [3]
    const uint i = get_global_id(0);
    const uint nv = sel[2];
    const float m = nv > 0 ? key_float(sel[0]) : 0.0f;
    const float s = norm_scale(sums_a[0], nv);
    if (i == 0) {
        info[0] = m;
        info[1] = nv > 0 ? s : 0.0f;
        info[2] = (float)nv;
    }
    if (i >= n) return;
    Xn[i] = (nv > 0 && is_valid(i, use_mask, mask)) ? (X[i] - m) / s : 0.0f;
}

// Partial sums over valid pixels of r^2, r Dn and r, with Dn = (D - m) / s and r = Dn - Pn.
__kernel void depth_stats_b(const uint n, const int use_mask,
                            __global const float* D,       // [H,W]
                            __global const float* Pn,      // [H,W] normalised prior
                            __global const uchar* mask,    // [H,W]
                            __global const uint* sel,      // [3]
                            __global const float* sums_a,  // [3]
                            __global float* partials) {    // [3,G]
    __local float red[3][WG];
    const uint i = get_global_id(0), lid = get_local_id(0);
    const float m = key_float(sel[0]);
    const float s = norm_scale(sums_a[0], sel[2]);
    float a = 0.0f, b = 0.0f, c = 0.0f;
    if (i < n && is_valid(i, use_mask, mask)) {
        const float dn = (D[i] - m) / s;
        const float r = dn - Pn[i];
        a = r * r;
        b = r * dn;
        c = r;
    }
    group_sum3(red, lid, a, b, c, get_num_groups(0), get_group_id(0), partials);
}

// One work-item: terms = [L, median, scale, n_valid]; coefs = [k0, k1, g_median, scale] for depth_grad:
// dL/dD_i = k0 (r_i - sign(d_i) k1) + [D_i is the median] g_median, with k0 = weight 2 / (n s),
// k1 = sum_j r_j Dn_j / n, g_median = weight dL/dm / ties (docs/losses.md).
__kernel void depth_finish(const float weight,
                           __global const uint* sel,      // [3]
                           __global const float* sums_a,  // [3] sum|d|, sum sign d, ties
                           __global const float* sums_b,  // [3] sum r^2, sum r Dn, sum r
                           __global float* terms,         // [4]
                           __global float* coefs) {       // [4]
    if (get_global_id(0) != 0) return;
    const uint nv = sel[2];
    if (nv == 0) {
        for (int k = 0; k < 4; ++k) terms[k] = coefs[k] = 0.0f;
        return;
    }
    const float n = (float)nv;
    const float s = norm_scale(sums_a[0], nv);
    const float srd = sums_b[1], sr = sums_b[2];
    // A clamped scale is a constant: no gradient through it.
    const bool clamped = !(sums_a[0] / n > VGR_DEPTH_SCALE_EPS);
    const float dsdm = clamped ? 0.0f : -sums_a[1] / n;  // d s / d m
    const float k0 = weight * 2.0f / (n * s);
    terms[0] = sums_b[0] / n;
    terms[1] = key_float(sel[0]);
    terms[2] = s;
    terms[3] = n;
    coefs[0] = k0;
    coefs[1] = clamped ? 0.0f : srd / n;
    coefs[2] = -k0 * (sr + srd * dsdm) / fmax(sums_a[2], 1.0f);
    coefs[3] = s;
}

// dL/dD (times weight) on valid pixels, 0 elsewhere; written or added.
__kernel void depth_grad(const uint n, const int use_mask, const int accumulate,
                         __global const float* D,      // [H,W]
                         __global const float* Pn,     // [H,W]
                         __global const uchar* mask,   // [H,W]
                         __global const uint* sel,     // [3]
                         __global const float* coefs,  // [4]
                         __global float* grad) {       // [H,W]
    const uint i = get_global_id(0);
    if (i >= n) return;
    float g = 0.0f;
    const uint nv = sel[2];
    if (nv > 0 && is_valid(i, use_mask, mask)) {
        const uint mkey = sel[0];
        const float dv = D[i];
        const float d = dv - key_float(mkey);
        const float r = d / coefs[3] - Pn[i];
        g = coefs[0] * (r - sign(d) * coefs[1]);
        if (float_key(dv) == mkey) g += coefs[2];
    }
    grad[i] = accumulate ? grad[i] + g : g;
}

// --- the metric form: no normalisation ----------------------------------------------------------------
// For a prior that already holds the depths the render should have (the masks' layered depth, lifted as
// the initialisation lifts it): L = mean over valid pixels of (D - P)^2.

// Partial sums over valid pixels of (D - P)^2 and of the valid pixels.
__kernel void depth_metric_stats(const uint n, const int use_mask,
                                 __global const float* D,      // [H,W]
                                 __global const float* P,      // [H,W]
                                 __global const uchar* mask,   // [H,W]
                                 __global float* partials) {   // [3,G]
    __local float red[3][WG];
    const uint i = get_global_id(0), lid = get_local_id(0);
    float a = 0.0f, b = 0.0f;
    if (i < n && is_valid(i, use_mask, mask)) {
        const float r = D[i] - P[i];
        a = r * r;
        b = 1.0f;
    }
    group_sum3(red, lid, a, b, 0.0f, get_num_groups(0), get_group_id(0), partials);
}

// One work-item: terms = [L, 0, 1, n_valid] (the normalised form's layout: median 0, scale 1).
__kernel void depth_metric_finish(__global const float* sums,    // [3] sum r^2, n_valid, 0
                                  __global float* terms) {       // [4]
    if (get_global_id(0) != 0) return;
    const float n = sums[1];
    terms[0] = n > 0.0f ? sums[0] / n : 0.0f;
    terms[1] = 0.0f;
    terms[2] = 1.0f;
    terms[3] = n;
}

// dL/dD = weight 2 (D - P) / n on valid pixels, 0 elsewhere; written or added.
__kernel void depth_metric_grad(const uint n, const int use_mask, const int accumulate, const float weight,
                                __global const float* D,      // [H,W]
                                __global const float* P,      // [H,W]
                                __global const uchar* mask,   // [H,W]
                                __global const float* sums,   // [3] from depth_metric_stats
                                __global float* grad) {       // [H,W]
    const uint i = get_global_id(0);
    if (i >= n) return;
    float g = 0.0f;
    const float nv = sums[1];
    if (nv > 0.0f && is_valid(i, use_mask, mask)) g = weight * 2.0f * (D[i] - P[i]) / nv;
    grad[i] = accumulate ? grad[i] + g : g;
}
