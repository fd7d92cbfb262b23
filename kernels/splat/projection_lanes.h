// Owns: the projection's per-Gaussian covariance math on float8 lanes (lane = Gaussian), shared by
// project_forward_lanes (project_lanes.cl) and project_backward_lanes (project_bwd_lanes.cl): the lanes form
// of ewa_covariance (splat/projection.h), the same formulas in the same order, rows 0 and 1 of Rv R and
// Rv R S only (the depth row does not reach the 2D covariance).
#ifndef VGR_PROJECTION_LANES_H
#define VGR_PROJECTION_LANES_H

#include "common/quat.h"
#include "common/splat_constants.h"
#include "splat/projection.h"

typedef struct {
    float8 w, x, y, z;  // normalised quaternion
    float8 qn;          // 1 / |q|
    float8 s[3];        // exp(log_scales)
    float8 Wm[6];       // rows 0 and 1 of Rv R
    float8 U[6];        // rows 0 and 1 of Rv R S
    float8 c00, c01, c11, det;  // 2D covariance
} EwaLanes;

// q = (qw, qx, qy, qz) unnormalised, log scales (lsx, lsy, lsz); V the view as 16 floats (Rv row-major).
__attribute__((always_inline)) inline void ewa_covariance_lanes(float8 qw, float8 qx, float8 qy, float8 qz, float8 lsx,
                                                                float8 lsy, float8 lsz, const float* V, int width,
                                                                int height, EwaLanes* e) {
    e->qn = rsqrt(fmax(qw * qw + qx * qx + qy * qy + qz * qz, (float8)(1e-30f)));
    e->w = qw * e->qn;
    e->x = qx * e->qn;
    e->y = qy * e->qn;
    e->z = qz * e->qn;
    float8 R[9];
    VGR_QUAT_TO_ROT(e->w, e->x, e->y, e->z, R);
    e->s[0] = exp(lsx);
    e->s[1] = exp(lsy);
    e->s[2] = exp(lsz);
    for (int a = 0; a < 2; ++a)
        for (int c = 0; c < 3; ++c) {
            e->Wm[a * 3 + c] = V[a * 3 + 0] * R[0 * 3 + c] + V[a * 3 + 1] * R[1 * 3 + c] + V[a * 3 + 2] * R[2 * 3 + c];
            e->U[a * 3 + c] = e->Wm[a * 3 + c] * e->s[c];
        }
    VGR_EWA_SCREEN_COV(float8, e, width, height);
}

#endif
