// Owns: tests of `vgr eval` and its library call (src/eval/evaluate.hpp): the prior baseline against known
// motion, the whole evaluation of a small fitted synthetic clip (image, labels, tracking in both modes
// with both baselines, mask adherence) and the command's bad input.
#include <cmath>
#include <cstdio>
#include <filesystem>
#include <fstream>

#include <nlohmann/json.hpp>

#include "doctest/doctest.h"
#include "eval/evaluate.hpp"
#include "eval/synth.hpp"
#include "eval/tapvid.hpp"
#include "host/errors.hpp"
#include "prep/prep.hpp"
#include "run_cli.hpp"
#include "scratch_dir.hpp"
#include "synth_fit.hpp"
#include "train/trainer.hpp"

using namespace vgr;
namespace fs = std::filesystem;

TEST_CASE("eval: the prior baseline reads the scene's tracks at queries off their grid") {
    // Prior tracks on a 4 px grid moving by (1.5 t, -0.5 t); a query anywhere between them moves the same way.
    Scene s;
    s.width = 32, s.height = 24, s.frames = 5;
    std::vector<std::array<float, 2>> grid;
    for (int y = 2; y < 24; y += 4)
        for (int x = 2; x < 32; x += 4) grid.push_back({(float)x, (float)y});
    s.track_points = (int)grid.size();
    std::vector<float> tr((size_t)s.frames * grid.size() * 4);
    for (int t = 0; t < s.frames; ++t)
        for (size_t j = 0; j < grid.size(); ++j) {
            float* d = &tr[((size_t)t * grid.size() + j) * 4];
            d[0] = grid[j][0] + 1.5f * (t - 1), d[1] = grid[j][1] - 0.5f * (t - 1);
            d[2] = (j == 9 && t == 4) ? 0.f : 1.f;  // one neighbour hidden at the last frame
            d[3] = 1.f;
        }
    s.tracks[1] = tr;
    eval::TrackSet q;
    q.frames = 5, q.width = 32, q.height = 24;
    q.queries = {1.f, 9.3f, 7.7f, 3.f, 20.f, 11.f};  // frame 3 holds no prior tracks: the nearest (1) is used
    const auto p = eval::prior_track(s, q);
    REQUIRE(p.size() == 2);
    for (size_t n = 0; n < 2; ++n)
        for (int t = 0; t < 5; ++t) {
            const int tq = (int)q.queries[3 * n];
            CHECK(p.xy[2 * (n * 5 + t)] == doctest::Approx(q.queries[3 * n + 1] + 1.5f * (t - tq)).epsilon(1e-5));
            CHECK(p.xy[2 * (n * 5 + t) + 1] == doctest::Approx(q.queries[3 * n + 2] - 0.5f * (t - tq)).epsilon(1e-5));
        }
    CHECK(p.occluded[0 * 5 + 4] == 0);  // one of four neighbours hidden: not most of the weight
    for (int t = 0; t < 5; ++t) CHECK(p.occluded[1 * 5 + t] == 0);
    // Pushed out of the image: occluded there.
    q.queries = {1.f, 30.f, 12.f};
    const auto out = eval::prior_track(s, q);
    CHECK(out.occluded[0] == 0);  // x = 28.5
    CHECK(out.occluded[2] == 1);  // x = 31.5: past the last pixel's edge
    CHECK(out.occluded[4] == 1);
}

TEST_CASE("eval: a small fitted synthetic clip is scored end to end, bad input gets one line") {
    auto d = test::scratch_dir("eval-e2e");
    eval::SynthOptions so;
    so.name = "layers", so.width = 64, so.height = 48, so.frames = 8, so.seed = 4;
    TrainConfig c = test::small_fit_config(300);
    c.lr_attr = 1e-2f;  // labels start at 0: at the default 1e-3, 300 steps cannot bring them past 0.5
    test::synth_prep_fit(d, so, c);

    int code = 0;
    const std::string out = test::run_cli("eval " + (d / "fit").string() + " --baseline lk,prior --json " + (d / "e.json").string() + " -q", &code);
    INFO(out);
    REQUIRE(code == 0);
    std::ifstream in(d / "e.json");
    const auto j = nlohmann::json::parse(in);
    CHECK(j.at("image").at("per_frame").size() == 8);
    CHECK(j.at("image").at("psnr").get<double>() > 20);
    CHECK(j.at("labels").at("per_object").size() == 3);
    CHECK(j.at("labels").at("iou").get<double>() > 0.3);
    for (const char* mode : {"first", "strided"})
        for (const char* who : {"model", "lk", "prior"}) {
            INFO(mode << " " << who);
            const auto& m = j.at("tracking").at(mode).at(who);
            for (const char* k : {"aj", "delta_avg", "oa"}) {
                CHECK(m.at(k).get<double>() > 0.2);
                CHECK(m.at(k).get<double>() <= 1.0);
            }
            CHECK(m.at("scored").get<int>() > 100);
        }
    // The read-out of the fitted model is far better than tracks that stay where they were queried.
    {
        const auto gt = eval::read_tracks_npz((d / "syn" / "gt_tracks.npz").string()).scaled(64, 48);
        const auto q = eval::tapvid_queries(gt, eval::QueryMode::First);
        eval::TrackSet still = q;
        for (size_t n = 0; n < q.size(); ++n)
            for (int t = 0; t < q.frames; ++t) {
                still.xy[2 * (n * q.frames + t)] = q.queries[3 * n + 1];
                still.xy[2 * (n * q.frames + t) + 1] = q.queries[3 * n + 2];
                still.occluded[n * q.frames + t] = 0;
            }
        const double still_aj = eval::tapvid_metrics(q, still, eval::QueryMode::First).aj;
        MESSAGE("AJ first: model " << j["tracking"]["first"]["model"]["aj"] << ", LK " << j["tracking"]["first"]["lk"]["aj"]
                                   << ", prior " << j["tracking"]["first"]["prior"]["aj"] << ", still points " << still_aj);
        CHECK(j["tracking"]["first"]["model"]["aj"].get<double>() > still_aj + 0.1);
    }
    CHECK(j.at("mask_adherence").at("model").get<double>() > 0.5);

    auto refused = [&](const std::string& args, const std::string& needle) { test::check_refused(args, needle, d / "bad.json"); };
    const std::string fitdir = (d / "fit").string(), js = " --json " + (d / "bad.json").string();
    refused("eval " + fitdir + " --baseline sift" + js, "sift");
    refused("eval " + fitdir + " --gt-tracks " + (d / "none.npz").string() + js, "none.npz");
    refused("eval " + (d / "nothing").string() + js, "nothing");
    refused("eval " + fitdir + " --scene " + (d / "syn").string() + js, "scene.json");
}
