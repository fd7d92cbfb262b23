// Owns: the constants the tracking read-out's kernels (track/track.cl) and its host (src/eval/track_model.cpp)
// share.
#ifndef VGR_TRACK_CONSTANTS_H
#define VGR_TRACK_CONSTANTS_H
#define VGR_TRACK_MAX_K 64  // Gaussians per query pixel the robust blend reads (its private arrays)
#endif
