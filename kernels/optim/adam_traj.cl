// Owns: Adam for the parameter groups whose gradient a training step leaves in compact form, and the
// kernel that writes that gradient out in full (for tests and the whole-step gradient check).
// A trajectory coefficient's gradient is the basis at the step's times times a per-Gaussian vector: with
// mu(t) = mean + sum_j b_j(t) c_j, dL/dc_j = b_j(t1) ga + b_j(t2) gb, where ga, gb [R,comps] are dL/dmu at
// t1 and t2 (the render and every other term add there), and dL/dmean = ga + gb (nb = 1, weights 1). So the
// step never stores the [R,NB,comps] gradient: it is formed here, float by float, from 10 floats per Gaussian.
// traj_grad_of() is the one definition of it that every kernel here uses. A term with no such form
// (trajectory smoothness) adds a full array gs [R,NB,COMPS] (USE_S).
// The update and the numerical guard: optim/adam_update.h, as adam_rows.cl.
// SEL (0/1, selective): a row whose compact gradient (ga, and gb) is zero in every component is left as it
// is, value and moments: a Gaussian no term reached this step does not move on momentum (lazy Adam; with
// gs the row is updated as ever). docs/training.md "Selective Adam".
// Defines: NB (basis values per row), COMPS (components per basis value), USE_B, USE_S, SEL (0/1: the gb and gs
// inputs, the rule above): constants, so that the index arithmetic is multiplications and the CPU build vectorises (with
// run-time values it ran 2-3x slower than adam_rows over the full gradient).

#include "optim/adam_update.h"

#ifndef NB
#define NB 1u
#endif
#ifndef COMPS
#define COMPS 3u
#endif
#ifndef USE_B
#define USE_B 1
#endif
#ifndef USE_S
#define USE_S 0
#endif
#ifndef SEL
#define SEL 0
#endif

// Whether row r's compact gradient is zero in every component (with SEL and no gs; else false).
inline bool traj_row_untouched(const uint r, __global const float* ga, __global const float* gb) {
#if SEL && !USE_S
    uint any = 0u;
    for (uint d = 0; d < COMPS; ++d) {
        any |= as_uint(ga[r * COMPS + d]) << 1;  // +0 and -0 both count as zero
#if USE_B
        any |= as_uint(gb[r * COMPS + d]) << 1;
#endif
    }
    return any == 0u;
#else
    return false;
#endif
}

// Element i of [R, NB, COMPS] from its basis weights and its row's values: wa ga (+ wb gb) (+ gs[i]).
inline float traj_grad_of(const uint i, const float wa, const float ga, const float wb, const float gb,
                          __global const float* gs) {
    float g = wa * ga;
#if USE_B
    g += wb * gb;
#endif
#if USE_S
    g += gs[i];
#endif
    return g;
}

// Element i of [R, NB, COMPS]: wa[j] ga[r, d] (+ wb[j] gb[r, d]) (+ gs[i]).
inline float traj_grad(const uint i, __global const float* ga, __global const float* gb,
                       __global const float* wa, __global const float* wb, __global const float* gs) {
    const uint r = i / (NB * COMPS), rem = i % (NB * COMPS);
    const uint j = rem / COMPS, d = rem % COMPS;
    const uint k = r * COMPS + d;
    return traj_grad_of(i, wa[j], ga[k], USE_B ? wb[j] : 0.f, USE_B ? gb[k] : 0.f, gs);
}

// One work-item per float of p [R, NB, COMPS]; basis index j < split takes step_a, the rest step_b (the
// rates lr / c1, and inv_sc2 = 1 / sqrt(c2), made by the host in double: optim/adam_update.h).
__kernel void adam_traj(const uint n, const int split, const float step_a,
                        const float step_b, const float beta1, const float beta2, const float eps,
                        const float inv_sc2,
                        __global float* p,          // [R,NB,COMPS], n = R NB COMPS
                        __global const float* ga,   // [R,COMPS] dL/d(value at t1)
                        __global const float* gb,   // [R,COMPS] dL/d(value at t2) (USE_B)
                        __global const float* wa,   // [NB] weights of ga (the basis at t1, or 1)
                        __global const float* wb,   // [NB] weights of gb
                        __global const float* gs,   // [n] added gradient (USE_S)
                        __global float* m,          // [n]
                        __global float* v,          // [n]
                        const int slot, const float t,
                        __global float* flags) {    // [3 * slots]
    const uint i = get_global_id(0);
    if (i >= n) return;
    if (traj_row_untouched(i / (NB * COMPS), ga, gb)) return;
    const float step = ((int)((i / COMPS) % NB) < split) ? step_a : step_b;
    adam_update(i, traj_grad(i, ga, gb, wa, wb, gs), step, beta1, beta2, eps, inv_sc2, p, m, v, slot, t, flags);
}

// The same update for CPU devices: one work-item (work-group 1) per block of RB rows. The steps
// of each row position and the basis weights are made once; per row, its gradient is formed first, basis
// value by basis value (COMPS floats each: indexing the row's values by e % COMPS kept that loop scalar, a
// quarter of the kernel's time on PoCL), then the update runs along the row with the guard's tests ORed up
// as integers, so that the compiler vectorises the loop (one work-item per float gathers ga, wa there, and
// the guard's branches turn into lane shuffles).
#ifndef RB
#define RB 32u
#endif
__kernel void adam_traj_rows(const uint rows, const int split, const float step_a,
                             const float step_b, const float beta1, const float beta2, const float eps,
                             const float inv_sc2,
                             __global float* p,          // [R,NB,COMPS]
                             __global const float* ga,   // [R,COMPS]
                             __global const float* gb,   // [R,COMPS] (USE_B)
                             __global const float* wa,   // [NB]
                             __global const float* wb,   // [NB]
                             __global const float* gs,   // [R,NB,COMPS] (USE_S)
                             __global float* m,          // [R,NB,COMPS]
                             __global float* v,          // [R,NB,COMPS]
                             const int slot, const float t,
                             __global float* flags) {    // [3 * slots]
    const uint r0 = get_global_id(0) * RB;
    const uint r1 = min(rows, r0 + RB);
#define ROW (NB * COMPS)
    // Per row position e = j COMPS + d: its step; per basis index j: its weights.
    float step[ROW], ka[NB], kb[NB];
    for (uint e = 0; e < ROW; ++e) step[e] = (int)(e / COMPS) < split ? step_a : step_b;
    for (uint j = 0; j < NB; ++j) {
        ka[j] = wa[j];
        kb[j] = USE_B ? wb[j] : 0.f;
    }
    // The guard's tests as integer ORs (adam_not_finite), which vectorise.
    uint bad_p = 0u, bad_g = 0u, bad_n = 0u;
    for (uint r = r0; r < r1; ++r) {
        if (traj_row_untouched(r, ga, gb)) continue;
        float a[COMPS], b[COMPS], g[ROW];
        for (uint d = 0; d < COMPS; ++d) {
            a[d] = ga[r * COMPS + d];
            b[d] = USE_B ? gb[r * COMPS + d] : 0.f;
        }
        const uint base = r * ROW;
        for (uint j = 0; j < NB; ++j)
            for (uint d = 0; d < COMPS; ++d)
                g[j * COMPS + d] = traj_grad_of(base + j * COMPS + d, ka[j], a[d], kb[j], b[d], gs);
        for (uint e = 0; e < ROW; ++e) {
            float pi;
            const float pn = adam_value(base + e, g[e], step[e], beta1, beta2, eps, inv_sc2, p, m, v, &pi);
            bad_p |= adam_not_finite(pi);
            bad_g |= adam_not_finite(g[e]);
            bad_n |= adam_not_finite(pn);
        }
    }
#undef ROW
    adam_flags(bad_p != 0u, bad_g != 0u, bad_n != 0u, slot, t, flags);
}

// out [R, NB, COMPS] <- the gradient adam_traj forms (one work-item per float).
__kernel void traj_grad_expand(const uint n,
                               __global const float* ga,   // [R,COMPS]
                               __global const float* gb,   // [R,COMPS] (USE_B)
                               __global const float* wa,   // [NB]
                               __global const float* wb,   // [NB]
                               __global const float* gs,   // [n] (USE_S)
                               __global float* out) {      // [n]
    const uint i = get_global_id(0);
    if (i >= n) return;
    out[i] = traj_grad(i, ga, gb, wa, wb, gs);
}
