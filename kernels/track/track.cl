// Owns: the dense-tracking read-out of a fitted model (METHOD.md, "dense tracking"; docs/tracking.md). The
// Gaussians' projected positions at K target times become K x 3 render channels (u, v in pixels, z), so
// one render at a query frame blends, at every pixel, the trajectories of the Gaussians composited there
// with their blending weights (weights sum to the pixel's alpha); track_sample reads those blended sums and
// the alpha at the query points (bilinear), and the host divides by alpha.
// Defines: TRAJ_P, TRAJ_L.
#include "common/camera.h"

// extras[i, 3k + (0, 1, 2)] = (u, v, z) of Gaussian i at target time k.
__kernel void track_positions(const uint n, const int K, const int width, const int height,
                              __global const float* means,      // [N,3]
                              __global const float* pos_coefs,  // [N,NB,3]
                              __global const float* basis,      // [K,NB] basis at each target time
                              __global float* extras) {         // [N,3K]
    const uint i = get_global_id(0);
    if (i >= n) return;
    const float3 mu0 = vload3(i, means);
    for (int k = 0; k < K; ++k) {
        float3 mu = mu0;
        for (int j = 0; j < TRAJ_NB; ++j) mu += basis[k * TRAJ_NB + j] * vload3(i * TRAJ_NB + j, pos_coefs);
        const size_t o = (size_t)i * 3 * K + 3 * k;
        extras[o + 0] = (mu.x + 1.f) * 0.5f * (float)width - 0.5f;
        extras[o + 1] = (mu.y + 1.f) * 0.5f * (float)height - 0.5f;
        extras[o + 2] = mu.z;
    }
}

// Bilinear samples of C planes and one more plane (alpha, or depth) at Q points; positions are clamped to
// the image. out[q, c] for c < C from maps, out[q, C] from last.
__kernel void track_sample(const uint nq, const int C, const int width, const int height,
                           __global const float* points,  // [Q,2] x, y in pixels
                           __global const float* maps,    // [C,H,W]
                           __global const float* last,    // [H,W]
                           __global float* out) {         // [Q,C+1]
    const uint q = get_global_id(0);
    if (q >= nq) return;
    const float x = clamp(points[2 * q], 0.f, (float)(width - 1));
    const float y = clamp(points[2 * q + 1], 0.f, (float)(height - 1));
    const int x0 = min((int)floor(x), width - 1), y0 = min((int)floor(y), height - 1);
    const int x1 = min(x0 + 1, width - 1), y1 = min(y0 + 1, height - 1);
    const float fx = x - (float)x0, fy = y - (float)y0;
    const float w00 = (1.f - fx) * (1.f - fy), w10 = fx * (1.f - fy), w01 = (1.f - fx) * fy, w11 = fx * fy;
    const size_t hw = (size_t)width * height;
    const size_t p00 = (size_t)y0 * width + x0, p10 = (size_t)y0 * width + x1;
    const size_t p01 = (size_t)y1 * width + x0, p11 = (size_t)y1 * width + x1;
    for (int c = 0; c <= C; ++c) {
        __global const float* m = c < C ? maps + (size_t)c * hw : last;
        out[(size_t)q * (C + 1) + c] = w00 * m[p00] + w10 * m[p10] + w01 * m[p01] + w11 * m[p11];
    }
}
