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

// mu(tau) = mean + sum_j basis_j pos_coefs_j: means [N,3], pos_coefs [N,NB,3], basis [NB] at tau.
inline float3 position_at(const uint i, __global const float* means, __global const float* pos_coefs,
                          __global const float* basis) {
    float3 mu = vload3(i, means);
    for (int j = 0; j < TRAJ_NB; ++j) mu += basis[j] * vload3(i * TRAJ_NB + j, pos_coefs);
    return mu;
}

#endif
