// Owns: the step and fps benchmarks (step_bench.hpp): the synthetic scene and model, the timing loops and
// their JSON.
#include "bench/step_bench.hpp"

#include <algorithm>
#include <chrono>
#include <cmath>
#include <map>
#include <random>
#include <sys/resource.h>

#include "bench/bench_util.hpp"
#include "host/errors.hpp"
#include "io/json_fields.hpp"
#include "model/model.hpp"
#include "splat/random_gaussians.hpp"
#include "train/fit_state.hpp"
#include "train/init.hpp"
#include "train/occlusion_depth.hpp"
#include "vgr/splat.hpp"

namespace vgr::bench {

namespace {

using clock_type = std::chrono::steady_clock;
double ms_since(clock_type::time_point t0) {
    return std::chrono::duration<double, std::milli>(clock_type::now() - t0).count();
}

// Per-(stage, kernel) profiling times of one repeat -> their lists over repeats.
struct KernelSeries {
    std::map<std::pair<std::string, std::string>, std::vector<double>> ms;
    std::map<std::pair<std::string, std::string>, int> launches;
    void add(const std::vector<KernelTiming>& timings, int repeats_in_window) {
        std::map<std::pair<std::string, std::string>, double> per;
        std::map<std::pair<std::string, std::string>, int> count;
        for (const auto& t : timings) {
            per[{t.stage, t.name}] += t.total_ms / repeats_in_window;
            count[{t.stage, t.name}] += t.launches;
        }
        for (const auto& [k, v] : per) {
            ms[k].push_back(v);
            launches[k] = (count[k] + repeats_in_window - 1) / repeats_in_window;
        }
    }
    nlohmann::json json() const {
        auto out = nlohmann::json::array();
        for (const auto& [k, v] : ms) {
            const auto s = stats(v);
            out.push_back({{"stage", k.first}, {"name", k.second}, {"launches", launches.at(k)}, {"median_ms", s.median},
                           {"min_ms", s.min}, {"max_ms", s.max}});
        }
        return out;
    }
    double total_median() const {
        double sum = 0;
        for (const auto& [k, v] : ms) sum += stats(v).median;
        return sum;
    }
};

HostModel random_model(const ModelConfig& mc, size_t n, uint32_t seed) {
    SplatConfig sc;
    sc.width = mc.width;
    sc.height = mc.height;
    use_basis(sc, mc);
    sc.C = 0;
    const HostGaussians g = random_gaussians(sc, n, seed);
    HostModel m;
    m.config = mc;
    m.resize(n);
    m.means = g.means;
    m.quats = g.quats;
    m.log_scales = g.log_scales;
    m.opacity_logits = g.opacity_logits;
    m.colors = g.colors;
    m.pos_coefs = g.pos_coefs;
    m.rot_coefs = g.rot_coefs;
    std::mt19937 rng(seed + 17);
    std::uniform_real_distribution<float> u(-0.5f, 0.5f);
    for (auto& a : m.attributes) a = u(rng);
    return m;
}

}  // namespace

int query_every(const StepWorkload& w) {
    return w.query_every > 0 ? w.query_every : (w.frames + w.max_query_frames - 1) / w.max_query_frames;
}

void check_workload(const StepWorkload& w) {
    if (w.repeats < 1 || w.repeats > 100000 || w.warmup < 0 || w.warmup > 100000)
        throw InputError("--repeats must be >= 1 and --warmup >= 0");
    if (!w.model_dir.empty() && w.scene_dir.empty()) throw InputError("--model needs the --scene it was fitted to");
    if (!w.scene_dir.empty()) return;
    if (w.width < 8 || w.height < 8 || w.width > 8192 || w.height > 8192)
        throw InputError("--size must lie between 8x8 and 8192x8192, got " + std::to_string(w.width) + "x" +
                         std::to_string(w.height));
    if (w.gaussians < 1 || w.gaussians > 20'000'000) throw InputError("--gaussians must be in 1..20000000");
    if (w.frames < 2 || w.frames > 1000) throw InputError("--frames must be in 2..1000");
    if (w.features < 0 || w.features > 128) throw InputError("--features must be in 0..128");
    const double track_floats = std::ceil((double)w.frames / query_every(w)) * w.frames *
                                ((double)w.width / w.grid) * ((double)w.height / w.grid) * 4;
    if (track_floats > 2e9) throw InputError("the bench's tracks would need more than 8 GB: fewer --frames or a smaller --size");
}

Scene synthetic_scene(const StepWorkload& w) {
    Scene s;
    s.width = w.width;
    s.height = w.height;
    s.frames = w.frames;
    s.fps = 25;
    const int W = w.width, H = w.height, T = w.frames;
    const size_t hw = (size_t)W * H;
    const double rad = 0.2 * std::min(W, H);
    auto disc = [&](int t, double x, double y) {
        const double cx = 0.7 * W - 1.5 * t, cy = 0.5 * H + 0.5 * t;
        return (x - cx) * (x - cx) + (y - cy) * (y - cy) <= rad * rad;
    };
    s.objects = w.objects > 0 ? 1 : 0;
    s.feature_channels = w.features;
    const int fw = std::max(1, W / 4), fh = std::max(1, H / 4);
    s.feature_width = fw;
    s.feature_height = fh;
    for (int t = 0; t < T; ++t) {
        std::vector<float> img(3 * hw), depth(w.depth ? hw : 0), feat((size_t)w.features * fw * fh);
        std::vector<uint8_t> ids(s.objects ? hw : 0);
        for (int y = 0; y < H; ++y)
            for (int x = 0; x < W; ++x) {
                const size_t p = (size_t)y * W + x;
                const double u = x - 1.0 * t;
                const bool in = disc(t, x, y);
                float c[3] = {(float)(0.45 + 0.3 * std::sin(0.45 * u) * std::cos(0.37 * y)),
                              (float)(0.5 + 0.25 * std::sin(0.2 * (u + 2 * y))), (float)(0.55 + 0.3 * std::cos(0.31 * u - 0.2 * y))};
                if (in) c[0] = 0.9f, c[1] = (float)(0.15 + 0.1 * std::sin(0.8 * x)), c[2] = 0.1f;
                for (int k = 0; k < 3; ++k) img[(size_t)k * hw + p] = c[k];
                if (w.depth) depth[p] = in ? 1.f : 2.f;
                if (s.objects) ids[p] = in ? 1 : 0;
            }
        // Features at a quarter of the size, as a ViT's patch grid would give them.
        for (int y = 0; y < fh; ++y)
            for (int x = 0; x < fw; ++x)
                for (int d = 0; d < w.features; ++d)
                    feat[((size_t)d * fh + y) * fw + x] = (float)std::sin(0.2 * (d + 1) * (x - 0.25 * t) + 0.3 * d + 0.1 * y);
        s.images.push_back(std::move(img));
        if (w.depth) s.depth.push_back(std::move(depth));
        if (s.objects) s.label_ids.push_back(std::move(ids));
        if (w.features) s.features.push_back(std::move(feat));
    }
    // Background grid points, exact motion (1 px right a frame), hidden under the disc or outside the image.
    std::vector<std::pair<float, float>> grid;
    for (int y = w.grid / 2; y < H; y += w.grid)
        for (int x = w.grid / 2; x < W; x += w.grid) grid.emplace_back((float)x, (float)y);
    s.track_points = (int)grid.size();
    for (int q = 0; q < T; q += query_every(w)) {
        std::vector<float> tr((size_t)T * grid.size() * 4);
        for (int t = 0; t < T; ++t)
            for (size_t i = 0; i < grid.size(); ++i) {
                const float x = grid[i].first + (float)(t - q), y = grid[i].second;
                const bool vis = x >= 0 && x <= W - 1 && !disc(t, x, y) && !disc(q, grid[i].first, y);
                float* o = &tr[((size_t)t * grid.size() + i) * 4];
                o[0] = x, o[1] = y, o[2] = vis ? 1.f : 0.f, o[3] = 1.f;
            }
        s.tracks[q] = std::move(tr);
    }
    return s;
}

TrainConfig bench_train_config(const StepWorkload& w) {
    TrainConfig cfg;
    if (!w.model_dir.empty()) {  // the options the model was fitted with (model.json "fit", when vgr fit wrote it)
        const std::string mj = model_folder(w.model_dir) + "/model.json";
        const nlohmann::json j = io::read_json_file(mj);
        if (j.contains("fit") && j["fit"].is_object() && j["fit"].contains("config")) cfg.apply_json(j["fit"]["config"], mj);
    }
    cfg.iters = 1000000;  // learning rates near their start for the whole bench
    cfg.seed = w.seed;
    if (!(w.config.is_object() && w.config.empty())) cfg.apply_json(w.config, "--config");  // refuses a non-object
    return cfg;
}

nlohmann::json bench_step(const std::string& device, const StepWorkload& w, bool per_stage) {
    check_workload(w);
    const bool real = !w.scene_dir.empty();
    Scene scene = real ? load_scene(w.scene_dir) : synthetic_scene(w);
    const TrainConfig cfg = bench_train_config(w);
    if (real && cfg.use_depth) {  // as vgr fit does
        const bool masks = cfg.depth_from_masks && layered_depth_from_masks(scene, cfg.depth_occluders);
        if (!masks && cfg.depth_from_occlusions) layered_depth_from_occlusions(scene);
    }
    const ModelConfig mc = model_config(scene, cfg);
    RuntimeOptions ro;
    ro.profiling = true;
    HostModel model;
    if (!real) {
        model = random_model(mc, w.gaussians, w.seed);
    } else if (!w.model_dir.empty()) {
        model = load_model(model_folder(w.model_dir));
        const ModelConfig& fc = model.config;
        if (fc.width != mc.width || fc.height != mc.height || fc.frames != mc.frames || fc.labels != mc.labels ||
            fc.features != mc.features || fc.P != mc.P || fc.L != mc.L || fc.rot_terms() != mc.rot_terms())
            throw InputError("--model " + w.model_dir + " was not fitted to --scene " + w.scene_dir + " with these options (" +
                             std::to_string(fc.width) + "x" + std::to_string(fc.height) + ", " + std::to_string(fc.frames) +
                             " frames, " + std::to_string(fc.labels) + " labels, " + std::to_string(fc.features) +
                             " features, L " + std::to_string(fc.L) + ", L_rot " + std::to_string(fc.rot_terms()) +
                             " against the scene's " + std::to_string(mc.width) + "x" + std::to_string(mc.height) +
                             ", " + std::to_string(mc.frames) + ", " + std::to_string(mc.labels) + ", " +
                             std::to_string(mc.features) + ", " + std::to_string(mc.L) + ", " +
                             std::to_string(mc.rot_terms()) + ")");
    } else {
        Runtime rt(device, RuntimeOptions{});
        model = initialise_model(rt, scene, cfg);
    }
    nlohmann::json j;
    j["benchmark"] = "step";
    if (real) {
        j["scene"] = w.scene_dir;
        j["model"] = w.model_dir.empty() ? nlohmann::json("initialised") : nlohmann::json(w.model_dir);
    }
    const size_t gaussians = model.count;
    const bool depth_prior = real ? scene.has_depth() : w.depth;

    KernelSeries kernels;
    {
        Runtime rt(device, ro);
        const long long bytes_before = rt.allocated_bytes();
        auto t_setup = clock_type::now();
        FitState st(rt, scene, cfg, model);
        std::mt19937 rng(w.seed);
        std::vector<int> order;
        int it = 0;
        // Warm-up: compiles (or loads) every kernel, sizes the intersection buffers, builds the ARAP neighbours.
        for (int k = 0; k < std::max(1, w.warmup); ++k) st.step(it++, rng, order);
        rt.finish();
        const double setup_ms = ms_since(t_setup);
        const long long device_bytes = rt.allocated_bytes() - bytes_before;

        // Whole steps, no syncs inside a step: the number a fit sees.
        std::vector<double> step_ms;
        long long waits = 0;
        for (int r = 0; r < w.repeats; ++r) {
            rt.reset_timings();
            const long long w0 = rt.host_waits();
            const auto t0 = clock_type::now();
            st.step(it++, rng, order);
            waits += rt.host_waits() - w0;
            rt.finish();
            step_ms.push_back(ms_since(t0));
            kernels.add(rt.kernel_timings(), 1);
        }
        // Densification, apart: the statistics of the timed steps, one densify call (clones, splits, prunes).
        rt.finish();
        const auto t0 = clock_type::now();
        st.densify(cfg.densify_from);
        rt.finish();
        const double densify_ms = ms_since(t0);

        const auto s = stats(step_ms);
        j["device"] = device_json(rt);
        j["width"] = scene.width;
        j["height"] = scene.height;
        j["gaussians"] = gaussians;
        j["frames"] = scene.frames;
        j["features"] = scene.feature_channels;
        j["labels"] = mc.labels;
        j["depth_prior"] = depth_prior;
        j["track_points"] = scene.track_points;
        j["P"] = mc.P;
        j["L"] = mc.L;
        j["terms"] = {{"flow", cfg.use_flow}, {"gauss_flow", cfg.use_gflow},
                      {"gauss_mask", cfg.use_gmask && cfg.w_gmask > 0 && mc.labels > 0}, {"arap", cfg.use_arap},
                      {"depth", depth_prior}, {"labels", mc.labels > 0}, {"features", mc.features > 0},
                      {"smooth", cfg.w_smooth > 0}, {"order", cfg.use_order && cfg.w_order > 0 && !scene.order_pairs.empty()}};
        j["config"] = w.config;
        j["warmup"] = w.warmup;
        j["repeats"] = w.repeats;
        j["step_ms"] = s.median;
        j["steps_per_s"] = s.median > 0 ? 1000.0 / s.median : 0.0;
        j["step_wall_ms"] = to_json(s);
        j["kernel_ms"] = kernels.total_median();
        j["kernel_timing_available"] = kernels.total_median() > 0;
        j["kernels"] = kernels.json();
        j["densify_ms"] = densify_ms;
        j["gaussians_after_densify"] = st.count();
        j["setup_ms"] = setup_ms;
        j["kernel_builds"] = {{"source", rt.cache_stats().source_builds}, {"disk", rt.cache_stats().disk_hits}};
        j["host_waits_per_step"] = (double)waits / w.repeats;
        j["device_bytes"] = device_bytes;
        j["device_bytes_per_gaussian"] = (double)device_bytes / (double)gaussians;
        j["record_groups"] = st.engine().record_groups();
        j["max_alloc_bytes"] = rt.device().max_alloc_bytes;
        rusage ru{};
        getrusage(RUSAGE_SELF, &ru);
        j["host_peak_bytes"] = (long long)ru.ru_maxrss * 1024;  // of the process so far (Linux: KiB)
    }

    // Per stage: the same steps again, the queue finished at every stage change (wall time per stage).
    nlohmann::json stages = nlohmann::json::array();
    if (per_stage) {
        RuntimeOptions so = ro;
        so.stage_timing = true;
        Runtime rt(device, so);
        FitState st(rt, scene, cfg, model);
        std::mt19937 rng(w.seed);
        std::vector<int> order;
        int it = 0;
        for (int k = 0; k < std::max(1, w.warmup); ++k) st.step(it++, rng, order);
        rt.finish();
        std::map<std::string, std::vector<double>> wall;
        for (int r = 0; r < w.repeats; ++r) {
            rt.reset_timings();
            st.step(it++, rng, order);
            rt.set_stage("");  // closes the last stage
            std::map<std::string, double> per;
            for (const auto& sw : rt.stage_walls())
                if (!sw.stage.empty()) per[sw.stage] += sw.total_ms;
            for (const auto& [k, v] : per) wall[k].push_back(v);
        }
        const auto kj = kernels.json();
        for (const auto& [name, v] : wall) {
            double kms = 0;
            for (const auto& k : kj)
                if (k["stage"] == name) kms += k["median_ms"].get<double>();
            stages.push_back({{"stage", name}, {"wall_ms", to_json(stats(v))}, {"kernel_ms", kms}});
        }
    }
    j["stages"] = stages;
    return j;
}

nlohmann::json bench_fps(const std::string& device, const StepWorkload& w) {
    check_workload(w);
    SplatConfig sc;
    sc.width = w.width;
    sc.height = w.height;
    RuntimeOptions ro;
    ro.profiling = true;
    Runtime rt(device, ro);
    SplatEngine eng(rt, sc);
    const auto host = random_gaussians(sc, w.gaussians, w.seed);
    auto params = upload(rt, sc, host, "bench");
    SplatCamera cam;
    const int frames = std::max(2, w.frames);
    auto tau = [&](int i) { return (float)((i % frames) / (double)(frames - 1)); };
    for (int k = 0; k < std::max(1, w.warmup); ++k) eng.forward(params, cam, tau(k));
    rt.finish();
    std::vector<double> frame_ms, read_ms;
    KernelSeries kernels;
    for (int r = 0; r < w.repeats; ++r) {
        rt.reset_timings();
        const auto t0 = clock_type::now();
        eng.forward(params, cam, tau(r));
        rt.finish();
        frame_ms.push_back(ms_since(t0));
        kernels.add(rt.kernel_timings(), 1);
    }
    std::vector<float> colour;
    for (int r = 0; r < w.repeats; ++r) {
        const auto t0 = clock_type::now();
        eng.forward(params, cam, tau(r));
        colour = rt.read(eng.color());
        read_ms.push_back(ms_since(t0));
    }
    const auto f = stats(frame_ms), fr = stats(read_ms);
    nlohmann::json j;
    j["benchmark"] = "fps";
    j["device"] = device_json(rt);
    j["width"] = w.width;
    j["height"] = w.height;
    j["gaussians"] = w.gaussians;
    j["intersections"] = eng.intersections();
    j["repeats"] = w.repeats;
    j["fps"] = f.median > 0 ? 1000.0 / f.median : 0.0;
    j["fps_with_readback"] = fr.median > 0 ? 1000.0 / fr.median : 0.0;
    j["frame_ms"] = to_json(f);
    j["frame_with_readback_ms"] = to_json(fr);
    j["kernels"] = kernels.json();
    return j;
}

}  // namespace vgr::bench
