// Owns: the trainer's per-Gaussian positions at a time and its extra render channels per Gaussian with
// their backward. Channels [0, F) are the Gaussian's projected position at the second time t2 (F = 2: u, v
// in pixels; F = 0 without the flow loss), channels [F, F + A) its attributes (labels, features).
// Defines: TRAJ_P, TRAJ_L.
#include "common/camera.h"

// Positions at the time of `basis`: evaluated once a step at t2 for the position channels and the
// per-Gaussian motion term, and by ARAP at its rebuilds.
__kernel void eval_positions(const uint n,
                             __global const float* means,      // [N,3]
                             __global const float* pos_coefs,  // [N,NB,3]
                             __global const float* basis,      // [NB]
                             __global float* out) {            // [N,3]
    const uint i = get_global_id(0);
    if (i < n) vstore3(position_at(i, means, pos_coefs, basis), i, out);
}

__kernel void build_extras(const uint n, const int width, const int height, const float16 view,
                           const int F, const int A,
                           __global const float* pos2,       // [N,3] positions at t2 (eval_positions)
                           __global const float* attrs,      // [N,A]
                           __global float* extras) {         // [N,F+A]
    const uint i = get_global_id(0);
    if (i >= n) return;
    const int C = F + A;
    if (F > 0) {
        const float3 mu = vload3(i, pos2);
        const float px = view.s0 * mu.x + view.s1 * mu.y + view.s2 * mu.z + view.s9;
        const float py = view.s3 * mu.x + view.s4 * mu.y + view.s5 * mu.z + view.sa;
        extras[i * C + 0] = (px + 1.f) * 0.5f * (float)width - 0.5f;
        extras[i * C + 1] = (py + 1.f) * 0.5f * (float)height - 0.5f;
    }
    for (int a = 0; a < A; ++a) extras[i * C + F + a] = attrs[i * A + a];
}

// v_extras [N,F+A] from the engine -> v_mu2, the gradient on the position at t2 (added; the trainer's Adam
// carries it to means and pos_coefs, kernels/optim/adam_traj.cl), and v_attrs (written).
__kernel void extras_backward(const uint n, const int width, const int height, const float16 view,
                              const int F, const int A,
                              __global const float* v_extras,   // [N,F+A]
                              __global float* v_mu2,            // [N,3] accumulated
                              __global float* v_attrs) {        // [N,A]
    const uint i = get_global_id(0);
    if (i >= n) return;
    const int C = F + A;
    if (F > 0) {
        const float vx = v_extras[i * C + 0] * 0.5f * (float)width;
        const float vy = v_extras[i * C + 1] * 0.5f * (float)height;
        const float3 vmu = (float3)(view.s0 * vx + view.s3 * vy, view.s1 * vx + view.s4 * vy, view.s2 * vx + view.s5 * vy);
        vstore3(vload3(i, v_mu2) + vmu, i, v_mu2);
    }
    for (int a = 0; a < A; ++a) v_attrs[i * A + a] = v_extras[i * C + F + a];
}
