// Owns: the trajectory-basis size shared by the splat kernels, and a Gaussian's position at one time. The
// basis values at the frame's tau are computed once on the host (trajectory_basis() in vgr/splat.hpp) and
// passed as basis [NB].
#ifndef VGR_CAMERA_H
#define VGR_CAMERA_H

#include "common/splat_constants.h"

// Defaults so every file compiles on its own; the host always passes its values.
#ifndef TRAJ_P
#define TRAJ_P 8
#endif
#ifndef TRAJ_L
#define TRAJ_L 8
#endif

#define TRAJ_NB (TRAJ_P + 2 * TRAJ_L)
// The rotation's basis values: a prefix of the position's (its Fourier terms may be fewer, SplatConfig::Lr),
// rot_coefs [N, TRAJ_NB_ROT, 4].
#ifndef TRAJ_NB_ROT
#define TRAJ_NB_ROT TRAJ_NB
#endif

// sum_j basis_j row_j over one Gaussian's row [NB,3] of coefficients, eight basis values a pass in
// float8 lanes (three loads of 24 consecutive floats against the basis values spread to match), then the
// tail one by one. Written out in vectors because the CPU compilers do not vectorise a float sum by
// themselves (that needs reassociation): PoCL ran the plain loop as scalar loads, 40% of project_forward.
// The lanes hold the components x y z x y z x y | z x y z x y z x | y z x y z x y z.
inline float3 traj_sum3(__global const float* row, __global const float* basis) {
    float8 a0 = (float8)(0.f), a1 = (float8)(0.f), a2 = (float8)(0.f);
    int j = 0;
    for (; j + 8 <= TRAJ_NB; j += 8) {
        const float8 b = vload8(0, basis + j);
        a0 += b.s00011122 * vload8(0, row + 3 * j);
        a1 += b.s23334445 * vload8(0, row + 3 * j + 8);
        a2 += b.s55666777 * vload8(0, row + 3 * j + 16);
    }
    float3 s = (float3)(a0.s0 + a0.s3 + a0.s6 + a1.s1 + a1.s4 + a1.s7 + a2.s2 + a2.s5,
                        a0.s1 + a0.s4 + a0.s7 + a1.s2 + a1.s5 + a2.s0 + a2.s3 + a2.s6,
                        a0.s2 + a0.s5 + a1.s0 + a1.s3 + a1.s6 + a2.s1 + a2.s4 + a2.s7);
    for (; j < TRAJ_NB; ++j) s += basis[j] * vload3(j, row);
    return s;
}

// mu(tau) = mean + sum_j basis_j pos_coefs_j: means [N,3], pos_coefs [N,NB,3], basis [NB] at tau.
inline float3 position_at(const uint i, __global const float* means, __global const float* pos_coefs,
                          __global const float* basis) {
    return vload3(i, means) + traj_sum3(pos_coefs + (size_t)i * (TRAJ_NB * 3), basis);
}

#endif
