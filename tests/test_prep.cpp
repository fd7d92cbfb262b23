// Owns: tests of `vgr prep` and its I/O — real video decoding, image folders, the VGR layout with imported
// priors, the computed track prior, and every bad-input case (one clear error, nothing left behind).
#include <cmath>
#include <cstdio>
#include <filesystem>
#include <fstream>
#include <set>
#include <tuple>
#include <nlohmann/json.hpp>
#include <opencv2/imgproc.hpp>
#include <opencv2/imgcodecs.hpp>
#include <opencv2/videoio.hpp>
#include <unistd.h>

#include "doctest/doctest.h"
#include "scratch_dir.hpp"
#include "host/errors.hpp"
#include "io/image_io.hpp"
#include "io/npy.hpp"
#include "io/video.hpp"
#include "prep/flow.hpp"
#include "prep/prep.hpp"
#include "train/scene.hpp"

using namespace vgr;
namespace fs = std::filesystem;

namespace {


// A frame with texture that moves by (dx, dy) pixels per frame.
std::vector<uint8_t> textured(int W, int H, double dx, double dy, int t) {
    std::vector<uint8_t> v((size_t)W * H * 3);
    for (int y = 0; y < H; ++y)
        for (int x = 0; x < W; ++x) {
            const double u = x - dx * t, w = y - dy * t;
            const double s = 0.5 + 0.25 * std::sin(u * 0.37) * std::cos(w * 0.29) + 0.2 * std::sin((u + 2 * w) * 0.11);
            for (int c = 0; c < 3; ++c) v[((size_t)y * W + x) * 3 + c] = (uint8_t)std::lround(255 * std::clamp(s + 0.05 * c, 0.0, 1.0));
        }
    return v;
}

void write_frames(const fs::path& dir, int n, int W, int H) {
    fs::create_directories(dir);
    for (int t = 0; t < n; ++t) {
        char name[32];
        std::snprintf(name, sizeof name, "f%03d.png", t);
        auto px = textured(W, H, 1.5, 0.5, t);
        io::write_png_u8((dir / name).string(), W, H, 3, px.data());
    }
}

fs::path write_video(const fs::path& path, int n, int W, int H) {
    cv::VideoWriter vw(path.string(), cv::CAP_FFMPEG, cv::VideoWriter::fourcc('M', 'J', 'P', 'G'), 10.0, cv::Size(W, H));
    REQUIRE_MESSAGE(vw.isOpened(), "OpenCV cannot write an MJPG .avi here");
    for (int t = 0; t < n; ++t) {
        auto px = textured(W, H, 1.0, 0.0, t);
        cv::Mat rgb(H, W, CV_8UC3, px.data()), bgr;
        cv::cvtColor(rgb, bgr, cv::COLOR_RGB2BGR);
        vw.write(bgr);
    }
    vw.release();
    return path;
}

nlohmann::json manifest(const fs::path& scene) {
    std::ifstream in(scene / "scene.json");
    return nlohmann::json::parse(in);
}

// Runs prep and expects an InputError whose message contains `needle`; the output must not exist after.
void expect_error(prep::PrepOptions o, const std::string& needle) {
    o.quiet = true;
    const bool existed = fs::exists(o.output);
    try {
        prep::run_prep(o);
        FAIL("expected an error containing '" << needle << "'");
    } catch (const InputError& e) {
        const std::string msg = e.what();
        INFO("message: " << msg);
        CHECK(msg.find(needle) != std::string::npos);
        CHECK(msg.find('\n') == std::string::npos);  // one line
    }
    if (!existed) CHECK_FALSE(fs::exists(o.output));
    // No temporary folder left beside it either.
    for (const auto& e : fs::directory_iterator(fs::path(o.output).parent_path()))
        CHECK(e.path().filename().string().find(".tmp-") == std::string::npos);
}

}  // namespace

TEST_CASE("prep: npy round trip and malformed files") {
    auto d = test::scratch_dir("prep-npy");
    std::vector<float> v = {1.5f, -2.f, 3.25f, 0.f, 7.f, 1e-3f};
    io::write_npy((d / "a.npy").string(), {2, 3}, v.data());
    auto a = io::read_npy((d / "a.npy").string());
    CHECK(a.shape == std::vector<size_t>{2, 3});
    CHECK(a.data == v);
    std::ofstream((d / "bad.npy").string()) << "not numpy";
    CHECK_THROWS_AS(io::read_npy((d / "bad.npy").string()), InputError);
    // Truncated data.
    fs::copy_file(d / "a.npy", d / "trunc.npy");
    fs::resize_file(d / "trunc.npy", fs::file_size(d / "a.npy") - 5);
    CHECK_THROWS_AS(io::read_npy((d / "trunc.npy").string()), InputError);
    fs::remove_all(d);
}

TEST_CASE("prep: a real video becomes a scene with frames, a computed track prior and a manifest") {
    auto d = test::scratch_dir("prep-video");
    const auto video = write_video(d / "clip.avi", 12, 96, 64);
    prep::PrepOptions o;
    o.input = video.string();
    o.output = (d / "scene").string();
    o.frames = "2:9";
    o.size = "48x32";
    o.quiet = true;
    o.grid = 4;
    prep::run_prep(o);
    auto m = manifest(d / "scene");
    CHECK(m["frames"] == 8);
    CHECK(m["width"] == 48);
    CHECK(m["height"] == 32);
    CHECK(m["source"]["kind"] == "video");
    CHECK(m["source"]["frames"] == 12);
    CHECK(m["source"]["selection"][0] == 2);
    CHECK(fs::exists(d / "scene" / "frames" / "00007.png"));
    CHECK_FALSE(fs::exists(d / "scene" / "frames" / "00008.png"));
    auto f = io::read_image((d / "scene" / "frames" / "00000.png").string());
    CHECK(f.width == 48);
    CHECK(f.height == 32);
    REQUIRE(m["priors"].contains("tracks"));
    CHECK(m["priors"]["tracks"]["kind"] == "computed");
    // The clip moves 1 source pixel per frame to the right = 0.5 working pixels: the tracks must follow.
    auto tr = io::read_npy((d / "scene" / "tracks" / "q00000.npy").string());
    REQUIRE(tr.shape.size() == 3);
    CHECK(tr.shape[0] == 8);
    const size_t N = tr.shape[1];
    CHECK(N == (48 / 4) * (32 / 4));
    double dx = 0, dy = 0;
    int vis = 0;
    for (size_t i = 0; i < N; ++i) {
        const float* a = &tr.data[i * 4];
        const float* b = &tr.data[(4 * N + i) * 4];  // frame 4
        const float x0 = a[0], y0 = a[1];
        if (b[2] > 0 && x0 > 8 && x0 < 30 && y0 > 6 && y0 < 26) {
            dx += b[0] - x0;
            dy += b[1] - y0;
            ++vis;
        }
    }
    REQUIRE(vis > 10);
    CHECK(dx / vis == doctest::Approx(2.0).epsilon(0.15));  // 4 frames x 0.5 px
    CHECK(std::abs(dy / vis) < 0.3);
    // Every frame is a query frame up to --max-query-frames; beyond, they are spaced out (the prior grows
    // linearly with the clip).
    CHECK(m["priors"]["tracks"]["query_frames"].size() == 8);
    CHECK(m["priors"]["tracks"]["query_every"] == 1);
    o.output = (d / "scene3").string();
    o.max_query_frames = 3;
    prep::run_prep(o);
    auto m3 = manifest(d / "scene3");
    CHECK(m3["priors"]["tracks"]["query_frames"] == nlohmann::json::array({0, 3, 6}));
    CHECK(m3["priors"]["tracks"]["query_every"] == 3);
    CHECK(fs::exists(d / "scene3" / "tracks" / "q00006.npy"));
    CHECK_FALSE(fs::exists(d / "scene3" / "tracks" / "q00001.npy"));
    fs::remove_all(d);
}

TEST_CASE("prep: vtest.avi from Debian's opencv-doc decodes through FFmpeg") {
    const std::string vtest = "/usr/share/doc/opencv-doc/examples/data/vtest.avi";
    if (!fs::exists(vtest)) {
        MESSAGE("opencv-doc is not installed; skipped");
        return;
    }
    io::VideoInfo info;
    auto frames = io::decode_video(vtest, 3, 5, 2, &info);
    REQUIRE(frames.size() == 2);
    CHECK(frames[0].width == 768);
    CHECK(frames[0].height == 576);
    CHECK(info.fps == doctest::Approx(10.0));
    double mean = 0;
    for (float v : frames[1].data) mean += v;
    mean /= (double)frames[1].data.size();
    CHECK(mean > 0.2);  // a real picture, not black
    CHECK(mean < 0.9);
}

TEST_CASE("prep: the VGR layout with depth, masks and BootsTAPIR tracks is imported") {
    auto d = test::scratch_dir("prep-layout");
    const int T = 4, W = 40, H = 30;
    write_frames(d / "in" / "images", T, W, H);
    fs::create_directories(d / "in" / "masks");
    fs::create_directories(d / "in" / "marigold" / "depth_npy");
    fs::create_directories(d / "in" / "bootstapir");
    for (int t = 0; t < T; ++t) {
        char name[32];
        std::vector<uint8_t> mask((size_t)W * H, 0);
        for (int y = 10; y < 20; ++y)
            for (int x = 5 + t; x < 15 + t; ++x) mask[(size_t)y * W + x] = 255;
        std::snprintf(name, sizeof name, "%05d.png", t);
        io::write_png_u8((d / "in" / "masks" / name).string(), W, H, 1, mask.data());
        std::vector<float> depth((size_t)(H / 2) * (W / 2));
        for (size_t i = 0; i < depth.size(); ++i) depth[i] = 0.5f + 0.01f * (float)(i % 20);
        std::snprintf(name, sizeof name, "%05d_pred.npy", t);
        io::write_npy((d / "in" / "marigold" / "depth_npy" / name).string(), {(size_t)H / 2, (size_t)W / 2}, depth.data());
    }
    for (int q = 0; q < T; ++q)
        for (int t = 0; t < T; ++t) {
            std::vector<float> tr = {10.f + t, 12.f, -5.f, -5.f,   // visible, confident
                                     20.f, 8.f + t, 5.f, -5.f};     // occluded
            char name[32];
            std::snprintf(name, sizeof name, "%d_%d.npy", q, t);
            io::write_npy((d / "in" / "bootstapir" / name).string(), {2, 4}, tr.data());
        }
    prep::PrepOptions o;
    o.input = (d / "in").string();
    o.output = (d / "scene").string();
    o.size = "80x60";
    o.quiet = true;
    prep::run_prep(o);
    auto m = manifest(d / "scene");
    CHECK(m["source"]["kind"] == "vgr-layout");
    CHECK(m["priors"]["masks"]["objects"] == 1);
    CHECK(m["priors"]["tracks"]["kind"] == "bootstapir");
    auto depth = io::read_npy((d / "scene" / "depth" / "00002.npy").string());
    CHECK(depth.shape == std::vector<size_t>{60, 80});
    auto mask = io::read_image((d / "scene" / "masks" / "00000.png").string(), true);
    CHECK(mask.channels == 1);
    CHECK(mask.at(2 * 10, 2 * 15, 0) == 1.0f);  // inside the object, scaled x2
    CHECK(mask.at(2 * 30, 2 * 5, 0) == 0.0f);
    auto tr = io::read_npy((d / "scene" / "tracks" / "q00001.npy").string());
    CHECK(tr.shape == std::vector<size_t>{4, 2, 4});
    // Frame 3, point 0: x = 13 at 40 px wide -> (13 + 0.5) * 2 - 0.5 = 26.5 at 80 px; visible.
    CHECK(tr.data[(3 * 2 + 0) * 4 + 0] == doctest::Approx(26.5));
    CHECK(tr.data[(3 * 2 + 0) * 4 + 2] == 1.0f);
    CHECK(tr.data[(3 * 2 + 1) * 4 + 2] == 0.0f);  // the occluded point
    fs::remove_all(d);
}

TEST_CASE("prep: image folder with depth (.npy, 16-bit .png), features and id masks") {
    auto d = test::scratch_dir("prep-folder");
    const int T = 3, W = 32, H = 24;
    write_frames(d / "frames", T, W, H);
    fs::create_directories(d / "depth");
    fs::create_directories(d / "feat");
    fs::create_directories(d / "masks");
    for (int t = 0; t < T; ++t) {
        char name[32];
        std::vector<uint16_t> dep((size_t)W * H);
        for (size_t i = 0; i < dep.size(); ++i) dep[i] = (uint16_t)(1000 + 10 * (i % W));
        std::snprintf(name, sizeof name, "%02d.png", t);
        cv::imwrite((d / "depth" / name).string(), cv::Mat(H, W, CV_16U, dep.data()));
        // Features at half the frames' size: kept at that size.
        std::vector<float> feat((size_t)(H / 2) * (W / 2) * 5, 0.25f * t);
        std::snprintf(name, sizeof name, "%02d.npy", t);
        io::write_npy((d / "feat" / name).string(), {(size_t)H / 2, (size_t)W / 2, 5}, feat.data());
        std::vector<uint8_t> ids((size_t)W * H, 0);
        for (int x = 0; x < 10; ++x) ids[5 * W + x] = 1, ids[15 * W + x] = 2;
        std::snprintf(name, sizeof name, "%02d.png", t);
        io::write_png_u8((d / "masks" / name).string(), W, H, 1, ids.data());
    }
    prep::PrepOptions o;
    o.input = (d / "frames").string();
    o.output = (d / "scene").string();
    o.depth_dir = (d / "depth").string();
    o.features_dir = (d / "feat").string();
    o.masks_dir = (d / "masks").string();
    o.quiet = true;
    o.compute_tracks = false;
    prep::run_prep(o);
    auto m = manifest(d / "scene");
    CHECK(m["priors"]["masks"]["objects"] == 2);
    CHECK(m["priors"]["features"]["channels"] == 5);
    CHECK_FALSE(m["priors"].contains("tracks"));
    auto dep = io::read_npy((d / "scene" / "depth" / "00001.npy").string());
    CHECK(dep.data[3] == doctest::Approx(1030.0));
    auto feat = io::read_npy((d / "scene" / "features" / "00002.npy").string());
    CHECK(feat.shape == std::vector<size_t>{(size_t)H / 2, (size_t)W / 2, 5});
    CHECK(m["priors"]["features"]["width"] == W / 2);
    CHECK(m["priors"]["features"]["height"] == H / 2);
    CHECK(feat.data[7] == doctest::Approx(0.5));
    const Scene sc = load_scene((d / "scene").string());
    CHECK(sc.feature_width == W / 2);
    CHECK(sc.feature_height == H / 2);
    CHECK(sc.features[2].size() == (size_t)5 * (W / 2) * (H / 2));
    CHECK(sc.label_ids[1][5 * W + 3] == 1);
    CHECK(sc.label_ids[1][15 * W + 3] == 2);
    fs::remove_all(d);
}

TEST_CASE("prep: masks shrink by coverage, so a 1 px line stays whole and areas stay unbiased") {
    // A 96x64 id mask: a 1 px diagonal line of object 1, a 20x14 block of object 2, at half the size.
    const int W = 96, H = 64;
    io::Image m;
    m.width = W, m.height = H, m.channels = 1;
    m.data.assign((size_t)W * H, 0.f);
    for (int x = 4; x < 90; ++x) m.data[(size_t)(4 + (x - 4) * 40 / 86) * W + x] = 1.f;
    for (int y = 40; y < 54; ++y)
        for (int x = 60; x < 80; ++x) m.data[(size_t)y * W + x] = 2.f;
    const io::Image s = io::resize_labels(m, W / 2, H / 2);
    REQUIRE(s.width == W / 2);
    REQUIRE(s.height == H / 2);
    auto mask_of = [&](const io::Image& im, int id) {
        cv::Mat b(im.height, im.width, CV_8U);
        for (int i = 0; i < im.width * im.height; ++i) b.at<uint8_t>(i) = im.data[(size_t)i] == (float)id ? 1 : 0;
        return b;
    };
    auto pieces = [](const cv::Mat& b) {
        cv::Mat lab;
        return cv::connectedComponents(b, lab, 8) - 1;
    };
    CHECK(pieces(mask_of(m, 1)) == 1);
    CHECK(pieces(mask_of(s, 1)) == 1);  // nearest sampling leaves dashes
    CHECK(pieces(mask_of(io::resize(m, W / 2, H / 2, true), 1)) > 3);
    CHECK(cv::countNonZero(mask_of(s, 2)) == 20 * 14 / 4);  // the block: exactly a quarter of its pixels
    // Where objects share a pixel and together cover half of it, the larger takes it; under half: background.
    io::Image two;
    two.width = 2, two.height = 2, two.channels = 1;
    two.data = {1.f, 2.f, 2.f, 0.f};
    CHECK(io::resize_labels(two, 1, 1).data[0] == 2.f);
    // A 4x4 block at (1, 1) of an 8x8 image: the output pixels it covers a quarter of stay background.
    io::Image blk;
    blk.width = 8, blk.height = 8, blk.channels = 1;
    blk.data.assign(64, 0.f);
    for (int y = 1; y < 5; ++y)
        for (int x = 1; x < 5; ++x) blk.data[(size_t)y * 8 + x] = 3.f;
    const io::Image b4 = io::resize_labels(blk, 4, 4);
    CHECK(b4.data[0] == 0.f);
    CHECK(b4.data[2] == 0.f);
    CHECK(b4.data[1 * 4 + 1] == 3.f);
    CHECK(b4.data[1 * 4 + 2] == 3.f);  // half covered
    CHECK(b4.data[2 * 4 + 2] == 0.f);
    // Enlarging: nearest, the ids unchanged.
    const io::Image big = io::resize_labels(s, W, H);
    CHECK(big.data[(size_t)45 * W + 70] == 2.f);
    CHECK_THROWS_AS(io::resize_labels(io::Image{2, 2, 3, std::vector<float>(12, 0.f)}, 1, 1), InputError);
}

TEST_CASE("prep: bad input gives one clear error and leaves nothing") {
    auto d = test::scratch_dir("prep-bad");
    const int W = 32, H = 24;
    write_frames(d / "ok", 4, W, H);
    prep::PrepOptions base;
    base.output = (d / "out").string();
    base.compute_tracks = false;

    SUBCASE("unreadable video") {
        std::ofstream(d / "junk.avi") << std::string(5000, 'x');
        auto o = base;
        o.input = (d / "junk.avi").string();
        expect_error(o, "junk.avi");
    }
    SUBCASE("truncated video") {
        const auto v = write_video(d / "full.avi", 30, 64, 48);
        const auto size = fs::file_size(v);
        fs::copy_file(v, d / "cut.avi");
        fs::resize_file(d / "cut.avi", size / 3);
        auto o = base;
        o.input = (d / "cut.avi").string();
        expect_error(o, "cut.avi");
    }
    SUBCASE("missing input") {
        auto o = base;
        o.input = (d / "nothing-here").string();
        expect_error(o, "does not exist");
    }
    SUBCASE("empty folder") {
        fs::create_directories(d / "empty");
        auto o = base;
        o.input = (d / "empty").string();
        expect_error(o, "holds no images");
    }
    SUBCASE("frames of differing sizes") {
        write_frames(d / "mixed", 3, W, H);
        auto px = textured(W + 2, H, 0, 0, 0);
        io::write_png_u8((d / "mixed" / "f999.png").string(), W + 2, H, 3, px.data());
        auto o = base;
        o.input = (d / "mixed").string();
        expect_error(o, "f999.png");
    }
    SUBCASE("depth count does not match") {
        fs::create_directories(d / "depth3");
        std::vector<float> z((size_t)W * H, 1.f);
        for (int t = 0; t < 3; ++t) io::write_npy((d / "depth3" / (std::to_string(t) + ".npy")).string(), {(size_t)H, (size_t)W}, z.data());
        auto o = base;
        o.input = (d / "ok").string();
        o.depth_dir = (d / "depth3").string();
        expect_error(o, "holds 3 files, expected 4");
    }
    SUBCASE("depth of another aspect ratio") {
        fs::create_directories(d / "deptha");
        std::vector<float> z((size_t)W * W, 1.f);
        for (int t = 0; t < 4; ++t) io::write_npy((d / "deptha" / (std::to_string(t) + ".npy")).string(), {(size_t)W, (size_t)W}, z.data());
        auto o = base;
        o.input = (d / "ok").string();
        o.depth_dir = (d / "deptha").string();
        expect_error(o, "aspect ratio");
    }
    SUBCASE("NaN in depth") {
        fs::create_directories(d / "depthn");
        std::vector<float> z((size_t)W * H, 1.f);
        for (int t = 0; t < 4; ++t) {
            if (t == 2) z[17] = NAN;
            io::write_npy((d / "depthn" / (std::to_string(t) + ".npy")).string(), {(size_t)H, (size_t)W}, z.data());
        }
        auto o = base;
        o.input = (d / "ok").string();
        o.depth_dir = (d / "depthn").string();
        expect_error(o, "2.npy: holds NaN or Inf");
    }
    SUBCASE("Inf in features") {
        fs::create_directories(d / "feat");
        std::vector<float> f((size_t)W * H * 2, 0.f);
        for (int t = 0; t < 4; ++t) {
            if (t == 1) f[5] = INFINITY;
            io::write_npy((d / "feat" / (std::to_string(t) + ".npy")).string(), {(size_t)H, (size_t)W, 2}, f.data());
        }
        auto o = base;
        o.input = (d / "ok").string();
        o.features_dir = (d / "feat").string();
        expect_error(o, "1.npy: holds NaN or Inf");
    }
    SUBCASE("masks that are not single-channel") {
        fs::create_directories(d / "rgbmasks");
        auto px = textured(W, H, 0, 0, 0);
        for (int t = 0; t < 4; ++t) io::write_png_u8((d / "rgbmasks" / (std::to_string(t) + ".png")).string(), W, H, 3, px.data());
        auto o = base;
        o.input = (d / "ok").string();
        o.masks_dir = (d / "rgbmasks").string();
        expect_error(o, "single-channel");
    }
    SUBCASE("--frames outside the clip") {
        auto o = base;
        o.input = (d / "ok").string();
        o.frames = "2:9";
        expect_error(o, "has 4 frames");
        o.frames = "7:";
        expect_error(o, "starts at 7");
        o.frames = "3:1";
        expect_error(o, "not a valid range");
    }
    SUBCASE("--frames outside a video") {
        const auto v = write_video(d / "short.avi", 5, 32, 24);
        auto o = base;
        o.input = v.string();
        o.frames = "0:20";
        expect_error(o, "short.avi");
    }
    SUBCASE("output folder with other content") {
        fs::create_directories(d / "out");
        std::ofstream(d / "out" / "keep.txt") << "mine";
        auto o = base;
        o.input = (d / "ok").string();
        expect_error(o, "exists and is not empty");
        CHECK(fs::exists(d / "out" / "keep.txt"));
    }
    SUBCASE("tracks of the wrong shape") {
        fs::create_directories(d / "tr");
        std::vector<float> t6(6, 1.f);
        for (int q = 0; q < 4; ++q)
            for (int t = 0; t < 4; ++t)
                io::write_npy((d / "tr" / (std::to_string(q) + "_" + std::to_string(t) + ".npy")).string(), {2, 3}, t6.data());
        auto o = base;
        o.input = (d / "ok").string();
        o.tracks_dir = (d / "tr").string();
        expect_error(o, "[N,4]");
    }
    SUBCASE("unknown flow method") {
        auto o = base;
        o.input = (d / "ok").string();
        o.flow_method = "magic";
        expect_error(o, "unknown flow method 'magic'");
    }
    fs::remove_all(d);
}

TEST_CASE("prep: the vgr command turns bad input into one line on stderr and a non-zero exit") {
    auto d = test::scratch_dir("prep-cli");
    const std::string cmd = std::string(VGR_CLI_PATH) + " prep " + (d / "missing.avi").string() + " -o " +
                            (d / "out").string() + " 2>" + (d / "err.txt").string();
    const int rc = std::system(cmd.c_str());
    CHECK(rc != 0);
    std::ifstream in(d / "err.txt");
    std::string all((std::istreambuf_iterator<char>(in)), std::istreambuf_iterator<char>());
    CHECK(all.rfind("vgr: error: ", 0) == 0);
    CHECK(std::count(all.begin(), all.end(), '\n') == 1);
    CHECK_FALSE(fs::exists(d / "out"));
    fs::remove_all(d);
}

namespace {

// 20x10, 4 frames, every pixel flowing 3 px right, and the forward-backward checks of that flow (they pass
// everywhere the target stays inside).
struct UniformFlow {
    static constexpr int W = 20, H = 10, T = 4;
    std::vector<cv::Mat> fwd, bwd;
    std::vector<prep::Consistency> cf, cb;
    UniformFlow() {
        for (int t = 0; t + 1 < T; ++t) {
            fwd.push_back(cv::Mat(H, W, CV_32FC2, cv::Scalar(3.f, 0.f)));
            bwd.push_back(cv::Mat(H, W, CV_32FC2, cv::Scalar(-3.f, 0.f)));
            cf.push_back(prep::forward_backward(fwd[t], bwd[t]));
            cb.push_back(prep::forward_backward(bwd[t], fwd[t]));
        }
    }
};

}  // namespace

TEST_CASE("prep: a chained track captured by an occluder ends where it lands inside the occluder's mask") {
    // 20x10, 4 frames, every pixel flowing 3 px right (the forward-backward check passes everywhere): a
    // background point carried into an object that covers x >= 6 from frame 1 on is not the background any
    // more; a point of the object itself stays tracked.
    const UniformFlow u;
    const int W = u.W, H = u.H, T = u.T;
    const auto &fwd = u.fwd, &bwd = u.bwd;
    const auto &cf = u.cf, &cb = u.cb;
    std::vector<cv::Mat> ids;
    for (int t = 0; t < T; ++t) {
        cv::Mat m(H, W, CV_8U, cv::Scalar(0));
        m.colRange(t == 0 ? 12 : 6, W).setTo(1);
        ids.push_back(m);
    }
    auto visible = [&](const prep::QueryTracks& tr, int x, int y, int t) { return tr.data[((size_t)t * tr.points + y * W + x) * 4 + 2] > 0.5f; };
    const auto plain = prep::chain_tracks(0, 1, fwd, bwd, cf, cb);
    const auto masked = prep::chain_tracks(0, 1, fwd, bwd, cf, cb, &ids);
    CHECK(visible(plain, 5, 5, 1));     // without masks the captured point goes on
    CHECK(!visible(masked, 5, 5, 1));   // (8, 5) at frame 1 lies inside object 1
    CHECK(!visible(masked, 5, 5, 2));
    CHECK(visible(masked, 13, 5, 1));   // the object's own point: (16, 5) is object 1 too
    CHECK(visible(masked, 13, 5, 2));   // (19, 5)
    CHECK(visible(masked, 2, 5, 1));    // (5, 5): background beside the object's edge at 6
    CHECK(visible(masked, 3, 5, 1));    // (6, 5): on the edge (its left neighbour is background): kept
    CHECK(!visible(masked, 4, 5, 1));   // (7, 5): the pixel and all four beside it are object 1
}

TEST_CASE("prep: a chained track captured by an occluder ends where the colour under it jumps") {
    // The scene of the test above without masks: grey background, a red object over x >= 6 from frame 1 on
    // (x >= 12 at frame 0), every pixel flowing 3 px right. A background point carried into the object sees
    // red where it saw grey; the object's own points and the background that stays background see no jump.
    const UniformFlow u;
    const int W = u.W, H = u.H, T = u.T;
    const auto &fwd = u.fwd, &bwd = u.bwd;
    const auto &cf = u.cf, &cb = u.cb;
    std::vector<cv::Mat> rgb;
    for (int t = 0; t < T; ++t) {
        cv::Mat m(H, W, CV_8UC3, cv::Scalar(128, 128, 128));
        m.colRange(t == 0 ? 12 : 6, W).setTo(cv::Scalar(200, 30, 30));
        rgb.push_back(m);
    }
    const auto lab = prep::lab_frames(rgb);
    auto visible = [&](const prep::QueryTracks& tr, int x, int y, int t) { return tr.data[((size_t)t * tr.points + y * W + x) * 4 + 2] > 0.5f; };
    const auto plain = prep::chain_tracks(0, 1, fwd, bwd, cf, cb, nullptr, &lab, 0.f);
    const auto checked = prep::chain_tracks(0, 1, fwd, bwd, cf, cb, nullptr, &lab, 20.f);
    CHECK(visible(plain, 5, 5, 1));     // the check off: the captured point goes on
    CHECK(!visible(checked, 5, 5, 1));  // (8, 5) at frame 1 is red, (5, 5) at frame 0 was grey
    CHECK(!visible(checked, 5, 5, 2));
    CHECK(visible(checked, 13, 5, 1));  // the object's own point stays red
    CHECK(visible(checked, 13, 5, 2));
    CHECK(visible(checked, 1, 5, 1));   // (4, 5): grey beside the object's edge (the 3x3 blur reaches x = 5)
    CHECK(visible(checked, 0, 5, 1));
}

TEST_CASE("prep: the motion-boundary criterion ends tracks where the flow is discontinuous, not where it is smooth") {
    // 40x20: the left half still, the right half moving 2 px right (a step in the flow at x = 20), and a
    // smooth rotation of 0.01 rad per frame about the centre; the backward flows make both pass the
    // forward-backward check away from the step.
    const int W = 40, H = 20;
    cv::Mat step_f(H, W, CV_32FC2, cv::Scalar(0.f, 0.f)), step_b(H, W, CV_32FC2, cv::Scalar(0.f, 0.f));
    step_f.colRange(20, W).setTo(cv::Scalar(2.f, 0.f));
    step_b.colRange(22, W).setTo(cv::Scalar(-2.f, 0.f));
    cv::Mat rot_f(H, W, CV_32FC2), rot_b(H, W, CV_32FC2);
    const float a = 0.01f, cx = 19.5f, cy = 9.5f;
    for (int y = 0; y < H; ++y)
        for (int x = 0; x < W; ++x) {
            const float dx = x - cx, dy = y - cy;
            rot_f.at<cv::Vec2f>(y, x) = {std::cos(a) * dx - std::sin(a) * dy - dx, std::sin(a) * dx + std::cos(a) * dy - dy};
            rot_b.at<cv::Vec2f>(y, x) = {std::cos(a) * dx + std::sin(a) * dy - dx, -std::sin(a) * dx + std::cos(a) * dy - dy};
        }
    prep::ConsistencyParams on;
    on.motion_boundary = true;
    const auto step_off = prep::forward_backward(step_f, step_b), step_on = prep::forward_backward(step_f, step_b, on);
    const auto rot_on = prep::forward_backward(rot_f, rot_b, on);
    auto occ = [](const prep::Consistency& c, int x, int y) { return c.occluded.at<uint8_t>(y, x) != 0; };
    CHECK(!occ(step_off, 19, 10));  // the forward-backward check alone passes beside the step
    CHECK(!occ(step_off, 20, 10));
    CHECK(occ(step_on, 19, 10));    // |grad u|^2 = 1 there
    CHECK(occ(step_on, 20, 10));
    CHECK(!occ(step_on, 17, 10));   // two pixels away the flow is flat again
    CHECK(!occ(step_on, 23, 10));
    CHECK(step_on.confidence.at<float>(10, 19) == 0.f);
    int rot_marked = 0;
    for (int y = 1; y + 1 < H; ++y)
        for (int x = 1; x + 1 < W; ++x) rot_marked += occ(rot_on, x, y);
    CHECK(rot_marked == 0);  // a rigid rotation's gradient (2 a^2) is far below the threshold
}

TEST_CASE("prep: Lucas-Kanade refinement takes chained tracks back to the true motion where the flow lags") {
    // A smooth random texture moving (1.5, 0.5) px per frame, and dense flow that lags it by 10% (as dense
    // flow's smoothing lags small objects): chained, the flow drifts 0.16 px per frame; refined from the
    // flow's prediction, every step lands on the true position.
    const int W = 64, H = 48, T = 5;
    cv::Mat noise(H + 40, W + 40, CV_32F);
    cv::RNG rng(3);
    rng.fill(noise, cv::RNG::UNIFORM, 0.f, 255.f);
    cv::GaussianBlur(noise, noise, cv::Size(0, 0), 1.5);
    cv::normalize(noise, noise, 0, 255, cv::NORM_MINMAX);
    std::vector<cv::Mat> grey;
    for (int t = 0; t < T; ++t) {
        const cv::Mat m = (cv::Mat_<double>(2, 3) << 1, 0, 20 - 1.5 * t, 0, 1, 20 - 0.5 * t);
        cv::Mat warped, g;
        cv::warpAffine(noise, warped, m, cv::Size(W, H), cv::INTER_LINEAR | cv::WARP_INVERSE_MAP);
        warped.convertTo(g, CV_8U);
        grey.push_back(g);
    }
    std::vector<cv::Mat> fwd, bwd;
    std::vector<prep::Consistency> cf, cb;
    for (int t = 0; t + 1 < T; ++t) {
        fwd.push_back(cv::Mat(H, W, CV_32FC2, cv::Scalar(1.35f, 0.45f)));
        bwd.push_back(cv::Mat(H, W, CV_32FC2, cv::Scalar(-1.35f, -0.45f)));
        cf.push_back(prep::forward_backward(fwd[t], bwd[t]));
        cb.push_back(prep::forward_backward(bwd[t], fwd[t]));
    }
    const auto plain = prep::chain_tracks(2, 8, fwd, bwd, cf, cb);
    const auto refined = prep::chain_tracks(2, 8, fwd, bwd, cf, cb, nullptr, nullptr, 0.f, &grey);
    REQUIRE(plain.points == refined.points);
    auto error = [&](const prep::QueryTracks& tr, int t) {  // mean over the points away from the border
        double e = 0;
        int n = 0;
        for (int i = 0; i < tr.points; ++i) {
            const float* q = &tr.data[((size_t)2 * tr.points + i) * 4];
            const float* d = &tr.data[((size_t)t * tr.points + i) * 4];
            if (q[0] < 12 || q[0] > W - 13 || q[1] < 12 || q[1] > H - 13 || d[2] < 0.5f) continue;
            e += std::hypot(d[0] - (q[0] + 1.5 * (t - 2)), d[1] - (q[1] + 0.5 * (t - 2)));
            ++n;
        }
        REQUIRE(n > 4);
        return e / n;
    };
    for (int t : {0, 4}) {
        INFO("frame " << t);
        CHECK(error(plain, t) > 0.3);    // two lagging steps: 2 x 0.158 px
        CHECK(error(refined, t) < 0.05);
    }
}

namespace {
// A static textured background and a weakly textured disc (radius 14) moving (3, 1) px per frame: the frames
// (8-bit grey) and the disc's id masks.
void moving_disc(int T, int W, int H, std::vector<cv::Mat>& grey, std::vector<cv::Mat>& ids) {
    cv::RNG rng(7);
    cv::Mat bg(H, W, CV_32F), tex(64, 64, CV_32F);
    rng.fill(bg, cv::RNG::UNIFORM, 0.f, 255.f);
    cv::GaussianBlur(bg, bg, cv::Size(0, 0), 1.2);
    rng.fill(tex, cv::RNG::UNIFORM, 0.f, 255.f);
    cv::GaussianBlur(tex, tex, cv::Size(0, 0), 2.5);
    cv::normalize(tex, tex, 150, 190, cv::NORM_MINMAX);
    for (int t = 0; t < T; ++t) {
        const double cx = 30 + 3.0 * t, cy = 34 + 1.0 * t;
        cv::Mat f = bg.clone(), m(H, W, CV_8U, cv::Scalar(0));
        for (int y = 0; y < H; ++y)
            for (int x = 0; x < W; ++x)
                if (std::hypot(x - cx, y - cy) <= 14.0) {
                    f.at<float>(y, x) = tex.at<float>((int)std::lround(y - cy) + 32, (int)std::lround(x - cx) + 32);
                    m.at<uint8_t>(y, x) = 1;
                }
        cv::Mat g;
        f.convertTo(g, CV_8U);
        grey.push_back(g);
        ids.push_back(m);
    }
}
}  // namespace

TEST_CASE("prep: an object's registered motion replaces the flow's that lags it, in both directions") {
    const int W = 96, H = 72;
    std::vector<cv::Mat> grey, ids;
    moving_disc(2, W, H, grey, ids);
    // Dense flow smoothed towards the still background: 60% of the disc's motion inside it, 0 outside.
    cv::Mat fwd(H, W, CV_32FC2, cv::Scalar(0.f, 0.f)), bwd = fwd.clone();
    fwd.setTo(cv::Scalar(1.8f, 0.6f), ids[0]);
    bwd.setTo(cv::Scalar(-1.8f, -0.6f), ids[1]);
    const auto r = prep::register_objects(fwd, bwd, grey[0], grey[1], ids[0], ids[1]);
    CHECK(r.objects == 1);
    CHECK(r.registered == 1);
    cv::Mat core0, core1;
    cv::erode(ids[0], core0, cv::Mat(), cv::Point(-1, -1), 3);
    cv::erode(ids[1], core1, cv::Mat(), cv::Point(-1, -1), 3);
    const cv::Scalar f_in = cv::mean(fwd, core0), b_in = cv::mean(bwd, core1);
    CHECK(f_in[0] == doctest::Approx(3.0).epsilon(0.05));
    CHECK(f_in[1] == doctest::Approx(1.0).epsilon(0.15));
    CHECK(b_in[0] == doctest::Approx(-3.0).epsilon(0.05));
    CHECK(b_in[1] == doctest::Approx(-1.0).epsilon(0.15));
    // Outside the object's masks the flow is untouched.
    const cv::Mat outside = (ids[0] | ids[1]) == 0;
    double lo, hi;
    cv::Mat ch[2];
    cv::split(fwd, ch);
    cv::minMaxLoc(ch[0], &lo, &hi, nullptr, nullptr, outside);
    CHECK(lo == 0.0);
    CHECK(hi == 0.0);

    // A mask that does not follow the pixels (the disc's mask in b put back where it was in a): the shift
    // the registration finds does not carry the mask better than the flow does, and nothing changes.
    cv::Mat f2(H, W, CV_32FC2, cv::Scalar(0.f, 0.f)), b2 = f2.clone();
    const auto r2 = prep::register_objects(f2, b2, grey[0], grey[1], ids[0], ids[0]);
    CHECK(r2.objects == 1);
    CHECK(r2.registered == 0);
    CHECK(cv::countNonZero(f2.reshape(1)) == 0);
}

TEST_CASE("prep: an object's own flow replaces the dense flow on its mask where it carries the mask better") {
    const int W = 96, H = 72;
    std::vector<cv::Mat> grey, ids;
    moving_disc(2, W, H, grey, ids);
    const cv::Mat &g0 = grey[0], &g1 = grey[1];
    // Dense flow that took the still background's motion everywhere, the disc included.
    cv::Mat fwd(H, W, CV_32FC2, cv::Scalar(0.f, 0.f)), bwd = fwd.clone();
    const auto of = prep::object_flows(g0, g1, ids[0], ids[1], prep::FlowMethod::DeepFlow);
    const auto ob = prep::object_flows(g1, g0, ids[1], ids[0], prep::FlowMethod::DeepFlow);
    REQUIRE(of.size() == 1);
    REQUIRE(ob.size() == 1);
    CHECK(of[0].id == 1);
    // The crop holds both of the disc's boxes and a margin of at least 16 px, inside the frame.
    const cv::Rect both = cv::boundingRect(ids[0]) | cv::boundingRect(ids[1]);
    CHECK((of[0].box & both) == both);
    CHECK(of[0].box.x <= both.x - 16);
    CHECK((of[0].box & cv::Rect(0, 0, W, H)) == of[0].box);
    CHECK(of[0].flow.size() == of[0].box.size());
    CHECK(prep::apply_object_flows(fwd, bwd, of, ob, ids[0], ids[1]) == 1);
    cv::Mat core0, core1;
    cv::erode(ids[0], core0, cv::Mat(), cv::Point(-1, -1), 3);
    cv::erode(ids[1], core1, cv::Mat(), cv::Point(-1, -1), 3);
    const cv::Scalar f_in = cv::mean(fwd, core0), b_in = cv::mean(bwd, core1);
    MESSAGE("disc's own flow: forward (" << f_in[0] << ", " << f_in[1] << "), backward (" << b_in[0] << ", " << b_in[1] << ")");
    CHECK(std::abs(f_in[0] - 3.0) < 0.3);
    CHECK(std::abs(f_in[1] - 1.0) < 0.3);
    CHECK(std::abs(b_in[0] + 3.0) < 0.3);
    CHECK(std::abs(b_in[1] + 1.0) < 0.3);
    // Off each direction's own mask the dense flow is untouched.
    cv::Mat ch[2];
    cv::split(fwd, ch);
    CHECK(cv::countNonZero((ch[0] != 0) & (ids[0] == 0)) == 0);
    cv::split(bwd, ch);
    CHECK(cv::countNonZero((ch[0] != 0) & (ids[1] == 0)) == 0);

    // A dense flow that carries the mask better is kept: here b's mask is a's moved 4 px right (not with
    // the pixels, which move (3, 1)), and a dense flow of exactly that shift carries it onto itself. The
    // object's own flow, which follows the outline and the texture inside it, carries it less well and is
    // not used.
    cv::Mat f2(H, W, CV_32FC2, cv::Scalar(0.f, 0.f)), b2 = f2.clone();
    cv::Mat shifted = cv::Mat::zeros(H, W, CV_8U);
    ids[0](cv::Rect(0, 0, W - 4, H)).copyTo(shifted(cv::Rect(4, 0, W - 4, H)));
    f2.setTo(cv::Scalar(4.f, 0.f), ids[0]);
    b2.setTo(cv::Scalar(-4.f, 0.f), shifted);
    const cv::Mat f2_before = f2.clone(), b2_before = b2.clone();
    const auto of2 = prep::object_flows(g0, g1, ids[0], shifted, prep::FlowMethod::DeepFlow);
    const auto ob2 = prep::object_flows(g1, g0, shifted, ids[0], prep::FlowMethod::DeepFlow);
    const int used2 = prep::apply_object_flows(f2, b2, of2, ob2, ids[0], shifted);
    CHECK(used2 == 0);
    CHECK(cv::norm(f2, f2_before, cv::NORM_INF) == 0.0);
    CHECK(cv::norm(b2, b2_before, cv::NORM_INF) == 0.0);
    // An object smaller than min_pixels in either frame gets no flow of its own.
    CHECK(prep::object_flows(g0, g1, ids[0], ids[1], prep::FlowMethod::DeepFlow, 100000).empty());
    // A small object in a corner (a crop of 24 x 24) with every flow method: a flow of the crop's size, or
    // none, never an error.
    cv::Mat corner = cv::Mat::zeros(H, W, CV_8U);
    corner(cv::Rect(0, 0, 8, 8)).setTo(1);
    for (const auto method : prep::all_flow_methods()) {
        INFO(prep::flow_method_name(method));
        std::vector<prep::ObjectFlow> small;
        CHECK_NOTHROW(small = prep::object_flows(g0, g1, corner, corner, method));
        for (const auto& o : small) CHECK(o.flow.size() == o.box.size());
    }
}

TEST_CASE("prep: with masks the computed prior registers the objects' motion, and says so in scene.json") {
    auto d = test::scratch_dir("prep-register");
    const int T = 4, W = 96, H = 72;
    std::vector<cv::Mat> grey, ids;
    moving_disc(T, W, H, grey, ids);
    fs::create_directories(d / "frames");
    fs::create_directories(d / "masks");
    for (int t = 0; t < T; ++t) {
        char name[32];
        std::snprintf(name, sizeof name, "%02d.png", t);
        cv::Mat rgb;
        cv::cvtColor(grey[t], rgb, cv::COLOR_GRAY2BGR);
        cv::imwrite((d / "frames" / name).string(), rgb);
        io::write_png_u8((d / "masks" / name).string(), W, H, 1, ids[t].data);
    }
    auto error_on_disc = [&](const fs::path& scene) {  // mean error of the disc's tracks from frame 0 at frame 3
        const auto a = io::read_npy((scene / "tracks" / "q00000.npy").string());
        const size_t N = a.shape[1];
        double e = 0;
        int n = 0;
        for (size_t i = 0; i < N; ++i) {
            const float* q = &a.data[i * 4];
            const float* p = &a.data[((size_t)3 * N + i) * 4];
            if (std::hypot(q[0] - 30, q[1] - 34) > 10 || p[2] < 0.5f) continue;
            e += std::hypot(p[0] - (q[0] + 9), p[1] - (q[1] + 3));
            ++n;
        }
        REQUIRE(n >= 3);
        return e / n;
    };
    prep::PrepOptions o;
    o.input = (d / "frames").string();
    o.masks_dir = (d / "masks").string();
    o.quiet = true;
    o.object_flow = false;  // the registration's own effect (the objects' own flow has its test above)
    o.output = (d / "plain").string();
    o.register_objects = false;
    prep::run_prep(o);
    o.output = (d / "registered").string();
    o.register_objects = true;
    prep::run_prep(o);
    const auto reg = manifest(d / "registered")["priors"]["tracks"]["object_registration"];
    CHECK(reg["on"] == true);
    CHECK(reg["pairs"] == T - 1);
    CHECK(reg["registered"] >= 1);
    CHECK(manifest(d / "plain")["priors"]["tracks"]["object_registration"]["on"] == false);
    CHECK(manifest(d / "plain")["priors"]["tracks"]["object_flow"]["on"] == false);
    const double plain = error_on_disc(d / "plain"), registered = error_on_disc(d / "registered");
    MESSAGE("disc tracks 3 frames on: plain " << plain << " px, registered " << registered << " px");
    CHECK(registered < 0.5);
    CHECK(registered <= plain);
    // The registered translations reach the fit's initialisation through the scene (Scene::object_motion).
    const Scene sc = load_scene((d / "registered").string());
    REQUIRE(sc.object_motion.size() == 1);
    REQUIRE(sc.object_motion[0].size() == (size_t)T - 1);
    int given = 0;
    for (const auto& m : sc.object_motion[0])
        if (m[2] > 0.5f) {
            ++given;
            CHECK(m[0] == doctest::Approx(3.0).epsilon(0.05));
            CHECK(m[1] == doctest::Approx(1.0).epsilon(0.15));
        }
    CHECK(given >= 1);  // reported where the correction was made and the translation carries the mask as the
    CHECK(given <= reg["registered"].get<int>());  // centroids' shift does (docs/prep.md)
    // A malformed entry is named, and the scene is not read.
    auto j = manifest(d / "registered");
    j["priors"]["tracks"]["object_registration"]["motion"][0][1] = "far";
    std::ofstream((d / "registered" / "scene.json").string()) << j.dump();
    try {
        load_scene((d / "registered").string());
        FAIL("a malformed registered motion was read");
    } catch (const InputError& e) {
        CHECK(std::string(e.what()).find("object_registration 'motion' of object 1 at pair 1") != std::string::npos);
    }
    j["priors"]["tracks"]["object_registration"]["motion"] = nlohmann::json::array({nlohmann::json::array()});
    std::ofstream((d / "registered" / "scene.json").string()) << j.dump();
    CHECK_THROWS_AS(load_scene((d / "registered").string()), InputError);
    fs::remove_all(d);
}

TEST_CASE("prep: compute_flow refuses frames below a method's smallest side, in the one message prep and bench use") {
    // DIS and PCAFlow throw OpenCV's own errors below their sides (a cv::Exception, not an InputError).
    for (const auto& [method, side] : {std::pair{prep::FlowMethod::DisFast, 12}, std::pair{prep::FlowMethod::PCAFlow, 64}}) {
        INFO(prep::flow_method_name(method));
        CHECK(prep::flow_min_side(method) == side);
        const cv::Mat a(side - 1, side + 8, CV_8UC3, cv::Scalar(90, 120, 150)), b = a.clone();
        try {
            prep::compute_flow(a, b, method);
            FAIL("no refusal");
        } catch (const InputError& e) {
            const std::string want = "--flow " + prep::flow_method_name(method) + " needs frames of at least " +
                                     std::to_string(side) + "x" + std::to_string(side) + " px (OpenCV's fails below), not " +
                                     std::to_string(side + 8) + "x" + std::to_string(side - 1);
            CHECK(std::string(e.what()) == want);
        }
        cv::Mat c(side, side, CV_8UC3);
        cv::randu(c, 0, 255);
        CHECK(prep::compute_flow(c, c.clone(), method).size() == c.size());
    }
}

TEST_CASE("prep: a flat frame pair gets a zero flow from every method (the feature-based ones asserted in OpenCV)") {
    const cv::Mat a(72, 96, CV_8UC3, cv::Scalar(120, 120, 120)), b = a.clone();
    for (const auto method : prep::all_flow_methods()) {
        INFO(prep::flow_method_name(method));
        cv::Mat f;
        REQUIRE_NOTHROW(f = prep::compute_flow(a, b, method));
        REQUIRE(f.size() == a.size());
        CHECK(cv::norm(f, cv::NORM_INF) < 0.01);
    }
}

TEST_CASE("prep: occlusion-order pairs put the pixels a moving disc covers behind the disc") {
    // A textured disc moving (3, 1) px a frame over a still background, deepflow both ways: the background
    // pixels ahead of the disc are lost at the next frame, the ones behind it uncovered. Pairs sit on frames
    // 1 .. T - 2, no pixel twice in a frame; most put the disc in front, a few (at its blurred edge) both
    // pixels on one side of the mask's outline, hardly any the background in front (measured: 28, 10, 2).
    const int T = 5, W = 96, H = 72;
    std::vector<cv::Mat> grey, ids, fwd, bwd;
    moving_disc(T, W, H, grey, ids);
    for (int t = 0; t + 1 < T; ++t) {
        cv::Mat a, b;
        cv::cvtColor(grey[t], a, cv::COLOR_GRAY2RGB);
        cv::cvtColor(grey[t + 1], b, cv::COLOR_GRAY2RGB);
        fwd.push_back(prep::compute_flow(a, b, prep::FlowMethod::DeepFlow));
        bwd.push_back(prep::compute_flow(b, a, prep::FlowMethod::DeepFlow));
    }
    const auto pairs = prep::occlusion_order_pairs(fwd, bwd);
    int right = 0, wrong = 0, same = 0;
    std::set<std::tuple<int, int, int>> used;
    for (const auto& p : pairs) {
        CHECK(p.t >= 1);
        CHECK(p.t <= T - 2);
        CHECK(used.insert({p.t, p.bx, p.by}).second);
        CHECK(used.insert({p.t, p.fx, p.fy}).second);
        const bool b_on = ids[p.t].at<uint8_t>(p.by, p.bx) != 0, f_on = ids[p.t].at<uint8_t>(p.fy, p.fx) != 0;
        right += f_on && !b_on;
        wrong += b_on && !f_on;
        same += b_on == f_on;
    }
    MESSAGE(pairs.size() << " pairs: disc in front " << right << ", background in front " << wrong << ", one surface " << same);
    CHECK(right >= 20);
    CHECK(wrong * 10 <= right);
    CHECK(same * 2 <= right);
    CHECK(prep::occlusion_order_pairs(fwd, bwd, 3).size() <= 3 * (T - 2));
    // Prep passes its own checks, made with the motion-boundary test: the pairs read the plain test alone.
    std::vector<prep::Consistency> cf, cb;
    prep::ConsistencyParams cp;
    cp.motion_boundary = true;
    for (int t = 0; t + 1 < T; ++t) {
        cf.push_back(prep::forward_backward(fwd[t], bwd[t], cp));
        cb.push_back(prep::forward_backward(bwd[t], fwd[t], cp));
    }
    CHECK(cv::countNonZero(cf[1].occluded != cf[1].fb_occluded) > 0);  // the boundary test did mark more
    const auto again = prep::occlusion_order_pairs(fwd, bwd, cf, cb);
    REQUIRE(again.size() == pairs.size());
    for (size_t i = 0; i < pairs.size(); ++i) {
        CHECK(again[i].t == pairs[i].t);
        CHECK(again[i].bx == pairs[i].bx);
        CHECK(again[i].by == pairs[i].by);
        CHECK(again[i].fx == pairs[i].fx);
        CHECK(again[i].fy == pairs[i].fy);
    }
}
