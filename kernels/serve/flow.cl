// Owns: the per-Gaussian render channels of `vgr render --what flow`: each Gaussian's projected
// displacement (pixels, in the rendering view) from time t1 to time t2, blended by the rasterizer into a
// flow map. Defines: TRAJ_P, TRAJ_L.
#include "common/camera.h"

// extras[i] = (u(t2) - u(t1), v(t2) - v(t1)) with u = (p.x + 1) W/2 - 0.5, p = Rv mu + tv (docs/conventions.md);
// the translation cancels, so only the view's rotation (view.s0..s8, row-major) is read.
__kernel void displacement_extras(const uint n, const int width, const int height, const float16 view,
                                  __global const float* pos_coefs,  // [N,NB,3]
                                  __global const float* basis1,     // [NB] basis at t1
                                  __global const float* basis2,     // [NB] basis at t2
                                  __global float* extras) {         // [N,2]
    const uint i = get_global_id(0);
    if (i >= n) return;
    float3 d = (float3)(0.f, 0.f, 0.f);
    for (int j = 0; j < TRAJ_NB; ++j) d += (basis2[j] - basis1[j]) * vload3(i * TRAJ_NB + j, pos_coefs);
    extras[2 * i + 0] = (view.s0 * d.x + view.s1 * d.y + view.s2 * d.z) * 0.5f * (float)width;
    extras[2 * i + 1] = (view.s3 * d.x + view.s4 * d.y + view.s5 * d.z) * 0.5f * (float)height;
}
