// Owns: the backward of the projection stage. One work-item per Gaussian: sums its intersection entries'
// gradient records (written by rasterize_backward) in emission order (or reads its atomic accumulator), then carries the 2D gradients back
// through the orthographic EWA projection, the view transform and the trajectory to every parameter:
// means, quats, log_scales, opacity_logits, colors, pos_coefs, rot_coefs, extras; plus the densification
// statistic grad2d_norm. Reads the rotation at tau that project_forward saved and recomputes the rest of
// the forward from it (the orthographic projection's gradients do not depend on the position).
// Culled Gaussians get zero gradients. With accumulate != 0 the gradients are added to the outputs.
// With COEF_GRADS 0 the trajectory coefficients' gradients are not written (v_pos_coefs, v_rot_coefs are not
// touched): v_means and v_quats then are the gradients on the position and rotation at tau, from which the
// caller forms them (the trainer, inside Adam: kernels/optim/adam_traj.cl).
// With RECORDS_SUMMED 1 `records` holds the sums already ([N,REC], kernels/splat/sum_records.cl).
// Defines: TRAJ_P, TRAJ_L, CHANNELS, COEF_GRADS (default 1), RECORDS_SUMMED (default 0).
#include "splat/projection.h"
#include "splat/grad_record.h"

#ifndef COEF_GRADS
#define COEF_GRADS 1
#endif
#ifndef RECORDS_SUMMED
#define RECORDS_SUMMED 0
#endif

#define OUT(buf, idx, val) buf[idx] = (accumulate ? buf[idx] : 0.f) + (val)

__kernel void project_backward(const uint n, const int width, const int height, const uint cap,
                               const float16 view, const int accumulate,
                               __global const float* q_tau,          // [N,4] rotation at tau (project_forward)
                               __global const float* log_scales,     // [N,3]
                               __global const float* opacity_logits, // [N]
                               __global const float* basis,          // [NB] trajectory basis at tau
                               __global const uint* ntiles,          // [N]
                               __global const uint* gauss_offset,    // [N]
                               __global const float* records,        // [M,REC0] (grad_record.h), or [N,REC] with GRAD_ATOMIC or RECORDS_SUMMED
                               __global const float* records1,       // [M,REC_CG] channel groups 1..3
                               __global const float* records2,       //   (REC_GROUPS > 1; else unused)
                               __global const float* records3,
                               __global float* v_means,              // [N,3]
                               __global float* v_quats,              // [N,4]
                               __global float* v_log_scales,         // [N,3]
                               __global float* v_opacity_logits,     // [N]
                               __global float* v_colors,             // [N,3]
                               __global float* v_pos_coefs,          // [N,NB,3]
                               __global float* v_rot_coefs,          // [N,NB_ROT,4]
                               __global float* v_extras,             // [N,C]
                               __global float* grad2d_norm) {        // [N]
    const uint i = get_global_id(0);
    if (i >= n) return;
    float r[REC];
    for (int c = 0; c < REC; ++c) r[c] = 0.f;
    const uint cnt = ntiles[i];
#if RECORDS_SUMMED
    if (cnt > 0)
        for (int c = 0; c < REC; ++c) r[c] = records[(size_t)i * REC + c];
#elif GRAD_ATOMIC
    if (cnt > 0)
        for (int c = 0; c < REC; ++c) r[c] = *REC_PTR(records, records1, records2, records3, i, c);
#else
    if (cnt > 0) {
        const uint off = gauss_offset[i];
        for (uint e = 0; e < cnt && off + e < cap; ++e) {  // entries past the capacity were dropped
            for (int c = 0; c < REC; ++c) r[c] += *REC_PTR(records, records1, records2, records3, off + e, c);
        }
    }
#endif
    const bool visible = cnt > 0;

    // Recompute the forward.
    const float4 q = vload4(i, q_tau);
    float V[16];
    vstore16(view, 0, V);
    EwaCovariance ec;
    ewa_covariance(q, vload3(i, log_scales), V, width, height, &ec);
    const float qn = ec.qn;
    const float4 qh = ec.qh;
    const float* s = ec.s;
    const float* Wm = ec.Wm;
    const float* U = ec.U;
    const float c00 = ec.c00, c01 = ec.c01, c11 = ec.c11, det = ec.det;
    const float fx = 0.5f * (float)width, fy = 0.5f * (float)height;
    const float ia = c11 / det, ib = -c01 / det, ic = c00 / det;  // conic

    // conic -> covariance: dL/dCov = -Inv G Inv with G = [[va, vb/2], [vb/2, vc]].
    const float va = r[VGR_REC_CONIC + 0], vb = 0.5f * r[VGR_REC_CONIC + 1], vc = r[VGR_REC_CONIC + 2];
    // Inv G
    const float m00 = ia * va + ib * vb, m01 = ia * vb + ib * vc;
    const float m10 = ib * va + ic * vb, m11 = ib * vb + ic * vc;
    // -(Inv G) Inv
    const float d00 = -(m00 * ia + m01 * ib);
    const float d01 = -(m00 * ib + m01 * ic);
    const float d11 = -(m10 * ib + m11 * ic);
    const float v_sxx = fx * fx * d00, v_sxy = fx * fy * 2.f * d01, v_syy = fy * fy * d11;
    // Sigma entries -> U (rows 0 and 1 only: the depth row does not reach the 2D covariance).
    float vU[9] = {0.f, 0.f, 0.f, 0.f, 0.f, 0.f, 0.f, 0.f, 0.f};
    for (int c = 0; c < 3; ++c) {
        vU[c] = 2.f * v_sxx * U[c] + v_sxy * U[3 + c];
        vU[3 + c] = v_sxy * U[c] + 2.f * v_syy * U[3 + c];
    }
    float vR[9];
    float vs[3];
    for (int c = 0; c < 3; ++c) {
        vs[c] = 0.f;
        for (int a = 0; a < 3; ++a) vs[c] += vU[a * 3 + c] * Wm[a * 3 + c];
    }
    for (int m = 0; m < 3; ++m)
        for (int c = 0; c < 3; ++c) {
            float acc = 0.f;
            for (int a = 0; a < 3; ++a) acc += V[a * 3 + m] * vU[a * 3 + c] * s[c];
            vR[m * 3 + c] = acc;
        }
    const float4 v_qh = quat_to_rot_vjp(qh.s0, qh.s1, qh.s2, qh.s3, vR);
    float4 v_q = (v_qh - qh * dot(qh, v_qh)) * qn;

    // Position: p = Rv mu + tv; u = (p.x + 1) fx - 0.5, v = (p.y + 1) fy - 0.5, depth = p.z.
    const float vpx = r[VGR_REC_UV + 0] * fx, vpy = r[VGR_REC_UV + 1] * fy, vpz = r[VGR_REC_DEPTH];
    float3 v_mu = (float3)(V[0] * vpx + V[3] * vpy + V[6] * vpz, V[1] * vpx + V[4] * vpy + V[7] * vpz,
                           V[2] * vpx + V[5] * vpy + V[8] * vpz);
    float3 v_ls = (float3)(vs[0] * s[0], vs[1] * s[1], vs[2] * s[2]);
    const float o = 1.f / (1.f + exp(-opacity_logits[i]));
    float v_logit = r[VGR_REC_OPACITY] * o * (1.f - o);
    if (!visible) {
        v_mu = (float3)(0.f, 0.f, 0.f);
        v_q = (float4)(0.f, 0.f, 0.f, 0.f);
        v_ls = (float3)(0.f, 0.f, 0.f);
        v_logit = 0.f;
    }

    OUT(v_means, 3 * i + 0, v_mu.x);
    OUT(v_means, 3 * i + 1, v_mu.y);
    OUT(v_means, 3 * i + 2, v_mu.z);
    OUT(v_quats, 4 * i + 0, v_q.s0);
    OUT(v_quats, 4 * i + 1, v_q.s1);
    OUT(v_quats, 4 * i + 2, v_q.s2);
    OUT(v_quats, 4 * i + 3, v_q.s3);
    OUT(v_log_scales, 3 * i + 0, v_ls.x);
    OUT(v_log_scales, 3 * i + 1, v_ls.y);
    OUT(v_log_scales, 3 * i + 2, v_ls.z);
    OUT(v_opacity_logits, i, v_logit);
    OUT(v_colors, 3 * i + 0, r[VGR_REC_COLOR + 0]);
    OUT(v_colors, 3 * i + 1, r[VGR_REC_COLOR + 1]);
    OUT(v_colors, 3 * i + 2, r[VGR_REC_COLOR + 2]);
    for (int c = 0; c < CHANNELS; ++c) OUT(v_extras, i * CHANNELS + c, r[VGR_REC_EXTRAS + c]);
#if COEF_GRADS
    for (int j = 0; j < TRAJ_NB; ++j) {
        const float b = basis[j];
        const uint pb = (i * TRAJ_NB + j) * 3;
        OUT(v_pos_coefs, pb + 0, b * v_mu.x);
        OUT(v_pos_coefs, pb + 1, b * v_mu.y);
        OUT(v_pos_coefs, pb + 2, b * v_mu.z);
    }
    for (int j = 0; j < TRAJ_NB_ROT; ++j) {
        const float b = basis[j];
        const uint rb = (i * TRAJ_NB_ROT + j) * 4;
        OUT(v_rot_coefs, rb + 0, b * v_q.s0);
        OUT(v_rot_coefs, rb + 1, b * v_q.s1);
        OUT(v_rot_coefs, rb + 2, b * v_q.s2);
        OUT(v_rot_coefs, rb + 3, b * v_q.s3);
    }
#endif
    const float g2 = visible ? sqrt(vpx * vpx + vpy * vpy) : 0.f;
    OUT(grad2d_norm, i, g2);
}
