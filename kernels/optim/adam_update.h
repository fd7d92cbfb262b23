// Owns: one Adam update of element i with its gradient gi already formed, and the numerical guard's flags
// (the first step t at which the value before the update, the gradient or the updated value was not finite;
// slot < 0: no guard). Shared by adam_rows.cl and adam_traj.cl; adam_value and adam_flags apart for a kernel
// that updates many values per work-item and sets the flags once.
#ifndef VGR_ADAM_UPDATE_H
#define VGR_ADAM_UPDATE_H

// The update of element i alone: m, v, p written; returns the value before it in *before. The bias
// corrections c1 = 1 - beta1^t, c2 = 1 - beta2^t come folded into two factors the host makes once a launch,
// in double (src/train/adam.cpp, fold_rates): step = lr / c1 and inv_sc2 = 1 / sqrt(c2), so
// lr (m / c1) / (sqrt(v / c2) + eps) is one division and one square root per element (three divisions
// before; on CPU devices their latency was 40% of the trajectory update's time).
inline float adam_value(const uint i, const float gi, const float step, const float beta1, const float beta2,
                        const float eps, const float inv_sc2,
                        __global float* p,       // [n]
                        __global float* m,       // [n]
                        __global float* v,       // [n]
                        float* before) {
    const float pi = p[i];
    const float mi = beta1 * m[i] + (1.f - beta1) * gi;
    const float vi = beta2 * v[i] + (1.f - beta2) * gi * gi;
    m[i] = mi;
    v[i] = vi;
    const float pn = pi - step * mi / (sqrt(vi) * inv_sc2 + eps);
    p[i] = pn;
    *before = pi;
    return pn;
}

// 1 where x is not finite (its exponent bits all ones), as an integer: a loop can OR it up and still
// vectorise (a bool from isfinite() there turned into lane shuffles on PoCL).
inline uint adam_not_finite(const float x) { return (as_uint(x) & 0x7f800000u) == 0x7f800000u ? 1u : 0u; }

// The guard's flags of one slot for a value before the update, a gradient and an updated value that were
// (somewhere) not finite.
inline void adam_flags(const bool bad_before, const bool bad_grad, const bool bad_after, const int slot,
                       const float t, __global float* flags) {  // [3 * slots]
    if (slot < 0) return;
    if (bad_before && flags[3 * slot] == 0.f) flags[3 * slot] = t;
    if (bad_grad && flags[3 * slot + 1] == 0.f) flags[3 * slot + 1] = t;
    if (bad_after && flags[3 * slot + 2] == 0.f) flags[3 * slot + 2] = t;
}

inline void adam_update(const uint i, const float gi, const float step, const float beta1, const float beta2,
                        const float eps, const float inv_sc2,
                        __global float* p,       // [n]
                        __global float* m,       // [n]
                        __global float* v,       // [n]
                        const int slot, const float t,
                        __global float* flags) { // [3 * slots]
    float pi;
    const float pn = adam_value(i, gi, step, beta1, beta2, eps, inv_sc2, p, m, v, &pi);
    if (slot >= 0) adam_flags(!isfinite(pi), !isfinite(gi), !isfinite(pn), slot, t, flags);
}

#endif
