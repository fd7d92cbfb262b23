// Owns: the per-Gaussian math shared by the projection's forward (project.cl) and backward
// (project_bwd.cl): the trajectory at the frame's basis and the orthographic EWA covariance
// (docs/conventions.md), computed the same way in both so the backward differentiates exactly what the
// forward rendered. Defines: TRAJ_P, TRAJ_L (common/camera.h).
#ifndef VGR_PROJECTION_H
#define VGR_PROJECTION_H

#include "common/camera.h"
#include "common/quat.h"
#include "common/splat_constants.h"

// mu(tau) = mean + sum_j basis_j pos_coefs_j; q(tau) = quat + sum_j basis_j rot_coefs_j (unnormalised).
inline void trajectory_at(uint i, __global const float* means, __global const float* quats,
                          __global const float* pos_coefs, __global const float* rot_coefs,
                          __global const float* basis, float3* mu_out, float4* q_out) {
    float3 mu = vload3(i, means);
    float4 q = vload4(i, quats);
    for (int j = 0; j < TRAJ_NB; ++j) {
        const float b = basis[j];
        mu += b * vload3(i * TRAJ_NB + j, pos_coefs);
        q += b * vload4(i * TRAJ_NB + j, rot_coefs);
    }
    *mu_out = mu;
    *q_out = q;
}

// Sigma = Rv R S S^T R^T Rv^T and cov2d = J Sigma J^T + lowpass, J = diag(W/2, H/2).
typedef struct {
    float4 qh;           // normalised quaternion
    float qn;            // 1 / |q|
    float R[9];          // rotation of qh, row-major
    float Wm[9];         // Rv R
    float U[9];          // Rv R S
    float s[3];          // exp(log_scales)
    float c00, c01, c11;  // 2D covariance
    float det;
} EwaCovariance;

inline void ewa_covariance(float4 q, float3 log_scale, const float* V, int width, int height, EwaCovariance* e) {
    e->qn = rsqrt(max(dot(q, q), 1e-30f));
    e->qh = q * e->qn;
    quat_to_rot(e->qh.s0, e->qh.s1, e->qh.s2, e->qh.s3, e->R);
    const float3 s3 = exp(log_scale);
    e->s[0] = s3.x;
    e->s[1] = s3.y;
    e->s[2] = s3.z;
    for (int a = 0; a < 3; ++a)
        for (int c = 0; c < 3; ++c) {
            e->Wm[a * 3 + c] = V[a * 3 + 0] * e->R[0 * 3 + c] + V[a * 3 + 1] * e->R[1 * 3 + c] + V[a * 3 + 2] * e->R[2 * 3 + c];
            e->U[a * 3 + c] = e->Wm[a * 3 + c] * e->s[c];
        }
    const float* U = e->U;
    const float sxx = U[0] * U[0] + U[1] * U[1] + U[2] * U[2];
    const float sxy = U[0] * U[3] + U[1] * U[4] + U[2] * U[5];
    const float syy = U[3] * U[3] + U[4] * U[4] + U[5] * U[5];
    const float fx = 0.5f * (float)width, fy = 0.5f * (float)height;
    e->c00 = fx * fx * sxx + VGR_LOWPASS;
    e->c01 = fx * fy * sxy;
    e->c11 = fy * fy * syy + VGR_LOWPASS;
    e->det = e->c00 * e->c11 - e->c01 * e->c01;
}

#endif
