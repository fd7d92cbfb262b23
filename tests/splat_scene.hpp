// Owns: test helpers that move a reference scene (src/reference) onto a device for the engine, make
// random upstream gradients, and compare device arrays with reference arrays.
#pragma once

#include <cmath>
#include <random>
#include <string>
#include <vector>

#include "doctest/doctest.h"
#include "reference/random_scene.hpp"
#include "reference/splat_reference.hpp"
#include "vgr/splat.hpp"

namespace vgr::test {

inline std::vector<float> to_f(const std::vector<double>& v) { return std::vector<float>(v.begin(), v.end()); }
inline std::vector<double> to_d(const std::vector<float>& v) { return std::vector<double>(v.begin(), v.end()); }

inline GaussianBuffers upload_scene(Runtime& rt, const ref::Gaussians& g, const SplatConfig& cfg) {
    GaussianBuffers b = GaussianBuffers::allocate(rt, cfg, (size_t)g.n, "scene");
    rt.write(b.means, to_f(g.means));
    rt.write(b.quats, to_f(g.quats));
    rt.write(b.log_scales, to_f(g.log_scales));
    rt.write(b.opacity_logits, to_f(g.opacity_logits));
    rt.write(b.colors, to_f(g.colors));
    rt.write(b.pos_coefs, to_f(g.pos_coefs));
    rt.write(b.rot_coefs, to_f(g.rot_coefs));
    rt.write(b.extras, to_f(g.extras));
    return b;
}

inline SplatCamera to_device_camera(const ref::Camera& c) {
    SplatCamera d;
    for (int i = 0; i < 9; ++i) d.Rv[i] = (float)c.Rv[i];
    for (int i = 0; i < 3; ++i) d.tv[i] = (float)c.tv[i];
    for (int i = 0; i < 3; ++i) d.bg[i] = (float)c.bg[i];
    d.bg_depth = (float)c.bg_depth;
    return d;
}

// Random upstream gradients on every map, values exactly representable as float.
inline ref::Upstream random_upstream(int W, int H, int C, uint32_t seed) {
    std::mt19937 rng(seed);
    auto u = [&] { return (double)(float)((rng() / 4294967296.0) * 2.0 - 1.0); };
    ref::Upstream up;
    up.width = W;
    up.height = H;
    up.C = C;
    const size_t hw = (size_t)W * H;
    up.color.resize(3 * hw);
    up.depth.resize(hw);
    up.alpha.resize(hw);
    up.extras.resize((size_t)C * hw);
    for (auto* v : {&up.color, &up.depth, &up.alpha, &up.extras})
        for (auto& x : *v) x = u();
    return up;
}

struct Diff {
    double max_abs = 0, rel_l2 = 0, ref_norm = 0;
    size_t worst = 0;
};

inline Diff compare(const std::vector<double>& ref, const std::vector<float>& dev) {
    Diff d;
    REQUIRE(ref.size() == dev.size());
    double num = 0, den = 0;
    for (size_t i = 0; i < ref.size(); ++i) {
        const double e = std::abs(ref[i] - (double)dev[i]);
        if (!(e <= d.max_abs)) {  // also catches NaN
            d.max_abs = std::isnan(e) ? INFINITY : e;
            d.worst = i;
        }
        num += e * e;
        den += ref[i] * ref[i];
    }
    d.ref_norm = std::sqrt(den);
    d.rel_l2 = den > 0 ? std::sqrt(num / den) : std::sqrt(num);
    return d;
}

}  // namespace vgr::test
