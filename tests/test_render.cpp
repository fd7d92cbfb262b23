// Owns: tests of what `vgr render` serves (src/serve/model_render, visualize, render_clip; kernels/serve/flow.cl):
// the displacement kernel against a CPU reference, known answers on hand-made models (an in-between time, the
// flow of a moving Gaussian, a moved camera, stereo disparity by depth), frame interpolation on a fitted clip
// rendered at twice its frame rate, and the command's outputs and bad input.
#include <algorithm>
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
#include "io/paths.hpp"
#include "io/video.hpp"
#include "model/model.hpp"
#include "prep/prep.hpp"
#include "run_cli.hpp"
#include "scratch_dir.hpp"
#include "synth_fit.hpp"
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

TEST_CASE("render: vgr render writes videos and PNG, EXR, npy and flo folders, bad input gets one line and leaves nothing") {
    auto d = scratch_dir("render-cli");
    const HostModel m = blob_model({{-0.3f, 0.f, 0.8f, 0.4f, 0.f, {1, 0, 0}, 1}, {0.5f, 0.5f, 1.5f, 0, 0, {0, 1, 0}, 0}});
    save_model((d / "model").string(), m);
    const std::string model = (d / "model").string();
    auto ok = [&](const std::string& args) {
        int code = 0;
        const std::string out = run_cli("render " + model + " " + args, &code);
        INFO(args << " -> " << out);
        REQUIRE(code == 0);
        return out;
    };
    // A video at twice the frame count (0:4:0.5 = 9 frames).
    const std::string msg = ok("-o " + (d / "rgb.avi").string() + " --times 0:4:0.5");
    CHECK(msg.find("frames/s rendering") != std::string::npos);
    io::VideoInfo vi;
    const auto frames = io::decode_video((d / "rgb.avi").string(), 0, 1000, 1, &vi);
    CHECK(frames.size() == 9);
    CHECK(frames[0].width == 64);
    // Stereo side by side doubles the width.
    ok("-o " + (d / "sbs.avi").string() + " --stereo sbs --times 0:1 -q");
    CHECK(io::decode_video((d / "sbs.avi").string(), 0, 10, 1)[0].width == 128);
    // Labels as PNG overlays and per-object masks; the red blob is object 1.
    ok("-o " + (d / "labels").string() + " --what label --times 2 -q");
    CHECK(fs::exists(d / "labels" / "00000.png"));
    const auto mask = io::read_image((d / "labels" / "label_1" / "00000.png").string(), true);
    const int bx = (int)std::lround(pixel_x(m, -0.3 + 0.4 * 0.5));
    CHECK(mask.at(bx, 24, 0) == 255);
    CHECK(mask.at(bx, 5, 0) == 0);
    // Raw depth as EXR: the blob's depth at its centre (blended over the background depth where alpha < 1).
    ok("-o " + (d / "depth").string() + " --what depth --format exr --times 0:4:2 -q");
    const auto exr = io::read_image((d / "depth" / "00001.exr").string());
    CHECK(exr.channels == 1);
    CHECK(exr.at(bx, 24, 0) == doctest::Approx(0.8).epsilon(0.05));
    std::ifstream tj(d / "depth" / "times.json");
    const auto times = nlohmann::json::parse(tj);
    CHECK(times.at("times").size() == 3);
    CHECK(times.at("times")[1].get<double>() == 2.0);
    // Raw flow as .npy [H,W,2] and .flo: 0.1 NDC = 3.2 px per frame at the blob.
    ok("-o " + (d / "flow").string() + " --what flow --format npy --times 1:3 -q");
    const auto flow = io::read_npy((d / "flow" / "00000.npy").string());
    REQUIRE(flow.shape == std::vector<size_t>{48, 64, 2});
    const int fx = (int)std::lround(pixel_x(m, -0.3 + 0.4 * 0.25));
    CHECK(flow.data[((size_t)24 * 64 + fx) * 2] == doctest::Approx(3.2).epsilon(1e-3));
    ok("-o " + (d / "flo").string() + " --what flow --format flo --times 1 -q");
    {
        std::ifstream in(d / "flo" / "00000.flo", std::ios::binary);
        float magic = 0;
        int32_t w = 0, h = 0;
        in.read((char*)&magic, 4).read((char*)&w, 4).read((char*)&h, 4);
        CHECK(magic == 202021.25f);
        CHECK((w == 64 && h == 48));
        std::vector<float> uv((size_t)w * h * 2);
        in.read((char*)uv.data(), (std::streamsize)(uv.size() * 4));
        CHECK(in.gcount() == (std::streamsize)(uv.size() * 4));
        CHECK(uv[((size_t)24 * 64 + fx) * 2] == doctest::Approx(3.2).epsilon(1e-3));
    }
    // Features (PCA), alpha, a novel view, a camera path, another size.
    ok("-o " + (d / "feat").string() + " --what feature --times 0 -q");
    ok("-o " + (d / "alpha.mp4").string() + " --what alpha --times 0:2 --view 5,2,0,0.1,0,0 --size 96x72 -q");
    {
        std::ofstream p(d / "path.csv");
        p << "t,yaw,pitch,roll,tx,ty,tz\n0,0,0,0,0,0,0\n4,10,0,0,0.2,0,0\n";
    }
    ok("-o " + (d / "path").string() + " --view-path " + (d / "path.csv").string() + " -q");
    CHECK(fs::exists(d / "path" / "00004.png"));
    // Nothing replaced without --force; with it, the folder is replaced.
    check_refused("render " + model + " -o " + (d / "path").string() + " --times 0", "--force", d / "path" / "nothing");
    ok("-o " + (d / "path").string() + " --times 0 --force -q");
    CHECK(!fs::exists(d / "path" / "00001.png"));

    auto refused = [&](const std::string& args, const std::string& needle) {
        check_refused("render " + model + " -o " + (d / "bad").string() + " " + args, needle, d / "bad");
    };
    refused("--what normals", "normals");
    refused("--times 0:9", "0..4");
    refused("--times 3:1", "ends before");
    refused("--times 0:4:0", "step");
    refused("--format tiff", "tiff");
    refused("--format flo", "--what flow");
    refused("--format npy --stereo sbs", "--stereo");
    refused("--stereo 3d", "3d");
    refused("--baseline 0 --stereo sbs", "--baseline");
    refused("--view 1,2,3", "six numbers");
    refused("--view 0,0,0,0,0,0 --view-path " + (d / "path.csv").string(), "not both");
    refused("--view-path " + (d / "nopath.csv").string(), "nopath.csv");
    refused("--size 0x10", "--size");
    refused("--fps -3", "--fps");
    check_refused("render " + model + " -o " + (d / "bad.txt").string(), "video file name", d / "bad.txt");
    check_refused("render " + (d / "nomodel").string() + " -o " + (d / "bad").string(), "nomodel", d / "bad");
    HostModel bare = m;
    bare.config.labels = 0, bare.config.features = 0;
    bare.attributes.clear();
    save_model((d / "bare").string(), bare);
    check_refused("render " + (d / "bare").string() + " -o " + (d / "bad").string() + " --what label", "no label", d / "bad");
    check_refused("render " + (d / "bare").string() + " -o " + (d / "bad").string() + " --what feature", "no feature", d / "bad");
    // No temporary is left beside the outputs.
    for (const auto& e : fs::directory_iterator(d)) CHECK(e.path().filename().string().find("tmp") == std::string::npos);
}

TEST_CASE("render: an interpolated frame of a fitted clip lies between its neighbours and beats their blend") {
    // The clip rendered at twice its frame rate; the model fitted to every other frame. A camera pan over
    // layers at different depths (parallax, things entering and leaving): docs/RESULTS.md has the scenes with
    // independently moving objects too, where the in-between frames are weaker.
    auto d = scratch_dir("render-interp");
    eval::SynthOptions so;
    so.name = "pan", so.width = 80, so.height = 60, so.frames = 8, so.substeps = 2, so.seed = 4;
    TrainConfig c = small_fit_config(600);
    c.init_gaussians = 4000, c.max_gaussians = 10000;
    synth_prep_fit(d, so, c, "0:14:2");
    const HostModel m = load_model(model_folder((d / "fit").string()));
    const int T = m.config.frames;
    REQUIRE(T == 8);
    auto truth = [&](int i) {  // written frame i of the double-rate clip, planar [3,H,W]
        return io::to_planar(io::read_image((d / "syn" / "images" / io::frame_file_name(i, ".png")).string()));
    };
    // PSNR over the pixels `where` holds (every channel of them).
    auto psnr = [](const std::vector<float>& a, const std::vector<float>& b, const std::vector<char>& where) {
        const size_t hw = where.size();
        double e = 0, n = 0;
        for (size_t k = 0; k < a.size(); ++k)
            if (where[k % hw]) e += (a[k] - b[k]) * (a[k] - b[k]), n += 1;
        return 10 * std::log10(std::max(n, 1.0) / std::max(e, 1e-12));
    };
    Runtime rt("pocl");
    serve::ModelRenderer r(rt, m, serve::Channels::None);
    const SplatCamera cam = serve::view_camera(m.config, {}, serve::scene_centre_depth(m));
    // Scored where the true neighbours differ (what moves between them: where interpolation matters) and on
    // whole frames.
    double model_db = 0, blend_db = 0, near_db = 0, model_all = 0, blend_all = 0;
    size_t moving = 0;
    for (int t = 0; t + 1 < T; ++t) {
        serve::RenderMaps a, mid, b;
        r.render(t, cam, a);
        r.render(t + 0.5, cam, mid);
        r.render(t + 1, cam, b);
        std::vector<float> blend(a.color.size());
        for (size_t k = 0; k < blend.size(); ++k) blend[k] = 0.5f * (a.color[k] + b.color[k]);
        const auto gt = truth(2 * t + 1), g0 = truth(2 * t), g1 = truth(2 * t + 2);
        const size_t hw = (size_t)m.config.width * m.config.height;
        std::vector<char> where(hw, 0), all(hw, 1);
        for (size_t p = 0; p < hw; ++p)
            for (int ch = 0; ch < 3; ++ch) where[p] |= std::abs(g0[ch * hw + p] - g1[ch * hw + p]) > 0.1f;
        moving += (size_t)std::count(where.begin(), where.end(), 1);
        model_db += psnr(mid.color, gt, where) / (T - 1);
        blend_db += psnr(blend, gt, where) / (T - 1);
        near_db += std::max(psnr(mid.color, g0, where), psnr(mid.color, g1, where)) / (T - 1);
        model_all += psnr(mid.color, gt, all) / (T - 1);
        blend_all += psnr(blend, gt, all) / (T - 1);
    }
    MESSAGE("in-between frames where the clip moves (" << moving / (T - 1) << " px a frame): the model at t + 0.5 " << model_db
                                                       << " dB, the blend of its neighbours " << blend_db
                                                       << " dB, the model's in-between against the nearer true neighbour " << near_db
                                                       << " dB; whole frames: model " << model_all << " dB, blend " << blend_all << " dB");
    CHECK(moving > 200);
    CHECK(model_db > blend_db + 1.0);
    CHECK(model_db > near_db + 1.0);
    CHECK(model_all > blend_all);
}
