// Owns: `vgr bench` — benchmarks whose numbers go to docs/RESULTS.md. `vgr bench splat` times the
// splatting engine's forward and backward on a realistic random scene: wall time (median of repeats after
// warm-up) and OpenCL profiling time per kernel, plus the device memory the engine uses per Gaussian.
#include <algorithm>
#include <cmath>
#include <filesystem>
#include <opencv2/core.hpp>
#include <sstream>
#include <chrono>
#include <cstdio>
#include <iostream>
#include <map>
#include <nlohmann/json.hpp>

#include "app/cli_util.hpp"
#include "app/commands.hpp"
#include "io/image_io.hpp"
#include "io/video.hpp"
#include "prep/flow_eval.hpp"
#include "splat/random_gaussians.hpp"
#include "vgr/splat.hpp"

namespace vgr::app {
namespace {

struct SplatBenchOptions {
    std::string device;
    std::string size = "256x256";
    size_t gaussians = 10000;
    int channels = 0, P = 8, L = 8;
    int repeats = 10, warmup = 3;
    uint32_t seed = 1;
    std::string json;
};

struct Stats {
    double min = 0, median = 0, max = 0;
};

Stats stats(std::vector<double> v) {
    Stats s;
    if (v.empty()) return s;
    std::sort(v.begin(), v.end());
    s.min = v.front();
    s.max = v.back();
    const size_t n = v.size();
    s.median = n % 2 ? v[n / 2] : 0.5 * (v[n / 2 - 1] + v[n / 2]);
    return s;
}

nlohmann::json to_json(const Stats& s) { return {{"min", s.min}, {"median", s.median}, {"max", s.max}}; }

int run_splat_bench(const SplatBenchOptions& o) {
    SplatConfig cfg;
    parse_size(o.size, "--size", cfg.width, cfg.height);
    cfg.P = o.P;
    cfg.L = o.L;
    cfg.C = o.channels;
    if (o.gaussians == 0 || o.gaussians > 50'000'000) throw InputError("--gaussians must be in 1..50000000");
    if (o.repeats < 1 || o.warmup < 0) throw InputError("--repeats must be >= 1 and --warmup >= 0");
    RuntimeOptions ro;
    ro.profiling = true;
    Runtime rt(o.device, ro);
    SplatEngine eng(rt, cfg);
    const auto host = random_gaussians(cfg, o.gaussians, o.seed);
    auto params = upload(rt, cfg, host, "bench");
    auto grads = GaussianBuffers::allocate(rt, cfg, o.gaussians, "bench.grad");
    auto g2d = rt.alloc<float>(o.gaussians, "bench.grad2d");
    auto up = RenderGrads::allocate(rt, cfg);
    {  // fixed random upstream gradients
        std::vector<float> v(up.color.size());
        for (size_t i = 0; i < v.size(); ++i) v[i] = (float)((i * 2654435761u) % 1000) / 1000.f - 0.5f;
        rt.write(up.color, v);
        v.resize(up.depth.size());
        rt.write(up.depth, v);
        rt.write(up.alpha, v);
    }
    SplatCamera cam;
    using clock = std::chrono::steady_clock;
    std::vector<double> fwd_ms, bwd_ms, total_ms;
    std::map<std::string, std::vector<double>> kernel_ms;
    std::map<std::string, int> kernel_launches;
    size_t isects = 0;
    for (int it = 0; it < o.warmup + o.repeats; ++it) {
        const float tau = (float)((it % 7) / 6.0);
        rt.finish();
        rt.reset_timings();
        const auto t0 = clock::now();
        eng.forward(params, cam, tau);
        rt.finish();
        const auto t1 = clock::now();
        eng.backward(params, up, grads, g2d);
        rt.finish();
        const auto t2 = clock::now();
        isects = eng.intersections();
        if (it < o.warmup) continue;
        fwd_ms.push_back(std::chrono::duration<double, std::milli>(t1 - t0).count());
        bwd_ms.push_back(std::chrono::duration<double, std::milli>(t2 - t1).count());
        total_ms.push_back(std::chrono::duration<double, std::milli>(t2 - t0).count());
        std::map<std::string, double> per;
        for (const auto& t : rt.kernel_timings()) {
            per[t.name] += t.total_ms;
            kernel_launches[t.name] = t.launches;
        }
        for (const auto& [k, v] : per) kernel_ms[k].push_back(v);
    }
    const auto fs = stats(fwd_ms), bs = stats(bwd_ms), ts = stats(total_ms);
    const long long engine_bytes = eng.scratch_bytes();
    const double per_gauss_engine = (double)engine_bytes / (double)o.gaussians;

    nlohmann::json j;
    j["benchmark"] = "splat";
    j["device"] = rt.device().name;
    j["platform"] = rt.device().platform_name;
    j["driver_version"] = rt.device().driver_version;
    j["width"] = cfg.width;
    j["height"] = cfg.height;
    j["gaussians"] = o.gaussians;
    j["P"] = cfg.P;
    j["L"] = cfg.L;
    j["channels"] = cfg.C;
    j["intersections"] = isects;
    j["backward_batch"] = eng.backward_batch();
    j["repeats"] = o.repeats;
    j["warmup"] = o.warmup;
    j["forward_ms"] = fs.median;
    j["backward_ms"] = bs.median;
    j["total_ms"] = ts.median;
    j["forward_wall_ms"] = to_json(fs);
    j["backward_wall_ms"] = to_json(bs);
    j["total_wall_ms"] = to_json(ts);
    j["kernels"] = nlohmann::json::array();
    for (const auto& [k, v] : kernel_ms) {
        auto s = stats(v);
        j["kernels"].push_back({{"name", k}, {"launches", kernel_launches[k]}, {"median_ms", s.median},
                                {"min_ms", s.min}, {"max_ms", s.max}});
    }
    double kernel_sum = 0;
    for (const auto& [k, v] : kernel_ms) kernel_sum += stats(v).median;
    // Some drivers (rusticl 22.3) return zero profiling timestamps: say so rather than report zeros.
    j["kernel_timing_available"] = kernel_sum > 0;
    j["grad_reduce"] = eng.grad_reduce() == GradReduce::Atomic ? "atomic" : "records";
    j["raster"] = eng.raster_variant() == RasterVariant::Tile ? "tile" : "pixel";
    j["engine_bytes"] = engine_bytes;
    j["engine_bytes_per_gaussian"] = per_gauss_engine;
    // Parameters of one Gaussian; a fit also holds their gradients and two Adam moments (4x).
    const size_t param_floats = 14 + 7 * (size_t)cfg.nb() + (size_t)cfg.C;
    j["parameter_bytes_per_gaussian"] = 4 * param_floats;
    j["training_state_bytes_per_gaussian"] = 16 * param_floats;

    std::printf("splat bench on %s: %dx%d, %zu Gaussians, %zu intersections, P=%d L=%d C=%d\n",
                rt.device().label().c_str(), cfg.width, cfg.height, o.gaussians, isects, cfg.P, cfg.L, cfg.C);
    std::printf("  forward  %8.2f ms (min %.2f, max %.2f)\n", fs.median, fs.min, fs.max);
    std::printf("  backward %8.2f ms (min %.2f, max %.2f)\n", bs.median, bs.min, bs.max);
    std::printf("  total    %8.2f ms\n", ts.median);
    std::printf("  rasterizer %s, gradient reduction %s\n", j["raster"].get<std::string>().c_str(),
                j["grad_reduce"].get<std::string>().c_str());
    if (kernel_sum <= 0) std::printf("  (this driver reports no profiling times; kernel breakdown unavailable)\n");
    for (const auto& k : j["kernels"])
        std::printf("    %-22s %8.3f ms x%d\n", k["name"].get<std::string>().c_str(), k["median_ms"].get<double>(),
                    k["launches"].get<int>());
    std::printf("  engine memory %.1f MiB (%.0f bytes per Gaussian); parameters %zu bytes per Gaussian (x4 with "
                "gradients and Adam moments)\n",
                engine_bytes / 1048576.0, per_gauss_engine, 4 * param_floats);
    if (!o.json.empty()) write_file_atomic(o.json, j.dump(2) + "\n");
    return 0;
}

struct FlowBenchOptions {
    std::string input = "/usr/share/doc/opencv-doc/examples/data/vtest.avi";
    int frame = 0;
    std::string size = "384x288";
    std::string methods = "all";
    int track_frames = 10, grid = 8;
    std::string json;
};

int run_flow_bench(const FlowBenchOptions& o) {
    int W = 0, H = 0;
    parse_size(o.size, "--size", W, H);
    io::Image img;
    if (std::filesystem::is_directory(o.input)) {
        std::vector<std::filesystem::path> files;
        for (const auto& e : std::filesystem::directory_iterator(o.input))
            if (e.is_regular_file()) files.push_back(e.path());
        std::sort(files.begin(), files.end());
        if (files.empty()) throw InputError("folder " + o.input + " holds no images");
        img = io::read_image(files[std::min<size_t>(o.frame, files.size() - 1)].string());
    } else {
        auto frames = io::decode_video(o.input, o.frame, o.frame, 1);
        if (frames.empty()) throw InputError("no frame " + std::to_string(o.frame) + " in " + o.input);
        img = frames[0];
    }
    img = io::resize(img, W, H);
    cv::Mat rgb(H, W, CV_8UC3);
    for (size_t i = 0; i < (size_t)W * H * 3; ++i)
        rgb.data[i] = (uint8_t)std::lround(std::clamp(img.data[i], 0.f, 1.f) * 255.f);
    std::vector<prep::FlowMethod> methods;
    if (o.methods == "all") methods = prep::all_flow_methods();
    else {
        std::stringstream ss(o.methods);
        std::string m;
        while (std::getline(ss, m, ',')) methods.push_back(prep::flow_method_from_name(m));
    }
    nlohmann::json j;
    j["benchmark"] = "flow";
    j["input"] = o.input;
    j["frame"] = o.frame;
    j["width"] = W;
    j["height"] = H;
    j["flow"] = nlohmann::json::array();
    std::printf("optical flow on %s frame %d at %dx%d (synthetic known motion)\n", o.input.c_str(), o.frame, W, H);
    std::printf("  %-16s %-38s %8s %9s %9s\n", "method", "motion", "EPE px", ">3px", "ms");
    for (const auto& s : prep::evaluate_flow(rgb, methods, 7)) {
        std::printf("  %-16s %-38s %8.3f %8.1f%% %9.1f\n", s.method.c_str(), s.motion.c_str(), s.epe,
                    100 * s.outliers, s.ms);
        j["flow"].push_back({{"method", s.method}, {"motion", s.motion}, {"epe", s.epe}, {"outliers_3px", s.outliers}, {"ms", s.ms}});
    }
    j["tracks"] = nlohmann::json::array();
    std::printf("  chained tracks over %d frames, grid %d:\n", o.track_frames, o.grid);
    for (auto m : methods) {
        const auto t = prep::evaluate_tracks(rgb, m, o.track_frames, o.grid, 7);
        std::printf("  %-16s EPE mid %.3f px, last %.3f px, visible at last %.1f%%\n", t.method.c_str(), t.epe_mid,
                    t.epe_last, 100 * t.visible_last);
        j["tracks"].push_back({{"method", t.method}, {"frames", t.frames}, {"epe_mid", t.epe_mid},
                               {"epe_last", t.epe_last}, {"visible_last", t.visible_last}});
    }
    if (!o.json.empty()) write_file_atomic(o.json, j.dump(2) + "\n");
    return 0;
}

}  // namespace

void add_bench_command(CLI::App& app, Action& action) {
    auto* cmd = app.add_subcommand("bench", "Benchmarks (JSON output for comparing devices)");
    cmd->require_subcommand(1);
    static SplatBenchOptions o;
    auto* s = cmd->add_subcommand("splat", "Time the splatting engine's forward and backward passes");
    add_device_option(s, o.device);
    s->add_option("--size", o.size, "Image size WxH")->capture_default_str();
    s->add_option("--gaussians", o.gaussians, "Number of Gaussians")->capture_default_str();
    s->add_option("--channels", o.channels, "Extra channels C")->capture_default_str();
    s->add_option("--P", o.P, "Polynomial degree of the trajectories")->capture_default_str();
    s->add_option("--L", o.L, "Fourier terms of the trajectories")->capture_default_str();
    s->add_option("--repeats", o.repeats, "Timed repetitions")->capture_default_str();
    s->add_option("--warmup", o.warmup, "Untimed warm-up repetitions")->capture_default_str();
    s->add_option("--seed", o.seed, "Scene seed")->capture_default_str();
    s->add_option("--json", o.json, "Write the results as JSON to this file");
    s->callback([&action] { action = [] { return run_splat_bench(o); }; });

    static FlowBenchOptions fo;
    auto* f = cmd->add_subcommand("flow", "Accuracy and speed of the optical-flow methods on known motion");
    f->add_option("--input", fo.input, "Video or image folder to take a real frame from")->capture_default_str();
    f->add_option("--frame", fo.frame, "Frame index")->capture_default_str();
    f->add_option("--size", fo.size, "Working size WxH")->capture_default_str();
    f->add_option("--methods", fo.methods, "Comma-separated methods, or all")->capture_default_str();
    f->add_option("--track-frames", fo.track_frames, "Frames of the synthetic clip for the track test")->capture_default_str();
    f->add_option("--grid", fo.grid, "Track query grid")->capture_default_str();
    f->add_option("--json", fo.json, "Write the results as JSON to this file");
    static std::string flow_device;
    add_device_option(f, flow_device);  // OpenCV's flow runs on the CPU; accepted for a uniform CLI
    f->callback([&action] { action = [] { return run_flow_bench(fo); }; });
}

}  // namespace vgr::app
