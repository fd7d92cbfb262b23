// Owns: every constant of the splatting math (docs/conventions.md), in one place. Included by the OpenCL
// kernels and by the C++ host and reference alike, so the two can never disagree.
#ifndef VGR_SPLAT_CONSTANTS_H
#define VGR_SPLAT_CONSTANTS_H

#define VGR_TILE_SIZE 16            // tiles are VGR_TILE_SIZE x VGR_TILE_SIZE pixels
#define VGR_TILE_PIXELS 256         // VGR_TILE_SIZE^2: one work-item per pixel in the rasterizers
#define VGR_MAX_ALPHA 0.99f         // alpha = min(VGR_MAX_ALPHA, opacity * G)
#define VGR_MIN_ALPHA (1.0f / 255.0f)  // contributions below are skipped
#define VGR_SIGMA_CUT 5.55f         // exp(-5.55) < 0.99 VGR_MIN_ALPHA: past it no opacity <= 1 reaches 1/255
#define VGR_MIN_TRANSMITTANCE 1e-4f // compositing stops before T would fall below this
#define VGR_NEAR 0.01f              // culled when depth <= VGR_NEAR
#define VGR_CULL_EXTENT 1.3f        // culled when |x| or |y| (NDC) exceeds this
#define VGR_LOWPASS 0.3f            // added to the 2D covariance's diagonal (pixels^2)
#define VGR_RADIUS_SIGMAS 3.0f      // radius = ceil(VGR_RADIUS_SIGMAS * sqrt(lambda_max))
#define VGR_LAMBDA_FLOOR 0.1f       // lambda_max = mid + sqrt(max(VGR_LAMBDA_FLOOR, mid^2 - det))

// Per-intersection gradient record written by the backward rasterizer, then summed per Gaussian:
// [v_u, v_v, v_conic_a, v_conic_b, v_conic_c, v_opacity, v_r, v_g, v_b, v_depth, v_extras...]
#define VGR_REC_UV 0
#define VGR_REC_CONIC 2
#define VGR_REC_OPACITY 5
#define VGR_REC_COLOR 6
#define VGR_REC_DEPTH 9
#define VGR_REC_EXTRAS 10

// Run-time sizes, given by the host with -D; defaults let each kernel file compile on its own.
#ifdef __OPENCL_VERSION__
#ifndef CHANNELS
#define CHANNELS 0
#endif
#ifndef BWD_BATCH
#define BWD_BATCH 8
#endif
#endif

#endif
