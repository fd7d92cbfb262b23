// Owns: the trajectory-basis size shared by the splat kernels. The basis values at the frame's tau are
// computed once on the host (trajectory_basis() in vgr/splat.hpp) and passed as basis [NB].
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

#endif
