// Owns: the constants of the trainer's losses (docs/losses.md), shared by kernels/loss/*.cl and the host
// code in src/train/. The CPU reference (src/reference/loss_reference.cpp) writes the spec out on its own.
#ifndef VGR_LOSS_CONSTANTS_H
#define VGR_LOSS_CONSTANTS_H

#define VGR_RENDER_L1_WEIGHT 0.8f    // L = 0.8 mean|x - y| + 0.2 (1 - mean SSIM)
#define VGR_RENDER_SSIM_WEIGHT 0.2f
#define VGR_SSIM_RADIUS 5            // 11x11 Gaussian window, sigma 1.5, zero-padded 'same' convolution
#define VGR_SSIM_C1 1.0e-4f          // (0.01 * data range 1)^2
#define VGR_SSIM_C2 9.0e-4f          // (0.03 * data range 1)^2
#define VGR_DEPTH_SCALE_EPS 1.0e-6f  // the depth normalisation divides by max(mean|X - median X|, this)

#endif
