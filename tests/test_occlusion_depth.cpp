// Owns: the tests of the layered depth from the motion prior's occlusions (src/train/occlusion_depth.cpp):
// hand-made tracks of a square passing over a still background, and a `vgr synth` clip prepared from its
// frames alone, scored against its exact depth.
#include <doctest/doctest.h>

#include <algorithm>
#include <cmath>
#include <filesystem>
#include <random>

#include <fstream>
#include <nlohmann/json.hpp>

#include "eval/synth.hpp"
#include "io/npy.hpp"
#include "model/model.hpp"
#include "prep/prep.hpp"
#include "scratch_dir.hpp"
#include "train/occlusion_depth.hpp"
#include "train/scene.hpp"
#include "train/trainer.hpp"

using namespace vgr;

namespace {

// 64x48, 16 frames, a query point every 4 px in every 4th frame. A 20x20 square moves `speed` px a frame to
// the right over a still background; a background point is seen until the square covers it (then lost for
// good in that direction, as prep's chains are), a square point wherever it is inside the image.
Scene square_scene(float speed) {
    Scene s;
    s.width = 64, s.height = 48, s.frames = 16;
    const int gx = 16, gy = 12;
    s.track_points = gx * gy;
    auto in_square = [&](float x, float y, int t) {
        const float x0 = 2.f + speed * t;
        return x >= x0 && x < x0 + 20.f && y >= 14.f && y < 34.f;
    };
    for (int q = 0; q < s.frames; q += 4) {
        std::vector<float> tr((size_t)s.frames * s.track_points * 4, 0.f);
        for (int p = 0; p < s.track_points; ++p) {
            const float x = 2.f + 4.f * (p % gx), y = 2.f + 4.f * (p / gx);
            const bool fg = in_square(x, y, q);
            for (int dir : {1, -1}) {
                bool alive = true;
                for (int t = q; t >= 0 && t < s.frames; t += dir) {
                    const float px = fg ? x + speed * (t - q) : x;
                    if (!fg && in_square(px, y, t)) alive = false;
                    const bool seen = alive && px >= 0.f && px <= s.width - 1.f;
                    float* d = &tr[((size_t)t * s.track_points + p) * 4];
                    d[0] = px, d[1] = y, d[2] = seen ? 1.f : 0.f, d[3] = seen ? 1.f : 0.f;
                }
            }
        }
        s.tracks[q] = std::move(tr);
    }
    return s;
}

}  // namespace

TEST_CASE("occlusion depth: a square passing over a still background goes in front of it") {
    Scene s = square_scene(1.f);
    OcclusionDepthStats st;
    const auto d = occlusion_track_depths(s, &st);
    REQUIRE(d.size() == 4 * (size_t)s.track_points);
    MESSAGE("tracks " << st.tracks << " links " << st.links << " events " << st.events << " pairs " << st.pairs
                      << " ordered " << st.ordered << " kept " << st.kept << " contradicted " << st.contradicted
                      << " depths " << st.nearest << " .. " << st.farthest);
    CHECK(st.events > 0);
    CHECK(st.pairs > 0);
    // The solve agrees with its evidence: most pairs end a layer apart the right way, hardly any the wrong way.
    CHECK(st.kept + st.contradicted <= st.pairs);
    CHECK(st.kept > st.pairs / 2);
    CHECK(st.contradicted * 10 < st.pairs);
    // Every square track nearer than every background track.
    double fg_max = -1e9, bg_min = 1e9;
    size_t k = 0;
    for (const auto& [q, tr] : s.tracks)
        for (int p = 0; p < s.track_points; ++p, ++k) {
            const float x = tr[((size_t)q * s.track_points + p) * 4], x1 = tr[((size_t)std::min(q + 1, s.frames - 1) * s.track_points + p) * 4];
            const bool fg = q + 1 < s.frames ? x1 != x : true;
            if (q + 1 >= s.frames) continue;
            if (fg) fg_max = std::max(fg_max, (double)d[k]);
            else bg_min = std::min(bg_min, (double)d[k]);
        }
    CAPTURE(fg_max);
    CAPTURE(bg_min);
    CHECK(fg_max + 0.5 < bg_min);

    // The maps: nearer inside the square than around it, in [object, background] levels.
    REQUIRE(layered_depth_from_occlusions(s));
    CHECK(s.depth_source == "occlusions");
    REQUIRE(s.depth.size() == (size_t)s.frames);
    for (int t : {0, 8, 15}) {
        const float x0 = 2.f + t;
        const auto& m = s.depth[(size_t)t];
        const float inside = m[24 * s.width + (int)(x0 + 10)], outside = m[24 * s.width + (int)(x0 + 10 + 24) % s.width];
        CAPTURE(t);
        CHECK(inside < outside - 0.2f);
        for (float v : m) REQUIRE((v >= kLayerObject && v <= kLayerBackground));
    }
}

TEST_CASE("occlusion depth: nothing is ordered without occlusions, and masks or a depth prior take precedence") {
    Scene still = square_scene(0.f);  // nothing moves: no track ends inside the image
    OcclusionDepthStats st;
    CHECK_FALSE(layered_depth_from_occlusions(still, &st));
    CHECK(st.events == 0);
    CHECK(still.depth.empty());
    Scene masked = square_scene(1.f);
    masked.objects = 1;
    CHECK_FALSE(layered_depth_from_occlusions(masked));
    Scene prior = square_scene(1.f);
    prior.depth.assign((size_t)prior.frames, std::vector<float>((size_t)prior.width * prior.height, 1.f));
    CHECK_FALSE(layered_depth_from_occlusions(prior));
    CHECK(prior.depth_source == "prior");
}

TEST_CASE("occlusion depth: a synthetic clip prepared from its frames alone orders its layers as its exact depth") {
    // `vgr synth layers` (layers at known depths crossing each other), prepared without its masks and depth:
    // the pixel pairs of a frame whose exact depths differ by at least 20% mostly come out in that order.
    auto d = test::scratch_dir("occlusion-depth-synth");
    eval::SynthOptions so;
    so.name = "layers";
    so.width = 128, so.height = 96, so.frames = 16;
    eval::write_synth(so, (d / "syn").string());
    std::filesystem::create_directories(d / "frames");
    std::filesystem::copy(d / "syn" / "images", d / "frames" / "images");
    prep::PrepOptions po;
    po.input = (d / "frames").string();
    po.output = (d / "scene").string();
    po.quiet = true;
    prep::run_prep(po);
    Scene s = load_scene((d / "scene").string());
    REQUIRE_FALSE(s.has_depth());
    REQUIRE(s.objects == 0);
    OcclusionDepthStats st;
    REQUIRE(layered_depth_from_occlusions(s, &st));
    MESSAGE("tracks " << st.tracks << " links " << st.links << " events " << st.events << " pairs " << st.pairs
                      << " ordered " << st.ordered << " depths " << st.nearest << " .. " << st.farthest);
    std::mt19937 rng(5);
    size_t right = 0, wrong = 0, tied = 0;
    const size_t hw = (size_t)s.width * s.height;
    for (int t = 0; t < s.frames; t += 3) {
        char name[64];
        std::snprintf(name, sizeof(name), "%05d.npy", t);
        const auto exact = io::read_npy((d / "syn" / "marigold" / "depth_npy" / name).string());
        REQUIRE(exact.data.size() == hw);
        std::uniform_int_distribution<size_t> pix(0, hw - 1);
        for (int n = 0; n < 4000; ++n) {
            const size_t a = pix(rng), b = pix(rng);
            const float ea = exact.data[a], eb = exact.data[b];
            if (std::abs(ea - eb) < 0.2f * std::max(ea, eb)) continue;
            const float da = s.depth[(size_t)t][a], db = s.depth[(size_t)t][b];
            if (std::abs(da - db) < 1e-4f) ++tied;
            else if ((da < db) == (ea < eb)) ++right;
            else ++wrong;
        }
    }
    MESSAGE("pairs in the exact order " << right << ", reversed " << wrong << ", tied " << tied);
    CHECK(right > 2 * wrong);
    CHECK(right > tied);

    // vgr fit derives it (summary.json names it) and lifts the initial Gaussians with it; without it every
    // Gaussian starts at one depth.
    for (bool on : {true, false}) {
        FitOptions fo;
        fo.scene_dir = (d / "scene").string();
        fo.output_dir = (d / (on ? "fit-on" : "fit-off")).string();
        fo.quiet = true;
        fo.config.iters = 0;
        fo.config.P = 2, fo.config.L = 2, fo.config.init_gaussians = 2000;
        fo.config.depth_from_occlusions = on;
        fit(fo);
        nlohmann::json sum;
        std::ifstream(d / (on ? "fit-on" : "fit-off") / "summary.json") >> sum;
        CHECK(sum["priors"]["depth_source"] == (on ? "occlusions" : "none"));
        const HostModel m = load_model((d / (on ? "fit-on" : "fit-off") / "model").string());
        float zlo = 1e9f, zhi = -1e9f;
        for (size_t i = 0; i < m.count; ++i) zlo = std::min(zlo, m.means[3 * i + 2]), zhi = std::max(zhi, m.means[3 * i + 2]);
        CAPTURE(on);
        if (on) CHECK(zhi - zlo > 0.5f);
        else CHECK(zhi - zlo < 1e-3f);
    }
}
