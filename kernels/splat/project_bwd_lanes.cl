// Owns: the backward of the projection stage in lanes, for CPU devices (project_forward_lanes'
// counterpart, splat/project_lanes.cl). One work-item handles PL = 8 Gaussians: each lane's gradient record
// is summed as project_backward (project_bwd.cl) sums it (read from sum_records' sums on CPU devices by
// default: summed here, as one stream of eight Gaussians' entries, it measured slower), then the carry back through the orthographic EWA
// projection, the view transform and the opacity runs on float8 lanes, and the outputs are written lane by
// lane. Same outputs, modes (accumulate, COEF_GRADS, RECORDS_SUMMED, GRAD_ATOMIC, record groups) and rules as
// project_backward, to float rounding.
// Defines: TRAJ_P, TRAJ_L, TRAJ_NB_ROT, CHANNELS, COEF_GRADS (default 1), RECORDS_SUMMED (default 0).
#include "splat/projection.h"
#include "splat/projection_lanes.h"
#include "splat/grad_record.h"

#ifndef COEF_GRADS
#define COEF_GRADS 1
#endif
#ifndef RECORDS_SUMMED
#define RECORDS_SUMMED 0
#endif

#define PL 8
#define OUT(buf, idx, val) buf[idx] = (accumulate ? buf[idx] : 0.f) + (val)

__kernel void project_backward_lanes(const uint n, const int width, const int height, const uint cap,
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
    const uint g0 = get_global_id(0) * PL;
    if (g0 >= n) return;
    // Each lane's record sums (its entries lie one after another in emission order, and the lanes' entries
    // follow each other: one stream); the extra channels' sums are written at once, the first
    // VGR_REC_EXTRAS kept for the lanes. Lanes past n repeat Gaussian n - 1 and are never written.
    float a_r[VGR_REC_EXTRAS][PL];
    float a_qw[PL], a_qx[PL], a_qy[PL], a_qz[PL], a_sx[PL], a_sy[PL], a_sz[PL], a_lo[PL];
    int a_vis[PL];
    for (int l = 0; l < PL; ++l) {
        const uint i = min(g0 + (uint)l, n - 1u);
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
            for (uint e = 0; e < cnt && off + e < cap; ++e)  // entries past the capacity were dropped
                for (int c = 0; c < REC; ++c) r[c] += *REC_PTR(records, records1, records2, records3, off + e, c);
        }
#endif
        for (int c = 0; c < VGR_REC_EXTRAS; ++c) a_r[c][l] = r[c];
        if (g0 + (uint)l < n)
            for (int c = 0; c < CHANNELS; ++c) OUT(v_extras, i * CHANNELS + c, r[VGR_REC_EXTRAS + c]);
        a_vis[l] = cnt > 0 ? -1 : 0;
        const float4 q = vload4(i, q_tau);
        a_qw[l] = q.s0;
        a_qx[l] = q.s1;
        a_qy[l] = q.s2;
        a_qz[l] = q.s3;
        const float3 ls = vload3(i, log_scales);
        a_sx[l] = ls.x;
        a_sy[l] = ls.y;
        a_sz[l] = ls.z;
        a_lo[l] = opacity_logits[i];
    }
    const int8 visible = vload8(0, a_vis);

    // Recompute the forward (ewa_covariance in splat/projection.h) on lanes.
    float V[16];
    vstore16(view, 0, V);
    EwaLanes ec;
    ewa_covariance_lanes(vload8(0, a_qw), vload8(0, a_qx), vload8(0, a_qy), vload8(0, a_qz), vload8(0, a_sx),
                         vload8(0, a_sy), vload8(0, a_sz), V, width, height, &ec);
    const float8 w = ec.w, x = ec.x, y = ec.y, z = ec.z, qn = ec.qn;
    const float8* s = ec.s;
    const float8* Wm = ec.Wm;
    const float8* U = ec.U;
    const float8 c00 = ec.c00, c01 = ec.c01, c11 = ec.c11, det = ec.det;
    const float fx = 0.5f * (float)width, fy = 0.5f * (float)height;
    const float8 ia = c11 / det, ib = -c01 / det, ic = c00 / det;  // conic

    // conic -> covariance: dL/dCov = -Inv G Inv with G = [[va, vb/2], [vb/2, vc]] (as project_backward).
    const float8 va = vload8(0, a_r[VGR_REC_CONIC + 0]), vb = 0.5f * vload8(0, a_r[VGR_REC_CONIC + 1]),
                 vc = vload8(0, a_r[VGR_REC_CONIC + 2]);
    const float8 m00 = ia * va + ib * vb, m01 = ia * vb + ib * vc;
    const float8 m10 = ib * va + ic * vb, m11 = ib * vb + ic * vc;
    const float8 d00 = -(m00 * ia + m01 * ib);
    const float8 d01 = -(m00 * ib + m01 * ic);
    const float8 d11 = -(m10 * ib + m11 * ic);
    const float8 v_sxx = fx * fx * d00, v_sxy = fx * fy * 2.f * d01, v_syy = fy * fy * d11;
    float8 vU[6];
    for (int c = 0; c < 3; ++c) {
        vU[c] = 2.f * v_sxx * U[c] + v_sxy * U[3 + c];
        vU[3 + c] = v_sxy * U[c] + 2.f * v_syy * U[3 + c];
    }
    float8 vs[3], vR[9];
    for (int c = 0; c < 3; ++c) vs[c] = vU[c] * Wm[c] + vU[3 + c] * Wm[3 + c];
    for (int m = 0; m < 3; ++m)
        for (int c = 0; c < 3; ++c) vR[m * 3 + c] = V[0 * 3 + m] * vU[c] * s[c] + V[1 * 3 + m] * vU[3 + c] * s[c];
    // quat_to_rot_vjp (common/quat.h) on lanes, then through the normalisation.
    const float8 g0q = 2.f * (-z * vR[1] + y * vR[2] + z * vR[3] - x * vR[5] - y * vR[6] + x * vR[7]);
    const float8 g1q = 2.f * (y * vR[1] + z * vR[2] + y * vR[3] - 2.f * x * vR[4] - w * vR[5] + z * vR[6] + w * vR[7] -
                              2.f * x * vR[8]);
    const float8 g2q = 2.f * (-2.f * y * vR[0] + x * vR[1] + w * vR[2] + x * vR[3] + z * vR[5] - w * vR[6] + z * vR[7] -
                              2.f * y * vR[8]);
    const float8 g3q = 2.f * (-2.f * z * vR[0] - w * vR[1] + x * vR[2] + w * vR[3] - 2.f * z * vR[4] + y * vR[5] +
                              x * vR[6] + y * vR[7]);
    const float8 dq = w * g0q + x * g1q + y * g2q + z * g3q;
    const float8 zero = (float8)(0.f);
    const float8 vq0 = select(zero, (g0q - w * dq) * qn, visible), vq1 = select(zero, (g1q - x * dq) * qn, visible);
    const float8 vq2 = select(zero, (g2q - y * dq) * qn, visible), vq3 = select(zero, (g3q - z * dq) * qn, visible);

    // Position: p = Rv mu + tv; u = (p.x + 1) fx - 0.5, v = (p.y + 1) fy - 0.5, depth = p.z.
    const float8 vpx = vload8(0, a_r[VGR_REC_UV + 0]) * fx, vpy = vload8(0, a_r[VGR_REC_UV + 1]) * fy;
    const float8 vpz = vload8(0, a_r[VGR_REC_DEPTH]);
    const float8 vmx = select(zero, V[0] * vpx + V[3] * vpy + V[6] * vpz, visible);
    const float8 vmy = select(zero, V[1] * vpx + V[4] * vpy + V[7] * vpz, visible);
    const float8 vmz = select(zero, V[2] * vpx + V[5] * vpy + V[8] * vpz, visible);
    const float8 vl0 = select(zero, vs[0] * s[0], visible), vl1 = select(zero, vs[1] * s[1], visible);
    const float8 vl2 = select(zero, vs[2] * s[2], visible);
    const float8 o = 1.f / (1.f + exp(-vload8(0, a_lo)));
    const float8 vlogit = select(zero, vload8(0, a_r[VGR_REC_OPACITY]) * o * (1.f - o), visible);
    const float8 g2 = select(zero, sqrt(vpx * vpx + vpy * vpy), visible);

    float o_m[3][PL], o_q[4][PL], o_ls[3][PL], o_lo[PL], o_g2[PL];
    vstore8(vmx, 0, o_m[0]);
    vstore8(vmy, 0, o_m[1]);
    vstore8(vmz, 0, o_m[2]);
    vstore8(vq0, 0, o_q[0]);
    vstore8(vq1, 0, o_q[1]);
    vstore8(vq2, 0, o_q[2]);
    vstore8(vq3, 0, o_q[3]);
    vstore8(vl0, 0, o_ls[0]);
    vstore8(vl1, 0, o_ls[1]);
    vstore8(vl2, 0, o_ls[2]);
    vstore8(vlogit, 0, o_lo);
    vstore8(g2, 0, o_g2);
    for (int l = 0; l < PL; ++l) {
        const uint i = g0 + (uint)l;
        if (i >= n) break;
        for (int c = 0; c < 3; ++c) OUT(v_means, 3 * i + c, o_m[c][l]);
        for (int c = 0; c < 4; ++c) OUT(v_quats, 4 * i + c, o_q[c][l]);
        for (int c = 0; c < 3; ++c) OUT(v_log_scales, 3 * i + c, o_ls[c][l]);
        OUT(v_opacity_logits, i, o_lo[l]);
        for (int c = 0; c < 3; ++c) OUT(v_colors, 3 * i + c, a_r[VGR_REC_COLOR + c][l]);
#if COEF_GRADS
        for (int j = 0; j < TRAJ_NB; ++j) {
            const float b = basis[j];
            const uint pb = (i * TRAJ_NB + j) * 3;
            for (int c = 0; c < 3; ++c) OUT(v_pos_coefs, pb + c, b * o_m[c][l]);
        }
        for (int j = 0; j < TRAJ_NB_ROT; ++j) {
            const float b = basis[j];
            const uint rb = (i * TRAJ_NB_ROT + j) * 4;
            for (int c = 0; c < 4; ++c) OUT(v_rot_coefs, rb + c, b * o_q[c][l]);
        }
#endif
        OUT(grad2d_norm, i, o_g2[l]);
    }
}
