// Owns: Adam for parameter arrays whose rows mix two learning rates: columns [0, split) of each row of
// `width` floats use lr_a (step_a), the rest lr_b (step_b) (trajectory coefficients: polynomial terms
// first, Fourier after).
// One work-item per float (adam_rows, GPUs) or per block of BLK floats (adam_rows_blocks, CPU devices: the
// loop vectorises with the guard's tests ORed up, as adam_traj_rows). The rates come folded with the bias
// corrections c1 = 1 - beta1^t, c2 = 1 - beta2^t, made by the host in double (src/train/adam.cpp): step_a =
// lr_a / c1, step_b = lr_b / c1 and inv_sc2 = 1 / sqrt(c2) (optim/adam_update.h).
// A single rate is width = split = 1 (src/train/adam.cpp). The numerical guard: with slot >= 0, the first
// step t at which a parameter was non-finite before the update sets flags[3 slot], a gradient flags[3 slot + 1],
// an updated value flags[3 slot + 2] (0 = never; within a launch every writer writes the same t, later
// launches keep the first, so no atomics; the host clears them).
#include "optim/adam_update.h"

__kernel void adam_rows(const uint n, const int width, const int split, const float step_a, const float step_b,
                        const float beta1, const float beta2, const float eps, const float inv_sc2,
                        __global float* p,         // [n]
                        __global const float* g,   // [n]
                        __global float* m,         // [n]
                        __global float* v,         // [n]
                        const int slot, const float t,
                        __global float* flags) {   // [3 * slots]
    const uint i = get_global_id(0);
    if (i >= n) return;
    const float step = ((int)(i % (uint)width) < split) ? step_a : step_b;
    adam_update(i, g[i], step, beta1, beta2, eps, inv_sc2, p, m, v, slot, t, flags);
}

#ifndef BLK
#define BLK 256u
#endif
__kernel void adam_rows_blocks(const uint n, const int width, const int split, const float step_a,
                               const float step_b, const float beta1, const float beta2, const float eps,
                               const float inv_sc2,
                               __global float* p,         // [n]
                               __global const float* g,   // [n]
                               __global float* m,         // [n]
                               __global float* v,         // [n]
                               const int slot, const float t,
                               __global float* flags) {   // [3 * slots]
    const uint i0 = get_global_id(0) * BLK, i1 = min(n, i0 + BLK);
    uint bad_p = 0u, bad_g = 0u, bad_n = 0u;
    const float step1 = split > 0 ? step_a : step_b;  // the rate when width is 1 (every group of the trainer)
    for (uint i = i0; i < i1; ++i) {
        const float step = width == 1 ? step1 : (((int)(i % (uint)width) < split) ? step_a : step_b);
        const float gi = g[i];
        float pi;
        const float pn = adam_value(i, gi, step, beta1, beta2, eps, inv_sc2, p, m, v, &pi);
        bad_p |= adam_not_finite(pi);
        bad_g |= adam_not_finite(gi);
        bad_n |= adam_not_finite(pn);
    }
    adam_flags(bad_p != 0u, bad_g != 0u, bad_n != 0u, slot, t, flags);
}
