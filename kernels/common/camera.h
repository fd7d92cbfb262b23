// Owns: the camera and scene-shape arguments shared by the splat kernels, as plain scalars (no structs
// cross the host/device boundary): image size, the view transform and the trajectory basis.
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

// Value of basis function j (docs/conventions.md) at normalised time tau. P and L are defines.
inline float traj_basis(int j, float tau) {
    if (j < TRAJ_P) return pown(tau, j + 1);
    const int l = (j - TRAJ_P) / 2 + 1;
    const float ang = (float)l * M_PI_F * tau;
    return ((j - TRAJ_P) % 2 == 0) ? cos(ang) : sin(ang);
}

#define TRAJ_NB (TRAJ_P + 2 * TRAJ_L)

#endif
