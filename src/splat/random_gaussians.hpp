// Owns: realistic random Gaussian scenes for benchmarks and smoke runs (not the hard test scenes, which
// are in src/reference/random_scene.hpp): centres uniform over the image, depths in [0.5, 2], standard
// deviations log-uniform in [0.4, 1.6] x sqrt(W H / N) pixels, opacities in [0.1, 1], small trajectories.
#pragma once

#include <cstdint>
#include <vector>

#include "vgr/splat.hpp"

namespace vgr {

struct HostGaussians {
    size_t n = 0;
    std::vector<float> means, quats, log_scales, opacity_logits, colors, pos_coefs, rot_coefs, extras;
};

HostGaussians random_gaussians(const SplatConfig& cfg, size_t n, uint32_t seed);
GaussianBuffers upload(Runtime& rt, const SplatConfig& cfg, const HostGaussians& h, const std::string& tag);

}  // namespace vgr
