// Owns: the trajectory smoothness term (docs/training.md "Smooth trajectories"): each Gaussian's squared
// acceleration integrated over the clip, c^T G c per axis with G [NB,NB] the Gram matrix of the basis'
// second derivatives over tau in [0, 1], and its gradient on the trajectory coefficients. It holds
// trajectories between frames, where no data term looks. Defines: TRAJ_P, TRAJ_L, WG.
#ifndef WG
#define WG 64
#endif

#include "common/camera.h"
#include "loss/group_sum.h"

// One work-item per Gaussian (global round_up(n, WG), local WG). partials[g] (row 0 of [3,G]) <- the group's
// sum of sum_d c_d^T G c_d; v_smooth <- grad_scale * 2 G c_d for every axis d (the trainer's Adam adds it to
// the coefficients' gradient, kernels/optim/adam_traj.cl).
__kernel void smooth_grad(const uint n, const float grad_scale,
                          __global const float* gram,       // [NB,NB]
                          __global const float* pos_coefs,  // [N,NB,3]
                          __global float* v_smooth,         // [N,NB,3] written
                          __global float* partials) {       // [3,G]
    __local float red[3][WG];
    const uint i = get_global_id(0), lid = get_local_id(0);
    float e = 0.f;
    if (i < n) {
        for (int d = 0; d < 3; ++d) {
            float c[TRAJ_NB];
            for (int j = 0; j < TRAJ_NB; ++j) c[j] = pos_coefs[((size_t)i * TRAJ_NB + j) * 3 + d];
            for (int j = 0; j < TRAJ_NB; ++j) {
                float gc = 0.f;
                for (int k = 0; k < TRAJ_NB; ++k) gc += gram[j * TRAJ_NB + k] * c[k];
                e += c[j] * gc;
                v_smooth[((size_t)i * TRAJ_NB + j) * 3 + d] = 2.f * grad_scale * gc;
            }
        }
    }
    group_sum3(red, lid, e, 0.f, 0.f, get_num_groups(0), get_group_id(0), partials);
}
