// Owns: one Adam update of element i with its gradient gi already formed, and the numerical guard's flags
// (the first step t at which the value before the update, the gradient or the updated value was not finite;
// slot < 0: no guard). Shared by adam_rows.cl and adam_traj.cl.
#ifndef VGR_ADAM_UPDATE_H
#define VGR_ADAM_UPDATE_H

inline void adam_update(const uint i, const float gi, const float lr, const float beta1, const float beta2,
                        const float eps, const float c1, const float c2,
                        __global float* p,       // [n]
                        __global float* m,       // [n]
                        __global float* v,       // [n]
                        const int slot, const float t,
                        __global float* flags) { // [3 * slots]
    const float pi = p[i];
    const float mi = beta1 * m[i] + (1.f - beta1) * gi;
    const float vi = beta2 * v[i] + (1.f - beta2) * gi * gi;
    m[i] = mi;
    v[i] = vi;
    const float pn = pi - lr * (mi / c1) / (sqrt(vi / c2) + eps);
    p[i] = pn;
    if (slot >= 0) {
        if (!isfinite(pi) && flags[3 * slot] == 0.f) flags[3 * slot] = t;
        if (!isfinite(gi) && flags[3 * slot + 1] == 0.f) flags[3 * slot + 1] = t;
        if (!isfinite(pn) && flags[3 * slot + 2] == 0.f) flags[3 * slot + 2] = t;
    }
}

#endif
