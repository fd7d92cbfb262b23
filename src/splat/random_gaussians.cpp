// Owns: the benchmark scene generator (random_gaussians.hpp).
#include "splat/random_gaussians.hpp"

#include <algorithm>
#include <cmath>
#include <random>

#include "host/memory_check.hpp"

namespace vgr {

HostGaussians random_gaussians(const SplatConfig& cfg, size_t n, uint32_t seed) {
    // The host arrays first: a request larger than the host is refused before any is filled.
    check_host_memory(4.0 * (double)n * (14 + 3 * std::max(cfg.nb(), 0) + 4 * std::max(cfg.nb_rot(), 0) + std::max(cfg.C, 0)),
                      std::to_string(n) + " random Gaussians");
    std::mt19937 rng(seed);
    auto u = [&](double lo, double hi) { return (float)(lo + (hi - lo) * (rng() / 4294967296.0)); };
    const int nb = cfg.nb();
    HostGaussians h;
    h.n = n;
    h.means.resize(3 * n);
    h.quats.resize(4 * n);
    h.log_scales.resize(3 * n);
    h.opacity_logits.resize(n);
    h.colors.resize(3 * n);
    h.pos_coefs.assign(n * nb * 3, 0.f);
    h.rot_coefs.assign(n * (size_t)cfg.nb_rot() * 4, 0.f);
    h.extras.resize(n * cfg.C);
    const double mean_std_px = std::sqrt((double)cfg.width * cfg.height / (double)std::max<size_t>(n, 1));
    for (size_t i = 0; i < n; ++i) {
        h.means[3 * i + 0] = u(-1, 1);
        h.means[3 * i + 1] = u(-1, 1);
        h.means[3 * i + 2] = u(0.5, 2.0);
        float q[4] = {u(-1, 1), u(-1, 1), u(-1, 1), u(-1, 1)};
        for (int k = 0; k < 4; ++k) h.quats[4 * i + k] = q[k];
        for (int k = 0; k < 3; ++k) {
            const double px = mean_std_px * std::exp(u(std::log(0.4), std::log(1.6)));
            const double ndc = px / (0.5 * (k == 1 ? cfg.height : cfg.width));  // NDC units per pixel
            h.log_scales[3 * i + k] = (float)std::log(ndc);
        }
        const float o = u(0.1, 0.999);
        h.opacity_logits[i] = std::log(o / (1.f - o));
        for (int k = 0; k < 3; ++k) h.colors[3 * i + k] = u(0, 1);
        for (int j = 0; j < nb; ++j)
            for (int k = 0; k < 3; ++k) h.pos_coefs[(i * nb + j) * 3 + k] = u(-0.01, 0.01);
        for (int j = 0; j < cfg.nb_rot(); ++j)
            for (int k = 0; k < 4; ++k) h.rot_coefs[(i * cfg.nb_rot() + j) * 4 + k] = u(-0.02, 0.02);
        for (int c = 0; c < cfg.C; ++c) h.extras[i * cfg.C + c] = u(0, 1);
    }
    return h;
}

GaussianBuffers upload(Runtime& rt, const SplatConfig& cfg, const HostGaussians& h, const std::string& tag) {
    auto g = GaussianBuffers::allocate(rt, cfg, h.n, tag);
    rt.write(g.means, h.means);
    rt.write(g.quats, h.quats);
    rt.write(g.log_scales, h.log_scales);
    rt.write(g.opacity_logits, h.opacity_logits);
    rt.write(g.colors, h.colors);
    rt.write(g.pos_coefs, h.pos_coefs);
    rt.write(g.rot_coefs, h.rot_coefs);
    rt.write(g.extras, h.extras);
    return g;
}

}  // namespace vgr
