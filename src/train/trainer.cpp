// Owns: the fit loop of trainer.hpp — device state of one fit (parameters, gradients, Adam moments,
// render-loss buffers), one training step, densification, evaluation, and the fit's files (log.jsonl,
// loss.png, checkpoints, model, summary.json).
#include "train/trainer.hpp"

#include <algorithm>
#include <chrono>
#include <cmath>
#include <cstdio>
#include <filesystem>
#include <fstream>
#include <numeric>
#include <opencv2/imgproc.hpp>
#include <random>
#include <sstream>
#include <Eigen/Dense>

#include "host/blas.hpp"
#include "host/errors.hpp"
#include "io/image_io.hpp"
#include "io/npy.hpp"
#include "primitives/device_sort.hpp"
#include "train/adam.hpp"
#include "train/loss_sums.hpp"
#include "train/depth_loss.hpp"
#include "train/image_loss.hpp"

namespace vgr {
namespace fs = std::filesystem;

// ---------------------------------------------------------------------------------------------------
// Configuration as JSON: one table of fields, used by --config, the checkpoint and summary.json.
#define VGR_TRAIN_FIELDS(X)                                                                              \
    X(iters) X(seed) X(P) X(L) X(w_render) X(w_depth) X(w_flow) X(w_arap) X(w_label) X(w_feature)       \
    X(use_depth) X(depth_from_masks) X(use_flow) X(use_arap) X(use_labels) X(use_features) X(arap_nodes) X(arap_every)        \
    X(arap_radius) X(flow_min_alpha) X(w_gflow) X(use_gflow) X(gflow_margin) X(gflow_max_spread) X(lr_pos0) X(lr_pos1) X(lr_color) X(lr_scale) X(lr_rot)   \
    X(lr_opacity) X(lr_attr) X(lr_poly0) X(lr_poly1) X(lr_fourier0) X(lr_fourier1) X(densify_from)      \
    X(densify_every) X(densify_until) X(opacity_reset_every) X(grad_threshold) X(min_opacity)           \
    X(percent_dense) X(max_scale) X(opacity_grace) X(max_gaussians) X(init_gaussians) X(init_opacity) X(log_every)       \
    X(checkpoint_every) X(progress_every)

nlohmann::json TrainConfig::to_json() const {
    nlohmann::json j;
#define X(f) j[#f] = f;
    VGR_TRAIN_FIELDS(X)
#undef X
    j["background"] = {background[0], background[1], background[2]};
    return j;
}

void TrainConfig::apply_json(const nlohmann::json& j, const std::string& source) {
    if (!j.is_object()) throw InputError(source + ": expected a JSON object of fit options");
    for (auto it = j.begin(); it != j.end(); ++it) {
        const std::string& k = it.key();
        try {
            bool known = false;
#define X(f)                                     \
    if (k == #f) {                               \
        f = it.value().get<decltype(f)>();       \
        known = true;                            \
    }
            VGR_TRAIN_FIELDS(X)
#undef X
            if (k == "background") {
                for (int c = 0; c < 3; ++c) background[c] = it.value().at(c).get<float>();
                known = true;
            }
            if (!known) throw InputError(source + ": unknown option '" + k + "'");
        } catch (const InputError&) {
            throw;
        } catch (const std::exception&) {
            throw InputError(source + ": option '" + k + "' has a value of the wrong type");
        }
    }
}

void TrainConfig::validate() const {
    auto bad = [](const std::string& m) { throw InputError(m); };
    if (iters < 0) bad("--iters must be >= 0");
    if (P < 0 || L < 0 || P + 2 * L > 64) bad("trajectory degrees need P, L >= 0 and P + 2L <= 64");
    if (arap_nodes < 1 || arap_every < 1 || !(arap_radius > 0)) bad("ARAP needs arap_nodes, arap_every >= 1 and arap_radius > 0");
    if (!(gflow_margin >= 0) || !(gflow_max_spread >= 0)) bad("gflow_margin and gflow_max_spread must be >= 0");
    for (float w : {w_render, w_depth, w_flow, w_arap, w_label, w_feature, w_gflow})
        if (!(w >= 0) || !std::isfinite(w)) bad("loss weights must be finite and >= 0");
    for (float lr : {lr_pos0, lr_pos1, lr_color, lr_scale, lr_rot, lr_opacity, lr_attr, lr_poly0, lr_poly1,
                     lr_fourier0, lr_fourier1})
        if (!(lr >= 0) || !std::isfinite(lr)) bad("learning rates must be finite and >= 0");
    if (densify_every < 1) bad("densify_every must be >= 1");
    if (init_gaussians < 1 || init_gaussians > max_gaussians) bad("init_gaussians must be in 1..max_gaussians");
    if (!(init_opacity > 0 && init_opacity < 1)) bad("init_opacity must be in (0, 1)");
    if (log_every < 1 || progress_every < 1 || checkpoint_every < 1) bad("log/progress/checkpoint intervals must be >= 1");
}

// ---------------------------------------------------------------------------------------------------
namespace {

float logit(float p) { return std::log(p / (1.f - p)); }

ModelConfig model_config(const Scene& s, const TrainConfig& cfg) {
    ModelConfig c;
    c.width = s.width;
    c.height = s.height;
    c.frames = s.frames;
    c.P = cfg.P;
    c.L = cfg.L;
    c.labels = cfg.use_labels ? s.objects : 0;
    c.features = cfg.use_features ? s.feature_channels : 0;
    for (int k = 0; k < 3; ++k) c.background[k] = cfg.background[k];
    // The background lies behind everything: the far end of the lifted depths ([0.5, 2], DepthMap), so
    // that where alpha < 1 the rendered depth is pulled back, not into the middle of the scene.
    c.background_depth = s.has_depth() ? 2.0f : 1.0f;
    return c;
}

// Depth prior -> z in [0.5, 2] by the clip's 2nd and 98th percentiles.
struct DepthMap {
    double lo = 0, hi = 1;
    bool on = false;
    float z(const Scene& s, int t, float x, float y) const {
        if (!on) return 1.0f;
        const int xi = std::clamp((int)std::lround(x), 0, s.width - 1), yi = std::clamp((int)std::lround(y), 0, s.height - 1);
        const double d = s.depth[t][(size_t)yi * s.width + xi];
        return (float)(0.5 + 1.5 * std::clamp((d - lo) / std::max(hi - lo, 1e-12), 0.0, 1.0));
    }
};

DepthMap depth_map(const Scene& s) {
    DepthMap m;
    if (!s.has_depth()) return m;
    std::vector<float> sample;
    for (const auto& d : s.depth)
        for (size_t i = 0; i < d.size(); i += 7) sample.push_back(d[i]);
    std::sort(sample.begin(), sample.end());
    m.lo = sample[(size_t)(0.02 * (sample.size() - 1))];
    m.hi = sample[(size_t)(0.98 * (sample.size() - 1))];
    m.on = m.hi > m.lo;
    return m;
}

}  // namespace

HostModel initialise_model(Runtime& rt, const Scene& s, const TrainConfig& cfg, std::string* how) {
    HostModel m;
    m.config = model_config(s, cfg);
    const int T = s.frames, W = s.width, H = s.height, NB = m.config.nb(), A = m.config.attributes();
    const size_t hw = (size_t)W * H;
    std::mt19937 rng(cfg.seed);
    auto uni = [&](double lo, double hi) { return lo + (hi - lo) * (rng() / 4294967296.0); };
    const DepthMap dm = depth_map(s);
    auto ndc_x = [&](double x) { return (x + 0.5) / (0.5 * W) - 1.0; };
    auto ndc_y = [&](double y) { return (y + 0.5) / (0.5 * H) - 1.0; };
    auto colour = [&](int t, float x, float y, int c) {
        const int xi = std::clamp((int)std::lround(x), 0, W - 1), yi = std::clamp((int)std::lround(y), 0, H - 1);
        return s.images[t][(size_t)c * hw + (size_t)yi * W + xi];
    };
    size_t n = cfg.init_gaussians;
    struct Seed {
        int t;
        int point;  // track index, or -1
        float x, y;
    };
    std::vector<Seed> seeds;
    std::string method;
    if (s.has_tracks()) {
        std::vector<std::pair<int, int>> cand;  // (query frame, point) visible at its query frame
        for (const auto& [q, tr] : s.tracks)
            for (int p = 0; p < s.track_points; ++p)
                if (tr[((size_t)q * s.track_points + p) * 4 + 2] > 0.5f) cand.emplace_back(q, p);
        std::shuffle(cand.begin(), cand.end(), rng);
        n = std::min(n, cand.size());
        for (size_t i = 0; i < n; ++i) {
            const auto& tr = s.tracks.at(cand[i].first);
            const float* d = &tr[((size_t)cand[i].first * s.track_points + cand[i].second) * 4];
            seeds.push_back({cand[i].first, cand[i].second, d[0], d[1]});
        }
        method = "tracks lifted with " + std::string(dm.on ? "the depth prior" : "constant depth") +
                 ", trajectories fitted by least squares";
    } else if (dm.on) {
        for (size_t i = 0; i < n; ++i) seeds.push_back({(int)(rng() % T), -1, (float)uni(0, W - 1), (float)uni(0, H - 1)});
        method = "depth-lifted pixels";
    } else {
        method = "random box";
    }
    if (n == 0) throw InputError("the scene gives no point to initialise from");
    m.resize(n);
    const double spacing_px = std::sqrt((double)hw / (double)n);
    const double sigma_px = 0.6 * spacing_px;
    for (size_t i = 0; i < n; ++i) {
        m.quats[4 * i] = 1.f;
        m.log_scales[3 * i + 0] = (float)std::log(sigma_px / (0.5 * W));
        m.log_scales[3 * i + 1] = (float)std::log(sigma_px / (0.5 * H));
        m.log_scales[3 * i + 2] = (float)std::log(sigma_px / (0.5 * W));
        m.opacity_logits[i] = logit(cfg.init_opacity);
    }
    if (method == "random box") {
        for (size_t i = 0; i < n; ++i) {
            m.means[3 * i + 0] = (float)uni(-1, 1);
            m.means[3 * i + 1] = (float)uni(-1, 1);
            m.means[3 * i + 2] = (float)uni(0.5, 1.5);  // the paper's z in [0, 1] would sit on the near plane
            for (int c = 0; c < 3; ++c) m.colors[3 * i + c] = (float)uni(0, 1);
        }
    } else if (seeds[0].point < 0) {
        for (size_t i = 0; i < n; ++i) {
            const auto& sd = seeds[i];
            m.means[3 * i + 0] = (float)ndc_x(sd.x);
            m.means[3 * i + 1] = (float)ndc_y(sd.y);
            m.means[3 * i + 2] = dm.z(s, sd.t, sd.x, sd.y);
            for (int c = 0; c < 3; ++c) m.colors[3 * i + c] = colour(sd.t, sd.x, sd.y, c);
        }
    } else {
        // Positions of every seed track at every frame (held at the nearest visible frame outside its
        // visible span), X [T, 3n]; trajectory [mean, coefs] = M X with M = (A^T A + lambda D)^-1 A^T.
        std::vector<float> X((size_t)T * 3 * n);
        for (size_t i = 0; i < n; ++i) {
            const auto& sd = seeds[i];
            const auto& tr = s.tracks.at(sd.t);
            auto at = [&](int t) { return &tr[((size_t)t * s.track_points + sd.point) * 4]; };
            for (int t = 0; t < T; ++t) {
                int u = t;
                if (at(u)[2] <= 0.5f) {  // nearest visible frame
                    int best = sd.t;
                    for (int dd = 1; dd < T; ++dd) {
                        if (t - dd >= 0 && at(t - dd)[2] > 0.5f) { best = t - dd; break; }
                        if (t + dd < T && at(t + dd)[2] > 0.5f) { best = t + dd; break; }
                    }
                    u = best;
                }
                const float* d = at(u);
                X[(size_t)t * 3 * n + 3 * i + 0] = (float)ndc_x(d[0]);
                X[(size_t)t * 3 * n + 3 * i + 1] = (float)ndc_y(d[1]);
                X[(size_t)t * 3 * n + 3 * i + 2] = dm.z(s, u, d[0], d[1]);
            }
            for (int c = 0; c < 3; ++c) m.colors[3 * i + c] = colour(sd.t, sd.x, sd.y, c);
        }
        const int K = 1 + NB;
        Eigen::MatrixXd Am(T, K);
        for (int t = 0; t < T; ++t) {
            const auto b = trajectory_basis(m.config.P, m.config.L, m.config.tau(t));
            Am(t, 0) = 1.0;
            for (int j = 0; j < NB; ++j) Am(t, 1 + j) = b[j];
        }
        Eigen::MatrixXd N = Am.transpose() * Am;
        for (int j = 1; j < K; ++j) N(j, j) += 1e-2 * T;  // ridge on the coefficients, not the mean
        const Eigen::MatrixXd M = N.ldlt().solve(Am.transpose());  // [K, T]
        std::vector<float> Mf((size_t)K * T);
        for (int r = 0; r < K; ++r)
            for (int t = 0; t < T; ++t) Mf[(size_t)r * T + t] = (float)M(r, t);
        auto dM = rt.upload(Mf, "init.M");
        auto dX = rt.upload(X, "init.X");
        auto dC = rt.alloc<float>((size_t)K * 3 * n, "init.C");
        blas::gemm(rt, false, false, (size_t)K, 3 * n, (size_t)T, 1.0f, dM, (size_t)T, dX, 3 * n, 0.0f, dC, 3 * n);
        const auto C = rt.read(dC);
        for (size_t i = 0; i < n; ++i)
            for (int c = 0; c < 3; ++c) {
                m.means[3 * i + c] = C[3 * i + c];
                for (int j = 0; j < NB; ++j) m.pos_coefs[(i * NB + j) * 3 + c] = C[(size_t)(1 + j) * 3 * n + 3 * i + c];
            }
    }
    for (size_t i = 0; i < n * (size_t)A; ++i) m.attributes[i] = 0.f;
    if (how) *how = method + " (" + std::to_string(n) + " Gaussians)";
    return m;
}

}  // namespace vgr

// ---------------------------------------------------------------------------------------------------
namespace vgr {
namespace {

std::string fmt(const char* f, double v) {
    char b[64];
    std::snprintf(b, sizeof b, f, v);
    return b;
}

// Everything of one fit that lives on the device.
class FitState {
public:
    FitState(Runtime& rt, const Scene& s, const TrainConfig& cfg, const HostModel& init)
        : rt_(rt), s_(s), cfg_(cfg), mc_(init.config), sort_(rt), adam_(rt), image_loss_(rt, s.width, s.height),
          depth_loss_(rt, s.width, s.height), sums_(rt, 64) {
        const int W = s.width, H = s.height;
        hw_ = (size_t)W * H;
        flow_ = cfg.use_flow && cfg.w_flow > 0 && s.has_tracks() && s.frames > 1;
        F_ = flow_ ? 2 : 0;
        A_ = mc_.attributes();
        C_ = F_ + A_;
        SplatConfig sc;
        sc.width = W;
        sc.height = H;
        sc.P = mc_.P;
        sc.L = mc_.L;
        sc.C = C_;
        engine_ = std::make_unique<SplatEngine>(rt, sc);
        cam_.bg = {mc_.background[0], mc_.background[1], mc_.background[2]};
        cam_.bg_depth = mc_.background_depth;
        const std::string traj = "-DTRAJ_P=" + std::to_string(mc_.P) + " -DTRAJ_L=" + std::to_string(mc_.L);
        k_build_ = rt.kernel("train/extras.cl", "build_extras", traj);
        k_extras_bwd_ = rt.kernel("train/extras.cl", "extras_backward", traj);
        k_flow_res_ = rt.kernel("loss/flow.cl", "flow_residuals");
        k_flow_red_ = rt.kernel("loss/flow.cl", "flow_reduce");
        k_flow_grad_ = rt.kernel("loss/flow.cl", "flow_grad");
        k_attr_ = rt.kernel("loss/attributes.cl", "attr_mse");
        k_attr_red_ = rt.kernel("loss/attributes.cl", "attr_reduce");
        k_stats_ = rt.kernel("train/densify.cl", "densify_stats");
        k_decide_ = rt.kernel("train/densify.cl", "densify_decide");
        k_copy_ = rt.kernel("train/densify.cl", "densify_copy");
        k_split_ = rt.kernel("train/densify.cl", "densify_split");
        k_reset_ = rt.kernel("train/densify.cl", "opacity_reset");
        arap_ = cfg.use_arap && cfg.w_arap > 0 && s.frames > 1;
        if (arap_) {
            k_positions_ = rt.kernel("train/arap.cl", "eval_positions", traj);
            k_knn_ = rt.kernel("train/arap.cl", "arap_knn", traj);
            k_arap_ = rt.kernel("train/arap.cl", "arap_energy", traj);
            k_arap_scatter_ = rt.kernel("train/arap.cl", "arap_scatter", traj);
            arap_energy_ = rt.alloc<float>((size_t)cfg.arap_nodes, "arap.energy");
            arap_rec_ = rt.alloc<float>((size_t)cfg.arap_nodes * (kArapK + 1) * 6, "arap.records");
            arap_nodes_ = rt.alloc<uint32_t>((size_t)cfg.arap_nodes, "arap.nodes");
            arap_nbr_ = rt.alloc<int32_t>((size_t)cfg.arap_nodes * kArapK, "arap.neighbours");
        }
        arap_total_ = rt.alloc<float>(1, "arap.total");
        rt.fill(arap_total_, 0.f);
        basis1_ = rt.alloc<float>((size_t)std::max(mc_.nb(), 1), "basis1");
        wg_ = std::min<size_t>(64, rt.device().max_work_group_size);

        // Targets, uploaded once.
        for (int t = 0; t < s.frames; ++t) frames_.push_back(rt.upload(s.images[t], "frame"));
        use_depth_ = cfg.use_depth && cfg.w_depth > 0 && s.has_depth();
        if (use_depth_)
            for (int t = 0; t < s.frames; ++t) {
                auto raw = rt.upload(s.depth[t], "depth.prior");
                auto nd = rt.alloc<float>(hw_, "depth.prior_n");
                depth_loss_.normalize(raw, nullptr, nd);
                depth_n_.push_back(std::move(nd));
            }
        if (mc_.labels > 0)
            for (int t = 0; t < s.frames; ++t) labels_.push_back(rt.upload(s.labels[t], "labels"));
        if (mc_.features > 0)
            for (int t = 0; t < s.frames; ++t) feats_.push_back(rt.upload(s.features[t], "features"));
        if (flow_) {
            for (const auto& [q, tr] : s.tracks) tracks_[q] = rt.upload(tr, "tracks");
            npts_ = (size_t)s.track_points;
            resid_ = rt.alloc<float>(npts_, "flow.resid");
            fkeys_ = rt.alloc<uint32_t>(npts_, "flow.keys");
            fidx_ = rt.alloc<uint32_t>(npts_, "flow.index");
            fkeys_tmp_ = rt.alloc<uint32_t>(npts_, "flow.keys_tmp");
            fidx_tmp_ = rt.alloc<uint32_t>(npts_, "flow.index_tmp");
            flow_stats_ = rt.alloc<float>(4, "flow.stats");
            rt.fill(flow_stats_, 0.f);
        }
        gflow_ = flow_ && cfg.use_gflow && cfg.w_gflow > 0;
        gflow_stats_ = rt.alloc<float>(2, "gflow.stats");
        rt.fill(gflow_stats_, 0.f);
        if (gflow_) {
            const std::string gopts = traj + " -DWG=" + std::to_string(wg_);
            k_gflow_res_ = rt.kernel("loss/gauss_flow.cl", "gflow_residuals", gopts);
            k_gflow_red_ = rt.kernel("loss/gauss_flow.cl", "gflow_reduce", gopts);
            k_gflow_grad_ = rt.kernel("loss/gauss_flow.cl", "gflow_grad", gopts);
            // The lifted depths span [0.5, 2] (initialise_model); without a depth prior every z starts at 1
            // and nothing tells front from back: no depth test then.
            gflow_z_margin_ = s.has_depth() ? cfg.gflow_margin * 1.5f : 1e30f;
            for (const auto& [q, tr] : s.tracks) gflow_cells_.emplace(q, track_cells(rt, s, q, tr));
        }
        attr_groups_ = (hw_ + wg_ - 1) / wg_;
        attr_partials_ = rt.alloc<float>(attr_groups_, "attr.partials");
        attr_loss_ = rt.alloc<float>(2, "attr.loss");
        rt.fill(attr_loss_, 0.f);
        basis2_ = rt.alloc<float>((size_t)std::max(mc_.nb(), 1), "basis2");
        up_ = RenderGrads::allocate(rt, sc);
        set_model(init);
    }

    void set_model(const HostModel& m) {
        count_ = m.count;
        cap_ = std::max<size_t>(m.count, 1);
        params_ = upload_model(rt_, m, cap_);
        allocate_training_arrays(cap_);
        for (auto& b : moments_) rt_.fill(b, 0.f);
        rebuild_views();
    }

    // What a checkpoint holds beyond the parameters and Adam moments, so that a resume continues exactly as
    // the uninterrupted fit would: the densification statistics (accumulated since the last densification)
    // and the ARAP nodes and neighbours (rebuilt only every arap_every steps, and a rebuild draws from the
    // RNG). Without them a fit resumed between densification or ARAP rebuild steps took another course.
    void save_resume_state(const fs::path& dir, nlohmann::json& state) {
        const auto acc = rt_.read(accum_, count_), den = rt_.read(denom_, count_);
        io::write_npy((dir / "densify_accum.npy").string(), {count_}, acc.data());
        io::write_npy((dir / "densify_denom.npy").string(), {count_}, den.data());
        if (arap_ && !arap_stale_ && arap_m_ > 0)
            state["arap"] = {{"nodes", rt_.read(arap_nodes_, arap_m_)},
                             {"neighbours", rt_.read(arap_nbr_, (size_t)arap_m_ * kArapK)}};
    }
    // The inverse; a checkpoint without these (written before they were saved) starts them afresh.
    void restore_resume_state(const fs::path& dir, const nlohmann::json& state) {
        for (auto [name, buf] : {std::pair<const char*, Buffer<float>*>{"densify_accum.npy", &accum_},
                                 std::pair<const char*, Buffer<float>*>{"densify_denom.npy", &denom_}}) {
            const fs::path f = dir / name;
            std::error_code ec;
            if (!fs::exists(f, ec)) continue;
            auto a = io::read_npy(f.string());
            if (a.data.size() != count_) throw InputError(f.string() + ": expected [" + std::to_string(count_) + "]");
            if (count_ > 0) rt_.write(*buf, a.data);
        }
        if (!arap_ || !state.contains("arap")) return;
        std::vector<uint32_t> nodes;
        std::vector<int32_t> nbr;
        try {
            nodes = state.at("arap").at("nodes").get<std::vector<uint32_t>>();
            nbr = state.at("arap").at("neighbours").get<std::vector<int32_t>>();
        } catch (const std::exception&) {
            throw InputError((dir / "state.json").string() + ": malformed 'arap' entry");
        }
        const size_t m = std::min<size_t>((size_t)cfg_.arap_nodes, count_);
        bool ok = nodes.size() == m && nbr.size() == m * kArapK;
        for (uint32_t v : nodes) ok = ok && v < count_;
        for (int32_t v : nbr) ok = ok && v >= -1 && v < (int32_t)count_;
        if (!ok) return;  // another arap_nodes than the checkpoint's: rebuild as after a densification
        rt_.write(arap_nodes_, nodes);
        rt_.write(arap_nbr_, nbr);
        arap_m_ = (uint32_t)m;
        arap_stale_ = false;
    }

    // Adam moments in [group][m|v] order, exposed for checkpoints.
    std::vector<Buffer<float>>& moments() { return moments_; }
    GaussianBuffers& params() { return params_; }
    size_t count() const { return count_; }
    const ModelConfig& model_config() const { return mc_; }

    void step(int it, std::mt19937& rng, std::vector<int>& order) {
        const int T = s_.frames;
        if (it % T == 0 || order.empty()) {
            order.resize(T);
            std::iota(order.begin(), order.end(), 0);
            std::shuffle(order.begin(), order.end(), rng);
        }
        const int t1 = order[it % T];
        int t2 = T > 1 ? (int)(rng() % (uint32_t)T) : t1;
        // t2 is drawn on every step: the flow term runs where t1 has query points, ARAP on every step (it
        // compares the neighbourhoods at t1 and t2, so a step with t2 = t1 would hold no ARAP term at all).
        const cl_float16 view = identity_view();
        const uint32_t n = (uint32_t)count_;
        if (F_ > 0 || arap_) {
            const auto b = trajectory_basis(mc_.P, mc_.L, mc_.tau(t2));
            if (!b.empty()) rt_.write(basis2_, std::vector<float>(b.begin(), b.end()));
        }
        if (C_ > 0) {
            k_build_.args(n, s_.width, s_.height, view, F_, A_, params_.means, params_.pos_coefs, basis2_, params_.extras,
                          extras_);
            rt_.launch(k_build_, Range(round_up(std::max<size_t>(n, 1), wg_)), Range(wg_));
        }
        engine_->forward(render_in_, cam_, (float)mc_.tau(t1));

        image_loss_.compute(engine_->color(), frames_[t1], cfg_.w_render, up_.color, false);
        if (use_depth_) depth_loss_.compute(engine_->depth(), depth_n_[t1], nullptr, cfg_.w_depth, up_.depth, false);
        else rt_.fill(up_.depth, 0.f);
        rt_.fill(up_.alpha, 0.f);
        if (C_ > 0) rt_.fill(up_.extras, 0.f);
        if (flow_ && tracks_.count(t1)) flow_loss(t1, t2);
        if (mc_.labels > 0 && cfg_.w_label > 0) attr_loss(F_, mc_.labels, labels_[t1], cfg_.w_label, 0);
        if (mc_.features > 0 && cfg_.w_feature > 0) attr_loss(F_ + mc_.labels, mc_.features, feats_[t1], cfg_.w_feature, 1);

        engine_->backward(render_in_, up_, render_grad_, grad2d_);
        if (C_ > 0) {
            k_extras_bwd_.args(n, s_.width, s_.height, view, F_, A_, basis2_, v_extras_, grads_.means, grads_.pos_coefs,
                               grads_.extras);
            rt_.launch(k_extras_bwd_, Range(round_up(std::max<size_t>(n, 1), wg_)), Range(wg_));
        }
        if (gflow_ && tracks_.count(t1)) gauss_flow_loss(t1, t2);
        if (arap_ && count_ > (size_t)kArapK + 1) arap_step(it, t1, rng);
        k_stats_.args(n, grad2d_, accum_, denom_);
        rt_.launch(k_stats_, Range(round_up(std::max<size_t>(n, 1), wg_)), Range(wg_));
        optimise(it + 1);
        last_t1_ = t1;
    }

    // Enqueues the copy of this step's loss terms and one non-blocking read.
    void request_losses() {
        sums_.gather(image_loss_.terms(), 3);
        sums_.gather(depth_loss_.terms(), 1);
        if (flow_) sums_.gather(flow_stats_, 1);
        sums_.gather(attr_loss_, 2);
        sums_.gather(arap_total_, 1);
        sums_.gather(gflow_stats_, 1);
        sums_.start_read();
    }
    // [l1, ssim, mse, depth, flow, label, feature, arap, gflow] of the last request.
    std::vector<float> losses() {
        auto v = sums_.wait();
        if (!flow_ && !v.empty()) v.insert(v.begin() + 4, 0.f);
        if (!use_depth_ && v.size() > 3) v[3] = 0.f;
        return v;
    }

    void densify(int it) {
        const bool grow = it < densify_until();
        const uint32_t n = (uint32_t)count_;
        const float split_scale = cfg_.percent_dense * 2.0f;  // the canonical space spans [-1, 1]
        auto decide = [&](int g) {
            // The statistic carries the render loss weight (5 in the paper, 1 in 3DGS, whose 2e-4 this is).
            // After an opacity reset (to 0.01, below min_opacity 0.05) opacities need steps to recover:
            // no opacity pruning in the `opacity_grace` steps that follow one (docs/training.md).
            const bool grace = last_reset_ >= 0 && it - last_reset_ < cfg_.opacity_grace;
            k_decide_.args(n, cfg_.grad_threshold * std::max(cfg_.w_render, 1e-6f), split_scale,
                           grace ? 0.f : cfg_.min_opacity, cfg_.max_scale, g, accum_, denom_, params_.log_scales,
                           params_.opacity_logits, action_, dcount_);
            rt_.launch(k_decide_, Range(round_up(n, wg_)), Range(wg_));
            return sort_.scan(dcount_, doffset_, n, true);
        };
        uint32_t total = decide(grow ? 1 : 0);
        if (total > cfg_.max_gaussians) total = decide(0);
        if (total == 0) total = decide(0);  // never prune everything away in one go
        if (total == 0) return;
        const size_t new_cap = total > cap_ ? std::max<size_t>(total, cap_ + cap_ / 2) : cap_;
        const auto groups = param_groups(mc_);
        GaussianBuffers np;
        np.count = total;
        std::vector<Buffer<float>> nm;
        for (size_t gi = 0; gi < groups.size(); ++gi) {
            const int w = groups[gi].width;
            auto& src = group_buffer(params_, (int)gi);
            auto dst = rt_.alloc<float>(new_cap * (size_t)w, src.name());
            if (w > 0) copy_rows(src, dst, w, 0);
            group_buffer(np, (int)gi) = std::move(dst);
            for (int mv = 0; mv < 2; ++mv) {
                auto& msrc = moments_[gi * 2 + mv];
                auto mdst = rt_.alloc<float>(new_cap * (size_t)w, msrc.name());
                if (w > 0) copy_rows(msrc, mdst, w, 1);
                nm.push_back(std::move(mdst));
            }
        }
        k_split_.args(n, (uint32_t)it, action_, doffset_, np.means, np.quats, np.log_scales);
        rt_.launch(k_split_, Range(round_up(n, wg_)), Range(wg_));
        params_ = std::move(np);
        moments_ = std::move(nm);
        count_ = total;
        if (new_cap != cap_) {
            cap_ = new_cap;
            allocate_training_arrays(cap_, false);
        }
        rt_.fill(accum_, 0.f);
        rt_.fill(denom_, 0.f);
        rebuild_views();
        arap_stale_ = true;  // node and neighbour indices refer to the old arrays
    }

    void reset_opacity(int it) {
        last_reset_ = it;
        k_reset_.args((uint32_t)count_, logit(0.01f), params_.opacity_logits);
        rt_.launch(k_reset_, Range(round_up(std::max<size_t>(count_, 1), wg_)), Range(wg_));
        rt_.fill(moments_[3 * 2 + 0], 0.f);
        rt_.fill(moments_[3 * 2 + 1], 0.f);
    }

    int densify_until() const { return cfg_.densify_until >= 0 ? cfg_.densify_until : cfg_.iters * 3 / 4; }

    // PSNR and SSIM of every frame rendered from the current model.
    std::pair<double, double> evaluate(std::vector<double>* per_frame_psnr = nullptr) {
        double psnr = 0, ssim = 0;
        if (C_ > 0) rt_.fill(extras_, 0.f);
        for (int t = 0; t < s_.frames; ++t) {
            engine_->forward(render_in_, cam_, (float)mc_.tau(t));
            image_loss_.evaluate(engine_->color(), frames_[t]);
            const auto terms = rt_.read(image_loss_.terms());
            const double p = psnr_from_mse(terms[2]);
            psnr += p;
            ssim += terms[1];
            if (per_frame_psnr) per_frame_psnr->push_back(p);
        }
        return {psnr / s_.frames, ssim / s_.frames};
    }

    // Render of frame t (colour [3,H,W]) for previews.
    std::vector<float> render(int t) {
        if (C_ > 0) rt_.fill(extras_, 0.f);
        engine_->forward(render_in_, cam_, (float)mc_.tau(t));
        return rt_.read(engine_->color());
    }

private:
    static cl_float16 identity_view() {
        cl_float16 v{};
        v.s[0] = v.s[4] = v.s[8] = 1.f;
        return v;
    }

    void copy_rows(const Buffer<float>& src, Buffer<float>& dst, int width, int moments) {
        k_copy_.args((uint32_t)count_, width, moments, action_, doffset_, src, dst);
        rt_.launch(k_copy_, Range(round_up(std::max<size_t>(count_, 1), wg_)), Range(wg_));
    }

    void allocate_training_arrays(size_t cap, bool with_moments = true) {
        SplatConfig sc;
        sc.P = mc_.P;
        sc.L = mc_.L;
        sc.C = A_;
        grads_ = GaussianBuffers::allocate(rt_, sc, cap, "grad");
        if (with_moments) {
            moments_.clear();
            for (const auto& g : param_groups(mc_)) {
                moments_.push_back(rt_.alloc<float>(cap * (size_t)g.width, std::string("adam.m.") + g.name));
                moments_.push_back(rt_.alloc<float>(cap * (size_t)g.width, std::string("adam.v.") + g.name));
            }
        }
        extras_ = rt_.alloc<float>(cap * (size_t)C_, "extras");
        v_extras_ = rt_.alloc<float>(cap * (size_t)C_, "v_extras");
        grad2d_ = rt_.alloc<float>(cap, "grad2d");
        gflow_resid_ = rt_.alloc<float>(cap * 2, "gflow.resid");
        gflow_w_ = rt_.alloc<float>(cap, "gflow.weights");
        accum_ = rt_.alloc<float>(cap, "densify.accum");
        denom_ = rt_.alloc<float>(cap, "densify.denom");
        rt_.fill(accum_, 0.f);
        rt_.fill(denom_, 0.f);
        action_ = rt_.alloc<uint8_t>(cap, "densify.action");
        dcount_ = rt_.alloc<uint32_t>(cap, "densify.count");
        doffset_ = rt_.alloc<uint32_t>(cap, "densify.offset");
    }

    // The engine's argument sets: the model's arrays with the assembled extra channels.
    void rebuild_views() {
        auto view_of = [&](GaussianBuffers& src, Buffer<float>& extras) {
            GaussianBuffers v;
            v.count = count_;
            v.means = src.means.share();
            v.quats = src.quats.share();
            v.log_scales = src.log_scales.share();
            v.opacity_logits = src.opacity_logits.share();
            v.colors = src.colors.share();
            v.pos_coefs = src.pos_coefs.share();
            v.rot_coefs = src.rot_coefs.share();
            v.extras = extras.share();
            return v;
        };
        grads_.count = count_;
        params_.count = count_;
        render_in_ = view_of(params_, extras_);
        render_grad_ = view_of(grads_, v_extras_);
    }

    static constexpr int kArapK = 5;

    // Neighbours rebuilt every arap_every steps (and after densification) at the step's t1; energy and
    // gradient every step between t1 and t2.
    void arap_step(int it, int t1, std::mt19937& rng) {
        const uint32_t n = (uint32_t)count_;
        const uint32_t m = (uint32_t)std::min<size_t>((size_t)cfg_.arap_nodes, count_);
        const auto b1 = trajectory_basis(mc_.P, mc_.L, mc_.tau(t1));
        if (!b1.empty()) rt_.write(basis1_, std::vector<float>(b1.begin(), b1.end()));
        if (arap_stale_ || it % cfg_.arap_every == 0) {
            std::vector<uint32_t> idx(count_);
            std::iota(idx.begin(), idx.end(), 0u);
            for (uint32_t k = 0; k < m; ++k) std::swap(idx[k], idx[k + rng() % (count_ - k)]);
            idx.resize(m);
            rt_.write(arap_nodes_, idx);
            if (arap_pos_.size() < 3 * count_) arap_pos_ = rt_.alloc<float>(3 * cap_, "arap.positions");
            k_positions_.args(n, params_.means, params_.pos_coefs, basis1_, arap_pos_);
            rt_.launch(k_positions_, Range(round_up(n, wg_)), Range(wg_));
            k_knn_.args(m, n, cfg_.arap_radius * cfg_.arap_radius, arap_nodes_, arap_pos_, arap_nbr_);
            rt_.launch(k_knn_, Range(round_up(m, wg_)), Range(wg_));
            arap_m_ = m;
            arap_stale_ = false;
        }
        k_arap_.args(arap_m_, cfg_.w_arap, arap_nodes_, arap_nbr_, params_.means, params_.pos_coefs, basis1_, basis2_,
                     arap_rec_, arap_energy_);
        rt_.launch(k_arap_, Range(round_up(arap_m_, wg_)), Range(wg_));
        k_arap_scatter_.args(arap_m_, arap_nodes_, arap_nbr_, basis1_, basis2_, arap_rec_, arap_energy_, grads_.means,
                             grads_.pos_coefs, arap_total_);
        rt_.launch(k_arap_scatter_, Range(1), Range(1));
    }

    void flow_loss(int t1, int t2) {
        const auto& tr = tracks_.at(t1);
        const uint32_t np = (uint32_t)npts_;
        k_flow_res_.args(np, s_.width, s_.height, t1, t2, tr, engine_->extras(), engine_->alpha(), cfg_.flow_min_alpha,
                         resid_, fkeys_, fidx_);
        rt_.launch(k_flow_res_, Range(round_up(np, wg_)), Range(wg_));
        sort_.sort_pairs(fkeys_, fidx_, fkeys_tmp_, fidx_tmp_, npts_, 32);
        k_flow_red_.args(np, s_.width, s_.height, t1, t2, s_.frames, tr, fkeys_, resid_, flow_stats_);
        rt_.launch(k_flow_red_, Range(1), Range(1));
        k_flow_grad_.args(np, s_.width, s_.height, t1, t2, s_.frames, cfg_.w_flow, tr, engine_->extras(), engine_->alpha(), resid_,
                          flow_stats_, up_.extras);
        rt_.launch(k_flow_grad_, Range(1), Range(1));
    }

    // The grid of one track point per cell over query frame q (kernels/loss/gauss_flow.cl): cell size from the
    // density of the points visible at q; in each cell the point nearest its centre.
    struct TrackCells {
        int cell = 8, gx = 1, gy = 1;
        Buffer<int32_t> cells;
    };
    static TrackCells track_cells(Runtime& rt, const Scene& s, int q, const std::vector<float>& tr) {
        const int np = s.track_points;
        auto at = [&](int j) { return &tr[((size_t)q * np + j) * 4]; };
        int vis = 0;
        for (int j = 0; j < np; ++j) vis += at(j)[2] > 0.5f;
        TrackCells c;
        c.cell = std::clamp((int)std::lround(std::sqrt((double)s.width * s.height / std::max(vis, 1))), 2, 64);
        c.gx = (s.width + c.cell - 1) / c.cell;
        c.gy = (s.height + c.cell - 1) / c.cell;
        std::vector<int32_t> cells((size_t)c.gx * c.gy, -1);
        std::vector<float> best(cells.size(), 1e30f);
        for (int j = 0; j < np; ++j) {
            const float* d = at(j);
            if (d[2] <= 0.5f) continue;
            const int cx = (int)std::floor((d[0] + 0.5f) / c.cell), cy = (int)std::floor((d[1] + 0.5f) / c.cell);
            if (cx < 0 || cy < 0 || cx >= c.gx || cy >= c.gy) continue;
            const float ex = d[0] - ((cx + 0.5f) * c.cell - 0.5f), ey = d[1] - ((cy + 0.5f) * c.cell - 0.5f);
            const float dist = ex * ex + ey * ey;
            const size_t k = (size_t)cy * c.gx + cx;
            if (dist < best[k]) best[k] = dist, cells[k] = j;
        }
        c.cells = rt.upload(cells, "gflow.cells");
        return c;
    }

    void gauss_flow_loss(int t1, int t2) {
        const uint32_t n = (uint32_t)count_;
        if (n == 0) return;
        const auto b1 = trajectory_basis(mc_.P, mc_.L, mc_.tau(t1));
        if (!b1.empty()) rt_.write(basis1_, std::vector<float>(b1.begin(), b1.end()));
        const TrackCells& c = gflow_cells_.at(t1);
        const size_t groups = (n + wg_ - 1) / wg_;
        if (gflow_partials_.size() < 3 * groups) gflow_partials_ = rt_.alloc<float>(3 * groups, "gflow.partials");
        k_gflow_res_.args(n, s_.width, s_.height, t1, t2, s_.frames, (uint32_t)npts_, c.cell, c.gx, c.gy,
                          mc_.background_depth, cfg_.flow_min_alpha, gflow_z_margin_, cfg_.gflow_max_spread, params_.means,
                          params_.pos_coefs, basis1_, basis2_, tracks_.at(t1), c.cells, engine_->depth(), engine_->alpha(),
                          gflow_resid_, gflow_w_, gflow_partials_);
        rt_.launch(k_gflow_res_, Range(groups * wg_), Range(wg_));
        k_gflow_red_.args((uint32_t)groups, s_.width, s_.height, gflow_partials_, gflow_stats_);
        rt_.launch(k_gflow_red_, Range(1), Range(1));
        k_gflow_grad_.args(n, s_.width, s_.height, cfg_.w_gflow, basis1_, basis2_, gflow_resid_, gflow_w_, gflow_stats_,
                           grads_.pos_coefs);
        rt_.launch(k_gflow_grad_, Range(round_up(n, wg_)), Range(wg_));
    }

    void attr_loss(int c0, int K, const Buffer<float>& target, float weight, int slot) {
        k_attr_.args((uint32_t)hw_, c0, K, weight, engine_->extras(), target, up_.extras, attr_partials_,
                     Local{wg_ * sizeof(float)});
        rt_.launch(k_attr_, Range(attr_groups_ * wg_), Range(wg_));
        k_attr_red_.args((uint32_t)attr_groups_, (uint32_t)slot, attr_partials_, attr_loss_);
        rt_.launch(k_attr_red_, Range(1), Range(1));
    }

    void optimise(int t) {
        const float lr_pos = (float)exponential_lr(cfg_.lr_pos0, cfg_.lr_pos1, t, cfg_.iters);
        const float lr_poly = (float)exponential_lr(cfg_.lr_poly0, cfg_.lr_poly1, t, cfg_.iters);
        const float lr_four = (float)exponential_lr(cfg_.lr_fourier0, cfg_.lr_fourier1, t, cfg_.iters);
        const float lrs[8] = {lr_pos, cfg_.lr_rot, cfg_.lr_scale, cfg_.lr_opacity, cfg_.lr_color, 0, 0, cfg_.lr_attr};
        const auto groups = param_groups(mc_);
        for (int gi = 0; gi < (int)groups.size(); ++gi) {
            const size_t len = count_ * (size_t)groups[gi].width;
            if (len == 0) continue;
            auto& p = group_buffer(params_, gi);
            auto& g = group_buffer(grads_, gi);
            auto& m = moments_[gi * 2];
            auto& v = moments_[gi * 2 + 1];
            if (gi == 5 || gi == 6) {  // trajectory coefficients: polynomial columns, then Fourier
                const int comps = gi == 5 ? 3 : 4;
                adam_.step_rows(p, g, m, v, len, groups[gi].width, mc_.P * comps, lr_poly, lr_four, t);
            } else {
                adam_.step(p, g, m, v, len, lrs[gi], t);
            }
        }
    }

    Runtime& rt_;
    const Scene& s_;
    TrainConfig cfg_;
    ModelConfig mc_;
    DeviceSort sort_;
    Adam adam_;
    ImageLoss image_loss_;
    DepthLoss depth_loss_;
    LossSums sums_;
    std::unique_ptr<SplatEngine> engine_;
    SplatCamera cam_;
    size_t hw_ = 0, wg_ = 64, count_ = 0, cap_ = 0, npts_ = 0, attr_groups_ = 0;
    bool flow_ = false, use_depth_ = false, arap_ = false, arap_stale_ = true;
    int last_reset_ = -1;
    uint32_t arap_m_ = 0;
    Kernel k_positions_, k_knn_, k_arap_, k_arap_scatter_;
    Buffer<float> arap_energy_, arap_rec_, arap_pos_, arap_total_, basis1_;
    Buffer<uint32_t> arap_nodes_;
    Buffer<int32_t> arap_nbr_;
    int F_ = 0, A_ = 0, C_ = 0, last_t1_ = 0;
    Kernel k_build_, k_extras_bwd_, k_flow_res_, k_flow_red_, k_flow_grad_, k_attr_, k_attr_red_;
    Kernel k_stats_, k_decide_, k_copy_, k_split_, k_reset_;
    std::vector<Buffer<float>> frames_, depth_n_, labels_, feats_;
    std::map<int, Buffer<float>> tracks_;
    Buffer<float> resid_, flow_stats_, attr_partials_, attr_loss_, basis2_;
    Buffer<uint32_t> fkeys_, fidx_, fkeys_tmp_, fidx_tmp_;
    GaussianBuffers params_, grads_, render_in_, render_grad_;
    std::vector<Buffer<float>> moments_;
    Buffer<float> extras_, v_extras_, grad2d_, accum_, denom_;
    Buffer<uint8_t> action_;
    Buffer<uint32_t> dcount_, doffset_;
    RenderGrads up_;
    bool gflow_ = false;
    float gflow_z_margin_ = 0;
    Kernel k_gflow_res_, k_gflow_red_, k_gflow_grad_;
    std::map<int, TrackCells> gflow_cells_;
    Buffer<float> gflow_resid_, gflow_w_, gflow_partials_, gflow_stats_;
};

}  // namespace
}  // namespace vgr

// ---------------------------------------------------------------------------------------------------
namespace vgr {
namespace {

void write_json_atomic(const fs::path& path, const nlohmann::json& j) {
    const fs::path tmp = path.string() + ".tmp";
    {
        std::ofstream out(tmp);
        out << j.dump(2) << "\n";
        if (!out) throw InputError("cannot write " + path.string());
    }
    std::error_code ec;
    fs::rename(tmp, path, ec);
    if (ec) throw InputError("cannot write " + path.string() + ": " + ec.message());
}

// Loss and PSNR curves as a PNG (OpenCV drawing).
void write_curve(const fs::path& path, const std::vector<std::pair<int, std::vector<float>>>& log) {
    const int W = 800, H = 400, ml = 60, mr = 60, mt = 30, mb = 40;
    cv::Mat img(H, W, CV_8UC3, cv::Scalar(255, 255, 255));
    if (log.size() >= 2) {
        const double x0 = log.front().first, x1 = std::max<double>(log.back().first, x0 + 1);
        double lmin = 1e30, lmax = -1e30, pmin = 1e30, pmax = -1e30;
        for (const auto& [s, v] : log) {
            const double l = ImageLoss::loss(v[0], v[1]), p = psnr_from_mse(v[2]);
            lmin = std::min(lmin, l), lmax = std::max(lmax, l);
            if (std::isfinite(p)) pmin = std::min(pmin, p), pmax = std::max(pmax, p);
        }
        if (lmax <= lmin) lmax = lmin + 1e-6;
        if (pmax <= pmin) pmax = pmin + 1e-6;
        auto X = [&](double s) { return (int)(ml + (W - ml - mr) * (s - x0) / (x1 - x0)); };
        auto YL = [&](double l) { return (int)(mt + (H - mt - mb) * (1 - (l - lmin) / (lmax - lmin))); };
        auto YP = [&](double p) { return (int)(mt + (H - mt - mb) * (1 - (p - pmin) / (pmax - pmin))); };
        for (size_t i = 1; i < log.size(); ++i) {
            const auto& a = log[i - 1];
            const auto& b = log[i];
            cv::line(img, {X(a.first), YL(ImageLoss::loss(a.second[0], a.second[1]))},
                     {X(b.first), YL(ImageLoss::loss(b.second[0], b.second[1]))}, cv::Scalar(200, 60, 30), 1, cv::LINE_AA);
            const double pa = psnr_from_mse(a.second[2]), pb = psnr_from_mse(b.second[2]);
            if (std::isfinite(pa) && std::isfinite(pb))
                cv::line(img, {X(a.first), YP(pa)}, {X(b.first), YP(pb)}, cv::Scalar(30, 30, 200), 1, cv::LINE_AA);
        }
        cv::rectangle(img, {ml, mt}, {W - mr, H - mb}, cv::Scalar(0, 0, 0));
        auto text = [&](const std::string& s, int x, int y, cv::Scalar c) {
            cv::putText(img, s, {x, y}, cv::FONT_HERSHEY_SIMPLEX, 0.45, c, 1, cv::LINE_AA);
        };
        text("render loss (0.8 L1 + 0.2 (1-SSIM))", ml, 20, cv::Scalar(200, 60, 30));
        text("training-frame PSNR (dB)", W - 280, 20, cv::Scalar(30, 30, 200));
        text(fmt("%.4f", lmax), 2, mt + 10, cv::Scalar(200, 60, 30));
        text(fmt("%.4f", lmin), 2, H - mb, cv::Scalar(200, 60, 30));
        text(fmt("%.1f", pmax), W - mr + 5, mt + 10, cv::Scalar(30, 30, 200));
        text(fmt("%.1f", pmin), W - mr + 5, H - mb, cv::Scalar(30, 30, 200));
        text("step " + std::to_string((int)x0), ml, H - 15, cv::Scalar(0, 0, 0));
        text(std::to_string((int)x1), W - mr - 40, H - 15, cv::Scalar(0, 0, 0));
    }
    cv::Mat rgb;
    cv::cvtColor(img, rgb, cv::COLOR_BGR2RGB);
    io::write_png_u8(path.string(), W, H, 3, rgb.data);
}

std::string duration(double s) {
    if (!std::isfinite(s) || s < 0) return "?";
    const int m = (int)(s / 60), sec = (int)s % 60;
    return m > 0 ? std::to_string(m) + "m" + (sec < 10 ? "0" : "") + std::to_string(sec) + "s" : std::to_string(sec) + "s";
}

}  // namespace

bool output_folder_free(const std::string& dir, const std::string& scene_dir) {
    std::error_code ec;
    if (!fs::exists(dir, ec)) return true;
    if (!fs::is_directory(dir, ec)) return false;
    for (const auto& e : fs::directory_iterator(dir, ec)) {
        std::error_code eq;
        if (scene_dir.empty() || !fs::equivalent(e.path(), scene_dir, eq)) return false;
    }
    return !ec;
}

FitSummary fit(const FitOptions& o) {
    using clock = std::chrono::steady_clock;
    const auto t_start = clock::now();
    const TrainConfig& cfg = o.config;
    cfg.validate();
    if (o.output_dir.empty()) throw InputError("fit needs an output folder (-o MODEL_DIR)");
    const fs::path out = fs::absolute(o.output_dir);
    const fs::path ckpt = out / "checkpoint";
    std::error_code ec;
    if (o.resume) {
        if (!fs::is_regular_file(ckpt / "state.json", ec))
            throw InputError("--resume: " + out.string() + " holds no checkpoint (checkpoint/state.json)");
    } else if (!output_folder_free(out.string(), o.scene_dir)) {
        throw InputError("output folder " + out.string() + " exists and is not empty (use --resume to continue a fit)");
    }
    fs::create_directories(out, ec);
    if (ec) throw InputError("cannot create " + out.string() + ": " + ec.message());

    Runtime rt(o.device);
    Scene scene = load_scene(o.scene_dir);
    auto say = [&](const std::string& s) {
        if (!o.quiet) std::fprintf(stderr, "fit: %s\n", s.c_str());
    };
    say("scene " + o.scene_dir + ": " + std::to_string(scene.frames) + " frames at " + std::to_string(scene.width) + "x" +
        std::to_string(scene.height) + " on " + rt.device().label());
    if (cfg.use_depth && cfg.depth_from_masks && layered_depth_from_masks(scene))
        say("no depth prior: a layered depth from the masks (objects in front of the background)");
    else if (!scene.has_depth() || !cfg.use_depth)
        say("warning: no depth term (no depth prior and no masks, or --no-depth): which surface is in front is learned "
            "from the frames alone");

    std::mt19937 rng(cfg.seed);
    std::vector<int> order;
    int start = 0;
    std::string how;
    HostModel init;
    nlohmann::json state;
    if (o.resume) {
        std::ifstream in(ckpt / "state.json");
        state = nlohmann::json::parse(in);
        init = load_model((ckpt / "model").string());
        start = state.at("step");
        std::stringstream rs(state.at("rng").get<std::string>());
        rs >> rng;
        order = state.at("order").get<std::vector<int>>();
        how = state.value("init", std::string("checkpoint"));
        say("resuming at step " + std::to_string(start) + " with " + std::to_string(init.count) + " Gaussians");
    } else {
        init = initialise_model(rt, scene, cfg, &how);
        say("initialised from " + how);
    }
    FitState st(rt, scene, cfg, init);
    if (o.resume) {
        auto groups = param_groups(st.model_config());
        for (size_t gi = 0; gi < groups.size(); ++gi)
            for (int mv = 0; mv < 2; ++mv) {
                auto a = io::read_npy((ckpt / (std::string("adam_") + (mv ? "v_" : "m_") + groups[gi].name + ".npy")).string());
                if (a.data.size() != st.count() * (size_t)groups[gi].width) throw InputError("checkpoint Adam state does not match the model");
                if (!a.data.empty()) rt.write(st.moments()[gi * 2 + mv], a.data);
            }
        st.restore_resume_state(ckpt, state);
    }

    // log.jsonl: appended on resume (lines past the checkpoint's step are dropped first).
    std::vector<std::pair<int, std::vector<float>>> curve;
    {
        std::vector<std::string> keep;
        std::ifstream in(out / "log.jsonl");
        std::string line;
        while (o.resume && std::getline(in, line)) {
            try {
                auto j = nlohmann::json::parse(line);
                if (j.at("step").get<int>() > start) break;
                curve.push_back({j.at("step").get<int>(), {j.at("l1").get<float>(), j.at("ssim").get<float>(), j.at("mse").get<float>()}});
                keep.push_back(line);
            } catch (...) {
                break;
            }
        }
        std::ofstream rewrite(out / "log.jsonl", std::ios::trunc);
        for (const auto& l : keep) rewrite << l << "\n";
    }
    std::ofstream log(out / "log.jsonl", std::ios::app);

    const auto t_loop = clock::now();
    const double loop_seconds_before = o.resume ? state.value("seconds", 0.0) : 0.0;
    auto train_seconds_now = [&] {
        return loop_seconds_before + std::chrono::duration<double>(clock::now() - t_loop).count();
    };
    auto save_checkpoint = [&](int step) {
        const fs::path tmp = out / "checkpoint.tmp";
        fs::remove_all(tmp, ec);
        const HostModel m = download_model(rt, st.params(), st.model_config());
        save_model((tmp / "model").string(), m);
        auto groups = param_groups(st.model_config());
        for (size_t gi = 0; gi < groups.size(); ++gi)
            for (int mv = 0; mv < 2; ++mv) {
                auto v = rt.read(st.moments()[gi * 2 + mv], st.count() * (size_t)groups[gi].width);
                io::write_npy((tmp / (std::string("adam_") + (mv ? "v_" : "m_") + groups[gi].name + ".npy")).string(),
                              {st.count(), (size_t)groups[gi].width}, v.data());
            }
        std::stringstream rs;
        rs << rng;
        nlohmann::json s = {{"step", step}, {"rng", rs.str()}, {"order", order}, {"gaussians", st.count()},
                            {"config", cfg.to_json()}, {"init", how}, {"seconds", train_seconds_now()}};
        st.save_resume_state(tmp, s);
        write_json_atomic(tmp / "state.json", s);
        const fs::path old = out / "checkpoint.old";
        fs::remove_all(old, ec);
        if (fs::exists(ckpt)) fs::rename(ckpt, old, ec);
        fs::rename(tmp, ckpt, ec);
        if (ec) throw InputError("cannot write the checkpoint into " + ckpt.string() + ": " + ec.message());
        fs::remove_all(old, ec);
    };

    bool pending = false;
    int pending_step = 0;
    auto flush_losses = [&](bool print) {
        if (!pending) return;
        const auto v = st.losses();
        pending = false;
        if (v.size() < 8) return;
        const double secs = train_seconds_now();
        const double psnr = psnr_from_mse(v[2]);
        const double loss = ImageLoss::loss(v[0], v[1]);
        nlohmann::json j = {{"step", pending_step}, {"loss", loss}, {"l1", v[0]}, {"ssim", v[1]}, {"mse", v[2]},
                            {"psnr", psnr}, {"depth", v[3]}, {"flow", v[4]}, {"label", v[5]}, {"feature", v[6]}, {"arap", v[7]},
                            {"gflow", v.size() > 8 ? v[8] : 0.f}, {"gaussians", st.count()}, {"seconds", secs}};
        log << j.dump() << "\n";
        log.flush();
        curve.push_back({pending_step, {v[0], v[1], v[2]}});
        if (print && !o.quiet) {
            const double done = pending_step - start;
            const double rate = done / std::max(1e-9, std::chrono::duration<double>(clock::now() - t_loop).count());
            std::fprintf(stderr,
                         "\rstep %d/%d  %.1f it/s  loss %.4f (l1 %.4f ssim %.3f depth %.4f flow %.4f arap %.2g)  PSNR %.2f  %zu G  "
                         "ETA %s   ",
                         pending_step, cfg.iters, rate, loss, v[0], v[1], v[3], v[4], v[7], psnr, st.count(),
                         duration((cfg.iters - pending_step) / std::max(rate, 1e-9)).c_str());
        }
    };

    for (int it = start; it < cfg.iters; ++it) {
        st.step(it, rng, order);
        const int done = it + 1;
        if (done % cfg.log_every == 0 || done == cfg.iters) {
            flush_losses(done % cfg.progress_every < cfg.log_every);
            st.request_losses();
            pending = true;
            pending_step = done;
        }
        if (done >= cfg.densify_from && done < st.densify_until() && done % cfg.densify_every == 0) st.densify(done);
        if (cfg.opacity_reset_every > 0 && done % cfg.opacity_reset_every == 0 && done < st.densify_until())
            st.reset_opacity(done);
        if (done % cfg.checkpoint_every == 0 && done < cfg.iters) {
            flush_losses(false);
            save_checkpoint(done);
        }
    }
    flush_losses(true);
    if (!o.quiet) std::fprintf(stderr, "\n");
    log.close();
    const double train_seconds = train_seconds_now();

    std::vector<double> per_frame;
    const auto [psnr, ssim] = st.evaluate(&per_frame);
    const HostModel final_model = download_model(rt, st.params(), st.model_config());
    nlohmann::json fitinfo = {{"iterations", cfg.iters}, {"init", how}, {"config", cfg.to_json()}};
    save_model((out / "model").string(), final_model, &fitinfo);
    save_checkpoint(cfg.iters);
    write_curve(out / "loss.png", curve);
    {  // a preview of the middle frame
        const int t = scene.frames / 2;
        auto planar = st.render(t);
        const size_t hw = (size_t)scene.width * scene.height;
        std::vector<uint8_t> px(hw * 3);
        for (size_t p = 0; p < hw; ++p)
            for (int c = 0; c < 3; ++c) px[p * 3 + c] = (uint8_t)std::lround(std::clamp(planar[c * hw + p], 0.f, 1.f) * 255.f);
        io::write_png_u8((out / "render_mid.png").string(), scene.width, scene.height, 3, px.data());
    }
    FitSummary sum;
    sum.psnr = psnr;
    sum.ssim = ssim;
    sum.seconds = std::chrono::duration<double>(clock::now() - t_start).count();
    sum.iterations = cfg.iters;
    sum.gaussians = st.count();
    sum.device = rt.device().name;
    nlohmann::json sj = {{"psnr", psnr}, {"ssim", ssim}, {"seconds", sum.seconds}, {"train_seconds", train_seconds},
                         {"iterations", cfg.iters}, {"gaussians", sum.gaussians}, {"device", sum.device},
                         {"platform", rt.device().platform_name}, {"scene", fs::absolute(o.scene_dir).string()},
                         {"frames", scene.frames}, {"width", scene.width}, {"height", scene.height},
                         {"init", how}, {"per_frame_psnr", per_frame}, {"config", cfg.to_json()},
                         {"priors", {{"depth", scene.has_depth()}, {"depth_source", scene.has_depth() ? scene.depth_source : "none"}, {"tracks", scene.has_tracks()},
                                     {"masks", scene.objects > 0}, {"features", scene.feature_channels > 0}}}};
    write_json_atomic(out / "summary.json", sj);
    say("PSNR " + fmt("%.2f", psnr) + " dB, SSIM " + fmt("%.4f", ssim) + ", " + std::to_string(sum.gaussians) +
        " Gaussians, " + duration(sum.seconds) + "; wrote " + out.string());
    return sum;
}

}  // namespace vgr
