// Owns: the tests of the benchmarks and of what they made measurable — the compact frame targets against a
// CPU reference (8-bit frames, one-hot labels, 16-bit features sampled bilinearly), that a training step in
// steady state makes no blocking host call (also on an ARAP rebuild step), the power-law and straight-line
// fits, the side-by-side table, and `vgr bench step|fps|sweep|--compare` end to end with their refusals,
// also on a real workload (a prepared scene and the model fitted to it).
#include <algorithm>
#include <cmath>
#include <cstdint>
#include <filesystem>
#include <fstream>
#include <random>
#include <set>

#include <nlohmann/json.hpp>

#include "bench/bench_util.hpp"
#include "bench/step_bench.hpp"
#include "bench/sweep.hpp"
#include "doctest/doctest.h"
#include "run_cli.hpp"
#include "scratch_dir.hpp"
#include "synth_fit.hpp"
#include "test_devices.hpp"
#include "train/fit_state.hpp"
#include "train/init.hpp"
#include "train/targets.hpp"
#include "splat/random_gaussians.hpp"
#include "host/errors.hpp"

namespace fs = std::filesystem;
using namespace vgr;
using vgr::test::for_each_device;

namespace {

nlohmann::json read_json(const fs::path& p) {
    std::ifstream in(p);
    return nlohmann::json::parse(in);
}

}  // namespace

TEST_CASE("targets: half floats round to nearest even and keep inf, NaN and subnormals") {
    CHECK(float_to_half(1.0f) == 0x3c00);
    CHECK(float_to_half(-2.0f) == 0xc000);
    CHECK(float_to_half(65504.f) == 0x7bff);
    CHECK(float_to_half(65520.f) == 0x7c00);  // rounds past the largest half
    CHECK(float_to_half(INFINITY) == 0x7c00);
    CHECK((float_to_half(NAN) & 0x7c00) == 0x7c00);
    CHECK((float_to_half(NAN) & 0x3ff) != 0);
    CHECK(float_to_half(std::ldexp(1.f, -24)) == 0x0001);  // smallest subnormal
    CHECK(float_to_half(std::ldexp(1.f, -26)) == 0x0000);  // a quarter of it rounds to zero
    CHECK(float_to_half(1.f + std::ldexp(1.f, -11)) == 0x3c00);                 // tie, even stays
    CHECK(float_to_half(1.f + 3 * std::ldexp(1.f, -11)) == 0x3c02);             // tie, odd rounds up
    CHECK(float_to_half(1.f + std::ldexp(1.f, -11) + std::ldexp(1.f, -20)) == 0x3c01);  // above the tie
    std::mt19937 rng(3);
    std::uniform_real_distribution<float> u(-1000.f, 1000.f);
    for (int i = 0; i < 2000; ++i) {
        const float f = u(rng);
        const float back = half_to_float(float_to_half(f));
        CHECK(std::fabs(back - f) <= std::fabs(f) * std::ldexp(1.f, -11) + 1e-7f);
        CHECK(float_to_half(back) == float_to_half(f));
    }
}

TEST_CASE("targets: compact frames, labels and features expand as their CPU reference on every device") {
    Scene s;
    s.width = 13, s.height = 7, s.frames = 2;
    const size_t hw = (size_t)s.width * s.height;
    std::mt19937 rng(5);
    std::uniform_real_distribution<float> u(0.f, 1.f);
    s.objects = 3;
    s.feature_channels = 2;
    s.feature_width = 5, s.feature_height = 3;
    for (int t = 0; t < s.frames; ++t) {
        std::vector<float> im(3 * hw);
        for (auto& v : im) v = u(rng);
        s.images.push_back(im);
        std::vector<uint8_t> ids(hw);
        for (auto& v : ids) v = (uint8_t)(rng() % 4);
        s.label_ids.push_back(ids);
        std::vector<float> f((size_t)2 * 15);
        for (auto& v : f) v = 4 * u(rng) - 2;
        s.features.push_back(f);
    }
    for_each_device([&](Runtime& rt) {
        FrameTargets tg(rt, s, s.objects, true);
        for (int t : {1, 0, 1}) {
            const auto fr = rt.read(tg.frame(t));
            for (size_t i = 0; i < 3 * hw; ++i)
                REQUIRE(fr[i] == (float)std::lround(s.images[t][i] * 255.f) / 255.f);
            const auto lab = rt.read(tg.labels(t));
            for (int k = 0; k < 3; ++k)
                for (size_t p = 0; p < hw; ++p) REQUIRE(lab[k * hw + p] == (s.label_ids[t][p] == k + 1 ? 1.f : 0.f));
            const auto feat = rt.read(tg.features(t));
            double worst = 0;
            for (int d = 0; d < 2; ++d)
                for (int y = 0; y < s.height; ++y)
                    for (int x = 0; x < s.width; ++x) {
                        // pixel centres aligned: x_f = (x + 0.5) fw / W - 0.5, clamped to the map
                        const double sx = std::clamp((x + 0.5) * 5 / 13.0 - 0.5, 0.0, 4.0);
                        const double sy = std::clamp((y + 0.5) * 3 / 7.0 - 0.5, 0.0, 2.0);
                        const int x0 = (int)sx, y0 = (int)sy, x1 = std::min(x0 + 1, 4), y1 = std::min(y0 + 1, 2);
                        const double ax = sx - x0, ay = sy - y0;
                        auto at = [&](int yy, int xx) { return (double)half_to_float(float_to_half(s.features[t][(d * 3 + yy) * 5 + xx])); };
                        const double want = (1 - ay) * ((1 - ax) * at(y0, x0) + ax * at(y0, x1)) +
                                            ay * ((1 - ax) * at(y1, x0) + ax * at(y1, x1));
                        worst = std::max(worst, std::abs(feat[(d * hw) + y * s.width + x] - want));
                    }
            CHECK(worst < 1e-5);
        }
        CHECK(tg.resident_bytes() == (long long)(2 * (3 * hw + hw + 2 * 2 * 15)));
    });
}

TEST_CASE("bench: a training step in steady state makes no blocking host call, also when ARAP rebuilds") {
    bench::StepWorkload w;
    w.width = 48, w.height = 32, w.gaussians = 400, w.frames = 4, w.features = 2;
    const Scene scene = bench::synthetic_scene(w);
    REQUIRE(scene.has_tracks());
    const TrainConfig cfg = bench::bench_train_config(w);
    for_each_device([&](Runtime& rt) {
        const HostModel m = initialise_model(rt, scene, cfg);
        FitState st(rt, scene, cfg, m);
        std::mt19937 rng(1);
        std::vector<int> order;
        for (int it = 0; it < 3; ++it) st.step(it, rng, order);  // warm-up sizes the buffers
        const long long before = rt.host_waits();
        for (int it = 3; it < 6; ++it) st.step(it, rng, order);
        CHECK(rt.host_waits() == before);
        REQUIRE(cfg.arap_every == 100);
        st.step(100, rng, order);  // rebuilds the ARAP neighbours
        CHECK(rt.host_waits() == before);
        rt.finish();
        CHECK(rt.host_waits() == before + 1);  // the counter counts
    });
}

TEST_CASE("bench: power laws, straight lines and the side-by-side table") {
    const auto [b, a] = bench::power_law({10, 100, 1000}, {3 * std::pow(10, 1.5), 3 * std::pow(100, 1.5), 3 * std::pow(1000, 1.5)});
    CHECK(b == doctest::Approx(1.5));
    CHECK(a == doctest::Approx(3));
    const auto [s, c] = bench::straight_line({1, 2, 3, 4}, {7, 9, 11, 13});
    CHECK(s == doctest::Approx(2));
    CHECK(c == doctest::Approx(5));
    nlohmann::json x = {{"benchmark", "step"}, {"step_ms", 10.0}, {"stages", {{{"stage", "render"}, {"wall_ms", {{"median", 4.0}}}}}}};
    nlohmann::json y = {{"benchmark", "step"}, {"step_ms", 5.0}, {"stages", {{{"stage", "render"}, {"wall_ms", {{"median", 1.0}}}}}}};
    const auto leaves = bench::numeric_leaves(x);
    REQUIRE(leaves.size() == 2);
    CHECK(std::count_if(leaves.begin(), leaves.end(), [](const auto& l) {
              return l.first == "stages[render].wall_ms.median" && l.second == 4.0;
          }) == 1);
    const std::string t = bench::side_by_side({x, y}, {"a", "b"}, true);
    INFO(t);
    CHECK(t.find("ratio") != std::string::npos);
    CHECK(t.find("0.5") != std::string::npos);   // step_ms 5 / 10
    CHECK(t.find("0.25") != std::string::npos);  // render 1 / 4
}

TEST_CASE("bench: step, fps, sweep and --compare end to end, and their refusals") {
    const auto dir = test::scratch_dir("bench");
    const auto a = dir / "a.json", b = dir / "b.json", f = dir / "fps.json", sw = dir / "sweep.json", png = dir / "sweep.png";
    int code = 0;
    const std::string small = " --size 40x32 --frames 3 --repeats 2 --warmup 1 ";
    auto out = test::run_cli("bench step" + small + "--gaussians 300 --json " + a.string(), &code);
    INFO(out);
    REQUIRE(code == 0);
    const auto j = read_json(a);
    CHECK(j["benchmark"] == "step");
    CHECK(j["step_ms"].get<double>() > 0);
    CHECK(j["host_waits_per_step"].get<double>() == 0);
    CHECK(j["device_bytes_per_gaussian"].get<double>() > 0);
    CHECK(j["record_groups"].get<int>() == 1);  // a small render's records fit one buffer
    CHECK(j["max_alloc_bytes"].get<unsigned long long>() > 0);
    std::set<std::string> stages;
    for (const auto& s : j["stages"]) stages.insert(s["stage"].get<std::string>());
    for (const char* s : {"render", "render_backward", "image_loss", "flow_loss", "arap", "adam", "gauss_flow_loss", "gauss_mask_loss"})
        CHECK(stages.count(s) == 1);
    CHECK(!j["kernels"].empty());
    CHECK(j["config"].empty());
    CHECK(j["terms"]["arap"] == true);
    const auto cfg = dir / "cfg.json", bad_cfg = dir / "bad_cfg.json";
    {
        std::ofstream(cfg) << R"({"use_arap": false, "labels_attached": false})";
        std::ofstream(bad_cfg) << R"({"use_arap": 3})";
        std::ofstream(dir / "list_cfg.json") << "[]";
    }
    out = test::run_cli("bench step" + small + "--gaussians 600 --no-stages --config " + cfg.string() + " --json " + b.string(), &code);
    REQUIRE(code == 0);
    CHECK(read_json(b)["stages"].empty());
    CHECK(read_json(b)["config"]["use_arap"] == false);
    CHECK(read_json(b)["terms"]["arap"] == false);  // the options reach the step
    out = test::run_cli("bench --compare " + a.string() + " " + b.string(), &code);
    CHECK(code == 0);
    CHECK(out.find("step_ms") != std::string::npos);
    CHECK(out.find("ratio") != std::string::npos);
    out = test::run_cli("bench fps --size 40x32 --gaussians 300 --repeats 2 --json " + f.string(), &code);
    REQUIRE(code == 0);
    CHECK(read_json(f)["fps"].get<double>() > 0);
    out = test::run_cli("bench sweep --gaussians-list 200,400 --gaussians-size 32x32 --sizes 24x24,48x32 "
                        "--sizes-gaussians 200 --frames 2 --repeats 1 --warmup 1 --plot " + png.string() + " --json " +
                            sw.string(), &code);
    INFO(out);
    REQUIRE(code == 0);
    const auto s = read_json(sw);
    CHECK(s["gaussians_series"].size() == 2);
    CHECK(s["sizes_series"].size() == 2);
    CHECK(std::isfinite(s["exponent_gaussians"].get<double>()));
    CHECK(fs::file_size(png) > 1000);

    const auto none = dir / "none.json";
    test::check_refused("bench step --gaussians 0 --json " + none.string(), "--gaussians", none);
    test::check_refused("bench step --size 0x5 --json " + none.string(), "--size", none);
    test::check_refused("bench step --frames 1 --json " + none.string(), "--frames", none);
    test::check_refused("bench fps --repeats 0 --json " + none.string(), "--repeats", none);
    test::check_refused("bench step --devices 9:9 --json " + none.string(), "9:9", none);
    test::check_refused("bench step --config " + bad_cfg.string() + " --json " + none.string(), "use_arap", none);
    test::check_refused("bench step --config " + (dir / "list_cfg.json").string() + " --json " + none.string(), "JSON object", none);
    test::check_refused("bench step --config " + (dir / "missing_cfg.json").string() + " --json " + none.string(), "cannot read", none);
    test::check_refused("bench sweep --gaussians-list 10,abc --json " + none.string(), "--gaussians-list", none);
    test::check_refused("bench sweep --gaussians-list 100 --json " + none.string(), "two points", none);
    test::check_refused("bench --compare " + a.string() + " " + f.string(), "'step' result", none);
    test::check_refused("bench --compare " + a.string() + " " + (dir / "missing.json").string(), "cannot open", none);
    test::check_refused("bench", "name a benchmark", none);
    fs::remove_all(dir);
}

TEST_CASE("bench: step on a prepared scene and the model fitted to it, with the fit's options") {
    const auto d = test::scratch_dir("bench-real");
    eval::SynthOptions so;
    so.name = "layers", so.width = 48, so.height = 32, so.frames = 4, so.seed = 2;
    TrainConfig c = test::small_fit_config(20);  // P = L = 2: the bench must take them from the model
    c.init_gaussians = 700;
    test::synth_prep_fit(d, so, c);
    const size_t fitted = (size_t)read_json(d / "fit" / "summary.json")["gaussians"].get<long long>();
    int code = 0;
    const std::string scene = (d / "scene").string(), fit = (d / "fit").string();
    auto out = test::run_cli("bench step --scene " + scene + " --model " + fit + " --repeats 2 --warmup 1 --no-stages --json " +
                                 (d / "m.json").string(), &code);
    INFO(out);
    REQUIRE(code == 0);
    const auto j = read_json(d / "m.json");
    CHECK(j["width"] == 48);
    CHECK(j["frames"] == 4);
    CHECK(j["gaussians"].get<size_t>() == fitted);
    CHECK(j["P"] == 2);
    CHECK(j["labels"].get<int>() > 0);
    CHECK(j["model"] == fit);
    CHECK(j["step_ms"].get<double>() > 0);
    // No model: the one a fit of the scene starts from (at most --config's init_gaussians).
    {
        std::ofstream(d / "init.json") << R"({"init_gaussians": 900})";
    }
    out = test::run_cli("bench step --scene " + scene + " --config " + (d / "init.json").string() +
                            " --repeats 1 --warmup 1 --no-stages --json " + (d / "i.json").string(), &code);
    REQUIRE(code == 0);
    CHECK(read_json(d / "i.json")["gaussians"].get<size_t>() > 0);
    CHECK(read_json(d / "i.json")["gaussians"].get<size_t>() <= 900);
    CHECK(read_json(d / "i.json")["model"] == "initialised");

    const auto none = d / "none.json";
    test::check_refused("bench step --model " + fit + " --json " + none.string(), "--scene", none);
    test::check_refused("bench step --scene " + (d / "missing").string() + " --json " + none.string(), "missing", none);
    test::check_refused("bench step --scene " + scene + " --model " + scene + " --json " + none.string(), "no model", none);
    {  // a model of another scene (another size)
        eval::SynthOptions o2 = so;
        o2.width = 40;
        test::synth_prep_fit(d / "other", o2, c);
    }
    test::check_refused("bench step --scene " + scene + " --model " + (d / "other" / "fit").string() + " --json " + none.string(),
                        "was not fitted to", none);
    fs::remove_all(d);
}

TEST_CASE("bench: a render whose per-entry or per-Gaussian buffers pass the device's largest allocation is refused saying what to change") {
    for (auto info : test::test_devices()) {
        info.max_alloc_bytes = 1024 * 1024;  // as a small GPU would report it, scaled down
        Runtime rt(info);
        SplatConfig sc;
        sc.width = 128, sc.height = 128, sc.C = 3, sc.P = 0, sc.L = 0;  // no trajectory arrays
        sc.grad_reduce = GradReduce::Records;
        SplatEngine eng(rt, sc);
        // A render of n random Gaussians is refused with a message holding every one of `needles`.
        auto refused = [&](SplatEngine& e, size_t n, std::initializer_list<const char*> needles) {
            const auto host = random_gaussians(sc, n, 3);
            auto params = upload(rt, sc, host, "g" + std::to_string(n));
            try {
                e.forward(params, SplatCamera{}, 0.f);
                FAIL("the render was allowed");
            } catch (const LaunchError& err) {
                const std::string m = err.what();
                INFO(m);
                for (const char* needle : needles) CHECK(m.find(needle) != std::string::npos);
            }
        };
        // 12,000 Gaussians: their rows fit, their entries' gradient records (and the tile rasterizers' entry
        // rows) do not.
        refused(eng, 12000, {"intersections", "exceed the largest allocation", "fewer Gaussians"});
        // 20,000: the per-Gaussian rows already do not fit.
        SplatEngine eng2(rt, sc);
        refused(eng2, 20000, {"largest allocation", "fewer Gaussians"});
        // Within the limit it renders (2000 Gaussians: a few thousand intersections).
        const auto few = random_gaussians(sc, 2000, 3);
        auto p2 = upload(rt, sc, few, "g2");
        CHECK_NOTHROW(eng.forward(p2, SplatCamera{}, 0.f));
    }
}
