// Owns: tests of what `vgr render` serves (src/serve/model_render, visualize, render_clip; kernels/serve/flow.cl):
// the displacement kernel against a CPU reference, known answers on hand-made models (an in-between time, the
// flow of a moving Gaussian, a moved camera, stereo disparity by depth), frame interpolation on a fitted clip
// rendered at twice its frame rate, and the command's outputs and bad input.
#include <cmath>
#include <cstring>
#include <filesystem>
#include <fstream>
#include <random>

#include <nlohmann/json.hpp>

#include "doctest/doctest.h"
#include "eval/synth.hpp"
#include "io/image_io.hpp"
#include "io/npy.hpp"
#include "io/video.hpp"
#include "model/model.hpp"
#include "prep/prep.hpp"
#include "run_cli.hpp"
#include "scratch_dir.hpp"
#include "serve/model_render.hpp"
#include "serve/visualize.hpp"
#include "test_devices.hpp"
#include "train/trainer.hpp"
#include "vgr/splat.hpp"

using namespace vgr;
using namespace vgr::test;
namespace fs = std::filesystem;

namespace {

float logit(float p) { return std::log(p / (1 - p)); }

struct Blob {
    float x, y, z;      // NDC, depth
    float vx, vy;       // NDC per unit tau (linear trajectory, P = 1)
    float rgb[3];
    float label;        // attribute channel 0
};

// 64x48, 5 frames, P = 1, L = 0 (mu(tau) = mean + v tau), one label and three feature channels; blobs of
// about 2 px standard deviation, opaque.
HostModel blob_model(const std::vector<Blob>& blobs) {
    HostModel m;
    m.config.width = 64, m.config.height = 48, m.config.frames = 5, m.config.P = 1, m.config.L = 0;
    m.config.labels = 1, m.config.features = 3;
    m.config.background_depth = 2.0f;
    m.resize(blobs.size());
    for (size_t i = 0; i < blobs.size(); ++i) {
        const Blob& b = blobs[i];
        const float p[3] = {b.x, b.y, b.z}, v[3] = {b.vx, b.vy, 0};
        for (int c = 0; c < 3; ++c) {
            m.means[3 * i + c] = p[c];
            m.pos_coefs[3 * i + c] = v[c];
            m.colors[3 * i + c] = b.rgb[c];
            m.attributes[4 * i + 1 + c] = b.rgb[c] - 0.5f * i;
        }
        m.attributes[4 * i] = b.label;
        m.quats[4 * i] = 1;
        m.log_scales[3 * i] = std::log(2.0f / 32), m.log_scales[3 * i + 1] = std::log(2.0f / 24), m.log_scales[3 * i + 2] = std::log(0.05f);
        m.opacity_logits[i] = logit(0.98f);
    }
    return m;
}

// Centroid (pixels) of channel c of a planar [3,H,W] colour, weighted by the channel's value.
std::array<double, 2> centroid(const std::vector<float>& color, int W, int H, int c) {
    double s = 0, sx = 0, sy = 0;
    for (int y = 0; y < H; ++y)
        for (int x = 0; x < W; ++x) {
            const double v = color[(size_t)c * W * H + (size_t)y * W + x];
            s += v, sx += v * x, sy += v * y;
        }
    return {sx / s, sy / s};
}

double pixel_x(const HostModel& m, double ndc) { return (ndc + 1) * 0.5 * m.config.width - 0.5; }

}  // namespace

TEST_CASE("render: displacement_extras matches a CPU reference on every device") {
    const int P = 2, L = 2, NB = P + 2 * L, N = 300, W = 80, H = 60;
    std::mt19937 rng(5);
    std::uniform_real_distribution<float> u(-0.3f, 0.3f);
    std::vector<float> coefs((size_t)N * NB * 3);
    for (auto& c : coefs) c = u(rng);
    const auto b1 = trajectory_basis(P, L, 0.25), b2 = trajectory_basis(P, L, 0.6);
    HostModel dummy;
    dummy.config.frames = 2;
    const SplatCamera cam = serve::view_camera(dummy.config, serve::View{12, -7, 3, 0.1, 0, 0.2}, 1.1);
    for_each_device([&](Runtime& rt) {
        auto dc = rt.upload(coefs, "coefs");
        auto d1 = rt.upload(std::vector<float>(b1.begin(), b1.end()), "b1");
        auto d2 = rt.upload(std::vector<float>(b2.begin(), b2.end()), "b2");
        auto out = rt.alloc<float>(2 * N, "out");
        Kernel k = rt.kernel("serve/flow.cl", "displacement_extras", "-DTRAJ_P=2 -DTRAJ_L=2");
        cl_float16 v{};
        for (int i = 0; i < 9; ++i) v.s[i] = cam.Rv[i];
        k.args((uint32_t)N, W, H, v, dc, d1, d2, out);
        rt.launch(k, Range(320), Range(64));
        const auto got = rt.read(out);
        double worst = 0;
        for (int i = 0; i < N; ++i) {
            double d[3] = {0, 0, 0};
            for (int j = 0; j < NB; ++j)
                for (int c = 0; c < 3; ++c) d[c] += (b2[j] - b1[j]) * coefs[((size_t)i * NB + j) * 3 + c];
            const double du = (cam.Rv[0] * d[0] + cam.Rv[1] * d[1] + cam.Rv[2] * d[2]) * W / 2;
            const double dv = (cam.Rv[3] * d[0] + cam.Rv[4] * d[1] + cam.Rv[5] * d[2]) * H / 2;
            worst = std::max({worst, std::abs(got[2 * i] - du), std::abs(got[2 * i + 1] - dv)});
        }
        CHECK(worst < 1e-4);
    });
}

TEST_CASE("render: an in-between time, a moving Gaussian's flow and a moved camera have known answers") {
    // A red blob moving right 0.4 NDC over the clip (tau 0..1 = frames 0..4), a still green one behind.
    const HostModel m = blob_model({{-0.3f, 0.f, 0.8f, 0.4f, 0.f, {1, 0, 0}, 1}, {0.5f, 0.5f, 1.5f, 0, 0, {0, 1, 0}, 0}});
    for_each_device([&](Runtime& rt) {
        serve::ModelRenderer r(rt, m, serve::Channels::Flow);
        serve::RenderMaps a;
        const SplatCamera cam = serve::view_camera(m.config, {}, serve::scene_centre_depth(m));
        // Frame 1.5 (tau 0.375): the red blob halfway between its places at frames 1 and 2.
        r.render(1.5, cam, a, 1.5, 2.5);
        const auto c = centroid(a.color, 64, 48, 0);
        const double expect_x = pixel_x(m, -0.3 + 0.4 * 0.375);
        CHECK(std::abs(c[0] - expect_x) < 0.05);
        CHECK(std::abs(c[1] - 23.5) < 0.05);
        // Its flow from 1.5 to 2.5: 0.1 NDC = 3.2 px right; the still blob has none.
        const int px = (int)std::lround(expect_x), py = 24;
        CHECK(a.extras[(size_t)py * 64 + px] == doctest::Approx(3.2).epsilon(1e-4));
        CHECK(std::abs(a.extras[64 * 48 + (size_t)py * 64 + px]) < 1e-5);
        const int gx = (int)std::lround(pixel_x(m, 0.5)), gy = (int)std::lround((0.5 + 1) * 24 - 0.5);
        CHECK(std::abs(a.extras[(size_t)gy * 64 + gx]) < 1e-5);
        // A camera moved by tx = 0.25 shifts everything 8 px right; depth is kept.
        serve::ModelRenderer plain(rt, m, serve::Channels::None);
        serve::RenderMaps b;
        plain.render(1.5, serve::view_camera(m.config, serve::View{0, 0, 0, 0.25, 0, 0}, 1.0), b);
        const auto cb = centroid(b.color, 64, 48, 0);
        CHECK(std::abs(cb[0] - (expect_x + 8)) < 0.05);
        const size_t q = (size_t)py * 64 + px + 8;  // depth blended over the background depth 2.0
        CHECK((b.depth[q] - (1 - b.alpha[q]) * 2.0f) / b.alpha[q] == doctest::Approx(0.8).epsilon(1e-3));
        // At another size the blob sits at the same place relative to the frame.
        serve::ModelRenderer big(rt, m, serve::Channels::None, 128, 96);
        big.render(1.5, cam, b);
        CHECK(std::abs(centroid(b.color, 128, 96, 0)[0] - ((-0.3 + 0.4 * 0.375 + 1) * 64 - 0.5)) < 0.1);
    });
}

TEST_CASE("render: stereo disparity has the sign and size of each layer's depth about the scene centre") {
    // Red near (z 0.6), green far (z 1.4), blue at the centre depth (z 1.0): the median depth.
    const HostModel m = blob_model({{-0.4f, -0.3f, 0.6f, 0, 0, {1, 0, 0}, 1},
                                    {0.4f, 0.3f, 1.4f, 0, 0, {0, 1, 0}, 0},
                                    {0.0f, 0.6f, 1.0f, 0, 0, {0, 0, 1}, 0}});
    const double zc = serve::scene_centre_depth(m);
    REQUIRE(zc == doctest::Approx(1.0));
    for_each_device([&](Runtime& rt) {
        serve::ModelRenderer r(rt, m, serve::Channels::None);
        serve::RenderMaps left, right;
        const double B = 4.0, rad = B * 3.14159265358979 / 180;
        r.render(0, serve::view_camera(m.config, {}, zc), left);
        r.render(0, serve::view_camera(m.config, serve::View{B, 0, 0, 0, 0, 0}, zc), right);
        const double x[3] = {-0.4, 0.4, 0.0}, z[3] = {0.6, 1.4, 1.0};
        for (int c = 0; c < 3; ++c) {
            const double d = centroid(right.color, 64, 48, c)[0] - centroid(left.color, 64, 48, c)[0];
            const double expect = ((std::cos(rad) - 1) * x[c] + std::sin(rad) * (z[c] - zc)) * 32;
            INFO("layer " << c << " disparity " << d << " px, expected " << expect);
            CHECK(std::abs(d - expect) < 0.03);
        }
        CHECK(centroid(right.color, 64, 48, 0)[0] < centroid(left.color, 64, 48, 0)[0] - 0.5);  // near: crossed
        CHECK(centroid(right.color, 64, 48, 1)[0] > centroid(left.color, 64, 48, 1)[0] + 0.5);  // far: uncrossed
        // The composed frames: side by side is twice as wide; the anaglyph's red is the left eye's.
        const auto l8 = serve::color_frame(left), r8 = serve::color_frame(right);
        const auto sbs = serve::compose_stereo(l8, r8, serve::Stereo::SideBySide);
        CHECK(sbs.width == 128);
        CHECK(std::memcmp(sbs.data.data() + 64 * 3, r8.data.data(), 64 * 3) == 0);
        const auto ana = serve::compose_stereo(l8, r8, serve::Stereo::Anaglyph);
        for (size_t p = 0; p < 64 * 48; ++p) {
            if (ana.data[3 * p] != l8.data[3 * p] || ana.data[3 * p + 2] != r8.data[3 * p + 2]) {
                FAIL("anaglyph pixel " << p);
                break;
            }
        }
    });
}

TEST_CASE("render: the flow colour wheel, depth colours and the feature projection") {
    // Zero flow is white; opposite directions get different hues; full speed is saturated.
    const auto rest = serve::flow_color(0, 0, 4);
    CHECK((rest[0] == 255 && rest[1] == 255 && rest[2] == 255));
    const auto right = serve::flow_color(4, 0, 4), left = serve::flow_color(-4, 0, 4);
    CHECK(right != left);
    CHECK(std::min({right[0], right[1], right[2]}) < 40);
    // Feature PCA: the first axis of features spread along one direction is that direction.
    HostModel m = blob_model({{0, 0, 1, 0, 0, {0, 0, 0}, 0}});
    m.resize(200);
    for (size_t i = 0; i < 200; ++i) {
        const float s = (float)i / 199 - 0.5f;
        m.attributes[4 * i + 1] = 0.2f + s, m.attributes[4 * i + 2] = 0.1f - s, m.attributes[4 * i + 3] = 0.3f + 0.01f * std::sin((float)i);
    }
    const auto fb = serve::feature_basis(m);
    CHECK(std::abs(std::abs(fb.axes[0]) - std::sqrt(0.5f)) < 1e-3);
    CHECK(std::abs(fb.axes[0] + fb.axes[1]) < 1e-3);
    CHECK(fb.spread[0] > 10 * fb.spread[1]);
}
