// Owns: the as-rigid-as-possible neighbour term (METHOD.md). For M sampled nodes with K nearest
// neighbours (found at t1, radius-limited, the first 3 always kept), the best rotation R_i between the
// neighbour edges at t1 and t2 (3x3 SVD by Jacobi, no gradient through R) and the energy
// E = weight / (M K) sum_i sum_j ||e_ij(t2) - R_i e_ij(t1)||^2 with its gradient w.r.t. the positions at
// t1 and t2, carried to means and pos_coefs through the trajectory basis. Deterministic: gradients are
// written per (node, slot), the records sorted by Gaussian once per rebuild, and each Gaussian's records
// summed in record order by one work-item; the energy summed by a fixed-order reduction.
// Defines: TRAJ_P, TRAJ_L, ARAP_K.
#include "common/camera.h"

#ifndef ARAP_K
#define ARAP_K 5
#endif

// One work-item per node: the K nearest other Gaussians by position at t1.
__kernel void arap_knn(const uint m, const uint n, const float radius2,
                       __global const uint* nodes,  // [M]
                       __global const float* pos,   // [N,3] at t1
                       __global int* nbr) {         // [M,K], -1 = none
    const uint a = get_global_id(0);
    if (a >= m) return;
    const uint i = nodes[a];
    const float3 pi = vload3(i, pos);
    float best_d[ARAP_K];
    int best_j[ARAP_K];
    for (int k = 0; k < ARAP_K; ++k) {
        best_d[k] = INFINITY;
        best_j[k] = -1;
    }
    for (uint j = 0; j < n; ++j) {
        if (j == i) continue;
        const float3 d = vload3(j, pos) - pi;
        const float d2 = dot(d, d);
        if (!(d2 < best_d[ARAP_K - 1])) continue;
        int k = ARAP_K - 1;
        while (k > 0 && best_d[k - 1] > d2) {
            best_d[k] = best_d[k - 1];
            best_j[k] = best_j[k - 1];
            --k;
        }
        best_d[k] = d2;
        best_j[k] = (int)j;
    }
    for (int k = 0; k < ARAP_K; ++k) nbr[a * ARAP_K + k] = (k < 3 || best_d[k] <= radius2) ? best_j[k] : -1;
}

// Symmetric 3x3 eigen-decomposition by cyclic Jacobi: A (row-major) -> eigenvalues w, eigenvectors in
// the columns of V.
inline void jacobi3(float* A, float* w, float* V) {
    for (int k = 0; k < 9; ++k) V[k] = (k % 4 == 0) ? 1.f : 0.f;
    for (int sweep = 0; sweep < 12; ++sweep) {
        for (int p = 0; p < 2; ++p)
            for (int q = p + 1; q < 3; ++q) {
                const float apq = A[p * 3 + q];
                if (fabs(apq) < 1e-30f) continue;
                const float theta = (A[q * 3 + q] - A[p * 3 + p]) / (2.f * apq);
                // sign(0) is 0 in OpenCL C: with equal diagonal entries (theta = 0) the rotation must still be
                // 45 degrees (t = 1), or the off-diagonal entry is never removed.
                const float t = (theta >= 0.f ? 1.f : -1.f) / (fabs(theta) + sqrt(theta * theta + 1.f));
                const float c = rsqrt(t * t + 1.f), s = t * c;
                for (int k = 0; k < 3; ++k) {  // A = J^T A J
                    const float akp = A[k * 3 + p], akq = A[k * 3 + q];
                    A[k * 3 + p] = c * akp - s * akq;
                    A[k * 3 + q] = s * akp + c * akq;
                }
                for (int k = 0; k < 3; ++k) {
                    const float apk = A[p * 3 + k], aqk = A[q * 3 + k];
                    A[p * 3 + k] = c * apk - s * aqk;
                    A[q * 3 + k] = s * apk + c * aqk;
                }
                for (int k = 0; k < 3; ++k) {
                    const float vkp = V[k * 3 + p], vkq = V[k * 3 + q];
                    V[k * 3 + p] = c * vkp - s * vkq;
                    V[k * 3 + q] = s * vkp + c * vkq;
                }
            }
    }
    for (int k = 0; k < 3; ++k) w[k] = A[k * 4];
}

// R = argmax tr(R^T S) over rotations: S = U Sigma V^T, R = U diag(1, 1, det) V^T.
inline void best_rotation(const float* S, float* R) {
    float StS[9], w[3], V[9], U[9];
    for (int r = 0; r < 3; ++r)
        for (int c = 0; c < 3; ++c) StS[r * 3 + c] = S[0 * 3 + r] * S[0 * 3 + c] + S[1 * 3 + r] * S[1 * 3 + c] + S[2 * 3 + r] * S[2 * 3 + c];
    jacobi3(StS, w, V);
    // Order by decreasing eigenvalue.
    int o[3] = {0, 1, 2};
    for (int a = 0; a < 2; ++a)
        for (int b = a + 1; b < 3; ++b)
            if (w[o[b]] > w[o[a]]) {
                const int t = o[a];
                o[a] = o[b];
                o[b] = t;
            }
    float v[3][3], u[3][3];
    for (int k = 0; k < 3; ++k)
        for (int r = 0; r < 3; ++r) v[k][r] = V[r * 3 + o[k]];
    for (int k = 0; k < 2; ++k) {  // u_k = S v_k / |S v_k|
        float3 sv = (float3)(S[0] * v[k][0] + S[1] * v[k][1] + S[2] * v[k][2], S[3] * v[k][0] + S[4] * v[k][1] + S[5] * v[k][2],
                             S[6] * v[k][0] + S[7] * v[k][1] + S[8] * v[k][2]);
        if (k == 1) {  // keep u_1 orthogonal to u_0
            const float3 u0 = (float3)(u[0][0], u[0][1], u[0][2]);
            sv -= dot(sv, u0) * u0;
        }
        const float len = length(sv);
        if (len < 1e-20f) {  // degenerate: any unit vector orthogonal to the previous ones
            sv = k == 0 ? (float3)(1.f, 0.f, 0.f) : cross((float3)(u[0][0], u[0][1], u[0][2]), (float3)(0.f, 0.f, 1.f));
            if (length(sv) < 1e-6f) sv = (float3)(0.f, 1.f, 0.f);
        }
        sv = normalize(sv);
        u[k][0] = sv.x;
        u[k][1] = sv.y;
        u[k][2] = sv.z;
    }
    const float3 u2 = cross((float3)(u[0][0], u[0][1], u[0][2]), (float3)(u[1][0], u[1][1], u[1][2]));
    // With u_2 = u_0 x u_1, U is a rotation; R = U V^T is one iff det V = +1, else flip the last column.
    const float3 v0 = (float3)(v[0][0], v[0][1], v[0][2]), v1 = (float3)(v[1][0], v[1][1], v[1][2]);
    const float detv = dot(cross(v0, v1), (float3)(v[2][0], v[2][1], v[2][2]));
    const float s2 = detv < 0.f ? -1.f : 1.f;
    u[2][0] = u2.x * s2;
    u[2][1] = u2.y * s2;
    u[2][2] = u2.z * s2;
    for (int r = 0; r < 3; ++r)
        for (int c = 0; c < 3; ++c) {
            R[r * 3 + c] = u[0][r] * v[0][c] + u[1][r] * v[1][c] + u[2][r] * v[2][c];
            (void)U;
        }
}

// One work-item per node: energy and the gradient records [M, K+1, 6] (d/dp(t1), d/dp(t2) per slot).
__kernel void arap_energy(const uint m, const float weight,
                          __global const uint* nodes,       // [M]
                          __global const int* nbr,          // [M,K]
                          __global const float* means,      // [N,3]
                          __global const float* pos_coefs,  // [N,NB,3]
                          __global const float* basis1,     // [NB]
                          __global const float* basis2,     // [NB]
                          __global float* rec,              // [M,K+1,6]
                          __global float* energy) {         // [M]
    const uint a = get_global_id(0);
    if (a >= m) return;
    const uint i = nodes[a];
    const float3 p1 = position_at(i, means, pos_coefs, basis1), p2 = position_at(i, means, pos_coefs, basis2);
    float3 e1[ARAP_K], e2[ARAP_K];
    float S[9] = {0.f, 0.f, 0.f, 0.f, 0.f, 0.f, 0.f, 0.f, 0.f};
    for (int k = 0; k < ARAP_K; ++k) {
        const int j = nbr[a * ARAP_K + k];
        e1[k] = e2[k] = (float3)(0.f, 0.f, 0.f);
        if (j < 0) continue;
        e1[k] = position_at((uint)j, means, pos_coefs, basis1) - p1;
        e2[k] = position_at((uint)j, means, pos_coefs, basis2) - p2;
        const float a1[3] = {e1[k].x, e1[k].y, e1[k].z}, a2[3] = {e2[k].x, e2[k].y, e2[k].z};
        for (int r = 0; r < 3; ++r)
            for (int c = 0; c < 3; ++c) S[r * 3 + c] += a2[r] * a1[c];  // sum e2 e1^T
    }
    float R[9];
    best_rotation(S, R);
    const float scale = weight / (float)(m * ARAP_K);
    float E = 0.f;
    float3 g1i = (float3)(0.f, 0.f, 0.f), g2i = (float3)(0.f, 0.f, 0.f);
    __global float* out = rec + (size_t)a * (ARAP_K + 1) * 6;
    for (int k = 0; k < ARAP_K; ++k) {
        float3 g1 = (float3)(0.f, 0.f, 0.f), g2 = (float3)(0.f, 0.f, 0.f);
        if (nbr[a * ARAP_K + k] >= 0) {
            const float3 Re1 = (float3)(R[0] * e1[k].x + R[1] * e1[k].y + R[2] * e1[k].z,
                                        R[3] * e1[k].x + R[4] * e1[k].y + R[5] * e1[k].z,
                                        R[6] * e1[k].x + R[7] * e1[k].y + R[8] * e1[k].z);
            const float3 d = e2[k] - Re1;
            E += dot(d, d);
            g2 = 2.f * scale * d;
            g1 = -(float3)(R[0] * g2.x + R[3] * g2.y + R[6] * g2.z, R[1] * g2.x + R[4] * g2.y + R[7] * g2.z,
                           R[2] * g2.x + R[5] * g2.y + R[8] * g2.z);
        }
        g1i -= g1;
        g2i -= g2;
        vstore3(g1, 0, out + (k + 1) * 6);
        vstore3(g2, 0, out + (k + 1) * 6 + 3);
    }
    vstore3(g1i, 0, out);
    vstore3(g2i, 0, out + 3);
    energy[a] = E * scale;
}

// The Gaussian each gradient record (node a, slot s: 0 the node, 1..K its neighbours) belongs to, as a sort
// key (~0 for an empty slot), with the record's index: sorted once per neighbour rebuild, so that the scatter
// can sum each Gaussian's records in record order.
__kernel void arap_target_keys(const uint m,
                               __global const uint* nodes,  // [M]
                               __global const int* nbr,     // [M,K]
                               __global uint* keys,         // [M*(K+1)]
                               __global uint* records) {    // [M*(K+1)] identity
    const uint r = get_global_id(0);
    if (r >= m * (ARAP_K + 1)) return;
    const uint a = r / (ARAP_K + 1), s = r % (ARAP_K + 1);
    const int g = s == 0 ? (int)nodes[a] : nbr[a * ARAP_K + s - 1];
    keys[r] = g >= 0 ? (uint)g : 0xffffffffu;
    records[r] = r;
}

// One work-item per position of the records sorted by Gaussian: the first of each Gaussian's run sums the
// run's gradients (in record order) and adds them once to the gradients on the positions at t1 and t2 (the
// trainer's Adam carries them to means and pos_coefs, kernels/optim/adam_traj.cl).
__kernel void arap_scatter(const uint nrec,
                           __global const uint* keys,     // [M*(K+1)] sorted Gaussians (~0 last)
                           __global const uint* records,  // [M*(K+1)] record of each position
                           __global const float* rec,     // [M,K+1,6] dE/dp at t1, t2
                           __global float* v_mu1,         // [N,3] added to
                           __global float* v_mu2) {       // [N,3] added to
    const uint i = get_global_id(0);
    if (i >= nrec) return;
    const uint g = keys[i];
    if (g == 0xffffffffu || (i > 0 && keys[i - 1] == g)) return;
    float3 g1 = (float3)(0.f), g2 = (float3)(0.f);
    for (uint j = i; j < nrec && keys[j] == g; ++j) {
        const __global float* r = rec + (size_t)records[j] * 6;
        g1 += vload3(0, r);
        g2 += vload3(0, r + 3);
    }
    vstore3(vload3(g, v_mu1) + g1, g, v_mu1);
    vstore3(vload3(g, v_mu2) + g2, g, v_mu2);
}
