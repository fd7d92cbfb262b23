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
#include <fstream>
#include <functional>
#include <nlohmann/json.hpp>

#include "app/cli_util.hpp"
#include "app/commands.hpp"
#include "bench/bench_util.hpp"
#include "bench/step_bench.hpp"
#include "bench/sweep.hpp"
#include "io/image_io.hpp"
#include "io/video.hpp"
#include "prep/flow.hpp"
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

using bench::Stats;
using bench::stats;
using bench::to_json;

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
    const size_t param_floats = 14 + 3 * (size_t)cfg.nb() + 4 * (size_t)cfg.nb_rot() + (size_t)cfg.C;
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
    std::string skipped;  // with "all": the methods that cannot take this size (prep::flow_min_side)
    nlohmann::json skipped_names = nlohmann::json::array();
    if (o.methods == "all") {
        for (const auto m : prep::all_flow_methods()) {
            const int side = prep::flow_min_side(m);
            if (std::min(W, H) >= side) methods.push_back(m);
            else {
                skipped += (skipped.empty() ? "" : ", ") + prep::flow_method_name(m) + " (needs " + std::to_string(side) + "x" +
                           std::to_string(side) + ")";
                skipped_names.push_back(prep::flow_method_name(m));
            }
        }
    } else {
        std::stringstream ss(o.methods);
        std::string m;
        while (std::getline(ss, m, ',')) methods.push_back(prep::flow_method_from_name(m));
        for (const auto f : methods) prep::require_flow_size(f, W, H, "--methods", ": give a larger --size");
    }
    nlohmann::json j;
    j["benchmark"] = "flow";
    j["input"] = o.input;
    j["frame"] = o.frame;
    j["width"] = W;
    j["height"] = H;
    j["flow"] = nlohmann::json::array();
    j["skipped"] = skipped_names;
    std::printf("optical flow on %s frame %d at %dx%d (synthetic known motion)\n", o.input.c_str(), o.frame, W, H);
    if (!skipped.empty()) std::printf("  skipped at this size: %s\n", skipped.c_str());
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

// --devices all|LIST: the selectors to run on ("" = the one --device chooses).
std::vector<std::string> device_selectors(const std::string& devices, const std::string& device) {
    if (devices.empty()) return {device.empty() ? default_device_selector() : device};
    std::vector<std::string> out;
    if (devices == "all") {
        const auto all = enumerate_devices();
        if (all.empty()) throw InputError("--devices all: no OpenCL device found");
        for (const auto& d : all) out.push_back(std::to_string(d.platform_index) + ":" + std::to_string(d.device_index));
        return out;
    }
    std::stringstream ss(devices);
    std::string s;
    while (std::getline(ss, s, ','))
        if (!s.empty()) out.push_back(s);
    if (out.empty()) throw InputError("--devices: give 'all' or a comma-separated list of devices");
    for (const auto& sel : out) (void)select_device(sel);  // unknown devices fail before any work
    return out;
}

struct WorkloadOptions {
    std::string device, devices, size, json;
    bench::StepWorkload w;
};

void add_workload_options(CLI::App* c, WorkloadOptions& o, bool training) {
    add_device_option(c, o.device);
    c->add_option("--devices", o.devices, "Run on each of these devices: all, or a comma-separated list (P:D, cpu, gpu, pocl, ...)");
    c->add_option("--size", o.size, "Image size WxH")->capture_default_str();
    c->add_option("--gaussians", o.w.gaussians, "Number of Gaussians")->capture_default_str();
    c->add_option("--frames", o.w.frames, "Frames of the synthetic clip")->capture_default_str();
    if (training) {
        c->add_option("--features", o.w.features, "Feature channels D of the scene")->capture_default_str();
        c->add_flag("!--no-depth", o.w.depth, "No depth prior");
        c->add_option("--grid", o.w.grid, "Track query points every N pixels")->capture_default_str();
        c->add_option("--query-every", o.w.query_every, "Tracks from every k-th frame (default: as vgr prep)");
    }
    c->add_option("--repeats", o.w.repeats, "Timed repetitions")->capture_default_str();
    c->add_option("--warmup", o.w.warmup, "Untimed warm-up repetitions")->capture_default_str();
    c->add_option("--seed", o.w.seed, "Scene seed")->capture_default_str();
    c->add_option("--json", o.json, "Write the results as JSON to this file");
}

// Runs `one` on every selected device; one device: its JSON, several: {"benchmark", "results": [...]} and a
// side-by-side table.
int run_on_devices(const WorkloadOptions& o, const std::string& name,
                   const std::function<nlohmann::json(const std::string&)>& one,
                   const std::function<void(const nlohmann::json&)>& print) {
    const auto selectors = device_selectors(o.devices, o.device);
    std::vector<nlohmann::json> results;
    std::vector<std::string> labels;
    for (const auto& sel : selectors) {
        results.push_back(one(sel));
        labels.push_back(results.back()["device"].value("label", sel));
        print(results.back());
    }
    nlohmann::json out = results.front();
    if (results.size() > 1) {
        out = {{"benchmark", name}, {"results", results}};
        std::printf("\n%s", bench::side_by_side(results, labels, false).c_str());
    }
    if (!o.json.empty()) write_file_atomic(o.json, out.dump(2) + "\n");
    return 0;
}

void print_step(const nlohmann::json& j) {
    std::printf("step bench on %s: %dx%d, %zu Gaussians, %d frames, %d track points/frame, features %d\n",
                j["device"]["label"].get<std::string>().c_str(), j["width"].get<int>(), j["height"].get<int>(),
                j["gaussians"].get<size_t>(), j["frames"].get<int>(), j["track_points"].get<int>(), j["features"].get<int>());
    if (j.contains("scene"))
        std::printf("  scene %s, model %s\n", j["scene"].get<std::string>().c_str(), j["model"].get<std::string>().c_str());
    const auto& s = j["step_wall_ms"];
    std::printf("  step     %8.2f ms (min %.2f, max %.2f), %.1f steps/s; kernels %.2f ms; host waits per step %.1f\n",
                j["step_ms"].get<double>(), s["min"].get<double>(), s["max"].get<double>(), j["steps_per_s"].get<double>(),
                j["kernel_ms"].get<double>(), j["host_waits_per_step"].get<double>());
    std::printf("  densify  %8.2f ms (%zu -> %zu Gaussians), setup %.0f ms (kernel builds: %d from source, %d from disk)\n",
                j["densify_ms"].get<double>(), j["gaussians"].get<size_t>(), j["gaussians_after_densify"].get<size_t>(),
                j["setup_ms"].get<double>(), j["kernel_builds"]["source"].get<int>(), j["kernel_builds"]["disk"].get<int>());
    std::printf("  device memory %.1f MiB (%.0f bytes per Gaussian)\n", j["device_bytes"].get<double>() / 1048576.0,
                j["device_bytes_per_gaussian"].get<double>());
    if (!j["stages"].empty()) {
        std::printf("  %-18s %10s %10s\n", "stage", "wall ms", "kernel ms");
        for (const auto& st : j["stages"])
            std::printf("  %-18s %10.3f %10.3f\n", st["stage"].get<std::string>().c_str(),
                        st["wall_ms"]["median"].get<double>(), st["kernel_ms"].get<double>());
    }
    if (!j["kernel_timing_available"].get<bool>())
        std::printf("  (this driver reports no profiling times; kernel breakdown unavailable)\n");
    else
        for (const auto& k : j["kernels"])
            std::printf("    %-16s %-24s %8.3f ms x%d\n", k["stage"].get<std::string>().c_str(),
                        k["name"].get<std::string>().c_str(), k["median_ms"].get<double>(), k["launches"].get<int>());
}

void print_fps(const nlohmann::json& j) {
    std::printf("render bench on %s: %dx%d, %zu Gaussians, %zu intersections: %.1f frames/s (%.1f with read-back)\n",
                j["device"]["label"].get<std::string>().c_str(), j["width"].get<int>(), j["height"].get<int>(),
                j["gaussians"].get<size_t>(), j["intersections"].get<size_t>(), j["fps"].get<double>(),
                j["fps_with_readback"].get<double>());
}

nlohmann::json read_result(const std::string& path) {
    std::ifstream in(path);
    if (!in) throw InputError("--compare: cannot open " + path);
    try {
        return nlohmann::json::parse(in);
    } catch (const std::exception&) {
        throw InputError("--compare: " + path + " is not JSON");
    }
}

int run_compare(const std::vector<std::string>& files) {
    if (files.size() < 2) throw InputError("--compare needs two result files (A.json B.json)");
    std::vector<nlohmann::json> results;
    std::vector<std::string> labels;
    for (const auto& f : files) {
        results.push_back(read_result(f));
        if (!results.back().is_object() || !results.back().contains("benchmark"))
            throw InputError("--compare: " + f + " is not a vgr bench result (no \"benchmark\" key)");
        labels.push_back(std::filesystem::path(f).filename().string());
    }
    for (size_t i = 1; i < results.size(); ++i)
        if (results[i]["benchmark"] != results[0]["benchmark"])
            throw InputError("--compare: " + files[0] + " is a '" + results[0]["benchmark"].get<std::string>() +
                             "' result, " + files[i] + " a '" + results[i]["benchmark"].get<std::string>() + "' one");
    std::printf("%s", bench::side_by_side(results, labels, true).c_str());
    return 0;
}

}  // namespace

void add_bench_command(CLI::App& app, Action& action) {
    auto* cmd = app.add_subcommand("bench", "Benchmarks (JSON output for comparing devices)");
    cmd->require_subcommand(0, 1);
    static std::vector<std::string> compare;
    cmd->add_option("--compare", compare, "Print two (or more) result files side by side with the ratio B/A")
        ->expected(2, 16);
    cmd->callback([&action, cmd] {
        // Errors go through the action, so that main reports them as every other one.
        if (!compare.empty()) {
            if (!cmd->get_subcommands().empty())
                action = [] () -> int { throw InputError("bench: --compare takes no benchmark name"); };
            else action = [] { return run_compare(compare); };
        } else if (cmd->get_subcommands().empty())
            action = [] () -> int {
                throw InputError("bench: name a benchmark (step, fps, sweep, splat, flow) or --compare A.json B.json");
            };
    });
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

    static WorkloadOptions so;
    so.size = "256x256";
    auto* st = cmd->add_subcommand("step", "Time one full training step (render, every loss, backward, ARAP, Adam)");
    add_workload_options(st, so, true);
    static bool no_stages = false;
    st->add_flag("--no-stages", no_stages, "Skip the second run that times each stage");
    static std::string step_config;
    st->add_option("--config", step_config, "JSON file of fit options over the bench's (names as in docs/training.md)");
    st->add_option("--scene", so.w.scene_dir, "A scene folder of vgr prep instead of the synthetic clip (--size, --frames, --features, --grid unused)");
    st->add_option("--model", so.w.model_dir, "With --scene: a model fitted to it (default: the model a fit of the scene starts from)");
    st->callback([&action] {
        action = [] {
            parse_size(so.size, "--size", so.w.width, so.w.height);
            if (!step_config.empty()) {
                so.w.config = read_json_file(step_config, "--config");
                (void)bench::bench_train_config(so.w);  // a bad option fails here, before any device work
            }
            bench::check_workload(so.w);
            return run_on_devices(so, "step", [](const std::string& d) { return bench::bench_step(d, so.w, !no_stages); },
                                  print_step);
        };
    });

    static WorkloadOptions po;
    po.size = "854x480";
    po.w.gaussians = 100000;
    po.w.repeats = 20;
    auto* fp = cmd->add_subcommand("fps", "Rendering frames per second");
    add_workload_options(fp, po, false);
    fp->callback([&action] {
        action = [] {
            parse_size(po.size, "--size", po.w.width, po.w.height);
            bench::check_workload(po.w);
            return run_on_devices(po, "fps", [](const std::string& d) { return bench::bench_fps(d, po.w); }, print_fps);
        };
    });

    static WorkloadOptions wo;
    static bench::SweepOptions sw;
    static std::string sw_gaussians, sw_sizes, sw_at, plot;
    wo.w.repeats = 3;
    wo.w.warmup = 1;
    wo.w.frames = 4;
    auto* sp = cmd->add_subcommand("sweep", "Full-step cost against Gaussians (10k-1M) and size (128x128-1920x1080), fitted exponents, a plot");
    add_device_option(sp, wo.device);
    sp->add_option("--devices", wo.devices, "Run on each of these devices: all, or a comma-separated list");
    sp->add_option("--gaussians-list", sw_gaussians, "Gaussian counts of the first series (comma-separated)")
        ->default_str("10000,30000,100000,300000,1000000");
    sp->add_option("--gaussians-size", sw_at, "Image size of the first series")->default_str("256x256");
    sp->add_option("--sizes", sw_sizes, "Sizes of the second series (comma-separated WxH)")
        ->default_str("128x128,256x256,512x512,1280x720,1920x1080");
    sp->add_option("--sizes-gaussians", sw.sizes_gaussians, "Gaussians of the second series")->capture_default_str();
    sp->add_option("--frames", wo.w.frames, "Frames of the synthetic clip")->capture_default_str();
    sp->add_option("--repeats", wo.w.repeats, "Timed steps per point")->capture_default_str();
    sp->add_option("--warmup", wo.w.warmup, "Untimed steps per point")->capture_default_str();
    sp->add_option("--plot", plot, "Write a PNG plot of both series");
    sp->add_option("--json", wo.json, "Write the results as JSON to this file");
    sp->callback([&action] {
        action = [] {
            if (!sw_gaussians.empty()) {
                sw.gaussians.clear();
                std::stringstream ss(sw_gaussians);
                std::string v;
                while (std::getline(ss, v, ',')) sw.gaussians.push_back((size_t)parse_count(v, "--gaussians-list"));
            }
            if (!sw_at.empty()) parse_size(sw_at, "--gaussians-size", sw.gaussians_width, sw.gaussians_height);
            if (!sw_sizes.empty()) {
                sw.sizes.clear();
                std::stringstream ss(sw_sizes);
                std::string v;
                while (std::getline(ss, v, ',')) {
                    int w = 0, h = 0;
                    parse_size(v, "--sizes", w, h);
                    sw.sizes.emplace_back(w, h);
                }
            }
            sw.base = wo.w;
            sw.base.gaussians = sw.sizes_gaussians;
            bench::check_workload(sw.base);
            const auto sels = device_selectors(wo.devices, wo.device);
            std::vector<nlohmann::json> results;
            std::vector<std::string> labels;
            for (size_t i = 0; i < sels.size(); ++i) {
                bench::SweepOptions one = sw;
                if (!plot.empty())
                    one.plot = sels.size() == 1 ? plot
                                                : (std::filesystem::path(plot).replace_extension("").string() + "-" +
                                                   std::to_string(i) + ".png");
                results.push_back(bench::bench_sweep(sels[i], one));
                const auto& j = results.back();
                labels.push_back(j["device"].value("label", sels[i]));
                std::printf("sweep on %s: step ~ Gaussians^%.2f at %dx%d, ~ pixels^%.2f at %zu Gaussians; device memory "
                            "%.0f bytes per Gaussian, %.0f per pixel\n",
                            labels.back().c_str(), j["exponent_gaussians"].get<double>(), sw.gaussians_width,
                            sw.gaussians_height, j["exponent_pixels"].get<double>(), sw.sizes_gaussians,
                            j["device_bytes_per_gaussian"].get<double>(), j["device_bytes_per_pixel"].get<double>());
                for (const char* series : {"gaussians_series", "sizes_series"})
                    for (const auto& r : j[series])
                        std::printf("  %9zu Gaussians %5dx%-5d %10.2f ms %10.1f MiB\n", r["gaussians"].get<size_t>(),
                                    r["width"].get<int>(), r["height"].get<int>(), r["step_ms"].get<double>(),
                                    r["device_bytes"].get<double>() / 1048576.0);
                if (j.contains("plot")) std::printf("  plot: %s\n", j["plot"].get<std::string>().c_str());
            }
            nlohmann::json out = results.front();
            if (results.size() > 1) out = {{"benchmark", "sweep"}, {"results", results}};
            if (!wo.json.empty()) write_file_atomic(wo.json, out.dump(2) + "\n");
            return 0;
        };
    });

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
