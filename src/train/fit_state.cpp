// Owns: FitState (fit_state.hpp): the device state of a fit, the launch order of one training step and its
// test entry points, the optimiser's learning rates by parameter group, evaluation and previews.
#include "train/fit_state.hpp"

#include <algorithm>
#include <cmath>
#include <limits>
#include <numeric>

#include "train/init.hpp"

namespace vgr {

namespace {

cl_float16 identity_view() {
    cl_float16 v{};
    v.s[0] = v.s[4] = v.s[8] = 1.f;
    return v;
}

AdamParams adam_params(const TrainConfig& cfg) {
    AdamParams a;
    a.selective = cfg.adam_selective;
    return a;
}

}  // namespace

int pair_frame(int t1, int T, float near_share, int near_range, std::mt19937& rng) {
    if (T <= 1) return t1;
    if (near_share <= 0.f || rng() / 4294967296.0 >= near_share) return (int)(rng() % (uint32_t)T);
    const int R = std::max(1, std::min(near_range, T - 1));
    int d = 1 + (int)(rng() % (uint32_t)R);
    if (rng() & 1u) d = -d;
    const int t2 = t1 + d >= 0 && t1 + d < T ? t1 + d : t1 - d;  // reflected at the clip's ends
    return std::clamp(t2, 0, T - 1);
}

FitState::FitState(Runtime& rt, const Scene& s, const TrainConfig& cfg, const HostModel& init)
    : rt_(rt), s_(s), cfg_(cfg), mc_(init.config), adam_(rt, adam_params(cfg)), image_loss_(rt, s.width, s.height),
      depth_loss_(rt, s.width, s.height), attr_loss_(rt, (size_t)s.width * s.height), densifier_(rt, cfg, init.config),
      sums_(rt, 64) {
    const int W = s.width, H = s.height;
    hw_ = (size_t)W * H;
    const bool flow = cfg.use_flow && cfg.w_flow > 0 && s.has_tracks() && s.frames > 1;
    F_ = flow ? 2 : 0;
    A_ = mc_.attributes();
    C_ = F_ + A_;
    SplatConfig sc;
    sc.width = W;
    sc.height = H;
    use_basis(sc, mc_);
    sc.C = C_;
    sc.depth_detached = cfg.depth_detached;
    if (cfg.labels_attached && mc_.labels > 0 && mc_.labels <= kMaxAttached && cfg.use_labels) {
        sc.attached_first = F_;  // the label channels follow the flow's position channels (train/extras.cl)
        sc.attached_count = mc_.labels;
    }
    sc.coef_grads = false;  // formed inside Adam from the gradients at t1 and t2 (optimise())
    if (cfg.deterministic) sc.grad_reduce = GradReduce::Records;
    engine_ = std::make_unique<SplatEngine>(rt, sc);
    cam_.bg = {mc_.background[0], mc_.background[1], mc_.background[2]};
    cam_.bg_depth = mc_.background_depth;
    const std::string traj = "-DTRAJ_P=" + std::to_string(mc_.P) + " -DTRAJ_L=" + std::to_string(mc_.L);
    k_build_ = rt.kernel("train/extras.cl", "build_extras", traj);
    k_pos2_ = rt.kernel("train/extras.cl", "eval_positions", traj);
    k_extras_bwd_ = rt.kernel("train/extras.cl", "extras_backward", traj);
    if (cfg.use_arap && cfg.w_arap > 0 && s.frames > 1) arap_.emplace(rt, mc_, cfg);
    basis1_ = rt.alloc<float>((size_t)std::max(mc_.nb(), 1), "basis1");
    basis2_ = rt.alloc<float>((size_t)std::max(mc_.nb(), 1), "basis2");
    {  // The basis at every frame, uploaded once: a step copies its rows on the device (no host write).
        const size_t nb = (size_t)mc_.nb();
        std::vector<float> table(std::max<size_t>(nb * (size_t)s.frames, 1), 0.f);
        for (int t = 0; t < s.frames; ++t) {
            const auto b = trajectory_basis(mc_.P, mc_.L, mc_.tau(t));
            std::copy(b.begin(), b.end(), table.begin() + (long)(nb * (size_t)t));
        }
        basis_table_ = rt.upload(table, "basis_table");
    }
    zeros_ = rt.alloc<float>(2, "zeros");
    rt.fill(zeros_, 0.f);
    ones_ = rt.upload(std::vector<float>{1.f}, "ones");
    wg_ = std::min<size_t>(64, rt.device().max_work_group_size);

    targets_ = std::make_unique<FrameTargets>(rt, s, mc_.labels, mc_.features > 0);
    if (mc_.labels > 0)
        for (int t = 0; t < s.frames; ++t) {
            const auto w = label_pixel_weights(s.label_ids.empty() ? std::vector<uint8_t>{} : s.label_ids[(size_t)t],
                                               mc_.labels, cfg.label_balance);
            label_w_.push_back(rt.upload(w, "label.pix_w"));
        }
    if (mc_.features > 0) feature_w_ = rt.upload(std::vector<float>(2 * (size_t)mc_.features, 1.f), "feature.pix_w");
    const bool layers = s.has_depth() && (s.depth_source == "masks" || s.depth_source == "occlusions");
    depth_metric_ = cfg.use_depth && layers && !cfg.mask_depth_loss && cfg.w_mask_depth > 0;
    depth_w_ = depth_metric_ ? cfg.w_mask_depth : cfg.w_depth;
    use_depth_ = depth_metric_ || (cfg.use_depth && cfg.w_depth > 0 && s.has_depth() && (!layers || cfg.mask_depth_loss));
    if (depth_metric_)
        for (auto& z : lifted_depths(s)) depth_n_.push_back(rt.upload(z, "depth.prior_lifted"));
    else if (use_depth_)
        for (int t = 0; t < s.frames; ++t) {
            auto raw = rt.upload(s.depth[t], "depth.prior");
            auto nd = rt.alloc<float>(hw_, "depth.prior_n");
            depth_loss_.normalize(raw, nullptr, nd);
            depth_n_.push_back(std::move(nd));
        }
    // The two track terms are independent: the pixel flow term (--no-flow) and the per-Gaussian motion term
    // (--no-gflow) each need only the tracks.
    const bool gflow = cfg.use_gflow && cfg.w_gflow > 0 && s.has_tracks() && s.frames > 1;
    if (flow || gflow)
        for (const auto& [q, tr] : s.tracks) tracks_[q] = rt.upload(tr, "tracks");
    if (flow) flow_.emplace(rt, W, H, s.frames, (size_t)s.track_points, cfg.flow_min_alpha);
    if (gflow) {
        // The lifted depths span [0.5, 2] (initialise_model); without a depth prior every z starts at 1
        // and nothing tells front from back: no depth test then.
        const float z_margin = s.has_depth() ? cfg.gflow_margin * 1.5f : 1e30f;
        gflow_.emplace(rt, s, mc_, cfg.flow_min_alpha, z_margin, cfg.gflow_max_spread);
    }
    // The mask term reads the model's labels: on where the scene's masks are the label channels.
    if (cfg.use_gmask && cfg.w_gmask > 0 && mc_.labels > 0 && mc_.labels == s.objects && !s.label_ids.empty())
        gmask_.emplace(rt, s, mc_, cfg.gmask_range);
    if (cfg.w_smooth > 0 && s.frames > 1 && mc_.nb() > 0) smooth_.emplace(rt, mc_);
    if (cfg.use_order && cfg.w_order > 0 && !s.order_pairs.empty()) order_.emplace(rt, s);
    up_ = RenderGrads::allocate(rt, sc);
    set_model(init);
}

void FitState::set_model(const HostModel& m) {
    count_ = m.count;
    cap_ = std::max<size_t>(m.count, 1);
    params_ = upload_model(rt_, m, cap_);
    allocate_step_arrays(cap_);
    densifier_.reserve(cap_);
    moments_.clear();
    for (const auto& g : param_groups(mc_)) {
        AdamMoments mo;
        mo.m = rt_.alloc<float>(cap_ * (size_t)g.width, std::string("adam.m.") + g.name);
        mo.v = rt_.alloc<float>(cap_ * (size_t)g.width, std::string("adam.v.") + g.name);
        rt_.fill(mo.m, 0.f);
        rt_.fill(mo.v, 0.f);
        moments_.push_back(std::move(mo));
    }
    rebuild_views();
}

// The arrays a step needs per Gaussian besides the parameters and moments. The gradients of the trajectory
// coefficients are not stored (grads_.pos_coefs, rot_coefs stay empty): grads_.means and v_mu2_ hold the
// gradients on the position at t1 and t2, grads_.quats the one on the rotation at t1, and Adam forms the
// coefficients' gradients from them (kernels/optim/adam_traj.cl).
void FitState::allocate_step_arrays(size_t cap) {
    SplatConfig sc;
    sc.P = 0;
    sc.L = 0;
    sc.C = A_;
    grads_ = GaussianBuffers::allocate(rt_, sc, cap, "grad");
    v_mu2_ = rt_.alloc<float>(cap * 3, "grad.mu_t2");
    pos2_ = rt_.alloc<float>(cap * 3, "train.positions_t2");
    rt_.fill(v_mu2_, 0.f);
    full_grads_ = GaussianBuffers();
    extras_ = rt_.alloc<float>(cap * (size_t)C_, "extras");
    v_extras_ = rt_.alloc<float>(cap * (size_t)C_, "v_extras");
    grad2d_ = rt_.alloc<float>(cap, "grad2d");
    if (gflow_) gflow_->reserve(cap);
    if (gmask_) gmask_->reserve(cap);
}

// The engine's argument sets: the model's arrays with the assembled extra channels.
void FitState::rebuild_views() {
    grads_.count = count_;
    params_.count = count_;
    render_in_ = params_.view(extras_, count_);
    render_grad_ = grads_.view(v_extras_, count_);
}

void FitState::write_bases(int t1, int t2) {
    // basis1: the render, the Gaussian motion term and ARAP; basis2: the position channels (flow), the
    // Gaussian motion term and ARAP. Rows of the table, copied on the device.
    const size_t nb = (size_t)mc_.nb();
    if (nb == 0) return;
    rt_.copy(basis_table_, basis1_, nb, nb * (size_t)t1);
    rt_.copy(basis_table_, basis2_, nb, nb * (size_t)t2);
}

FitState::Ran FitState::pass(int t1, int t2, bool backward) {
    Ran ran;
    const cl_float16 view = identity_view();
    const uint32_t n = (uint32_t)count_;
    const bool tracks = tracks_.count(t1) > 0;
    if (F_ > 0 || (gflow_ && tracks)) {
        // The positions at t2, once: the position channels and the Gaussian motion term read them.
        StageScope stage(rt_, "extras");
        k_pos2_.args(n, params_.means, params_.pos_coefs, basis2_, pos2_);
        rt_.launch(k_pos2_, Range(round_up(std::max<size_t>(n, 1), wg_)), Range(wg_));
    }
    if (C_ > 0) {
        StageScope stage(rt_, "extras");
        k_build_.args(n, s_.width, s_.height, view, F_, A_, pos2_, params_.extras, extras_);
        rt_.launch(k_build_, Range(round_up(std::max<size_t>(n, 1), wg_)), Range(wg_));
    }
    {
        StageScope stage(rt_, "render");
        engine_->forward(render_in_, cam_, (float)mc_.tau(t1), basis1_);
    }
    {
        StageScope stage(rt_, "image_loss");
        image_loss_.compute(engine_->color(), targets_->frame(t1), cfg_.w_render, up_.color, false);
    }
    {
        StageScope stage(rt_, "depth_loss");
        if (depth_metric_) depth_loss_.compute_metric(engine_->depth(), depth_n_[t1], nullptr, depth_w_, up_.depth, false);
        else if (use_depth_) depth_loss_.compute(engine_->depth(), depth_n_[t1], nullptr, depth_w_, up_.depth, false);
        else rt_.fill(up_.depth, 0.f);
        rt_.fill(up_.alpha, 0.f);
        if (C_ > 0) rt_.fill(up_.extras, 0.f);
    }
    if (order_ && order_->has(t1)) {
        StageScope stage(rt_, "order_loss");
        // The lifted depths span [0.5, 2] (initialise_model): the margin is a fraction of that range.
        order_->compute(t1, engine_->depth(), cfg_.w_order, cfg_.order_margin * 1.5f, up_.depth);
        ran.order = true;
    }
    if (flow_ && tracks) {
        StageScope stage(rt_, "flow_loss");
        flow_->compute(t1, t2, tracks_.at(t1), engine_->extras(), engine_->alpha(), cfg_.w_flow, up_.extras);
        ran.flow = true;
    }
    if (A_ > 0) {
        StageScope stage(rt_, "attribute_loss");
        if (mc_.labels > 0 && cfg_.w_label > 0)
            attr_loss_.compute(engine_->extras(), F_, mc_.labels, targets_->labels(t1), label_w_.at((size_t)t1), cfg_.w_label,
                               AttributeLoss::Labels, up_.extras);
        if (mc_.features > 0 && cfg_.w_feature > 0)
            attr_loss_.compute(engine_->extras(), F_ + mc_.labels, mc_.features, targets_->features(t1), feature_w_, cfg_.w_feature,
                               AttributeLoss::Features, up_.extras);
    }

    if (backward) {
        StageScope stage(rt_, "render_backward");
        engine_->backward(render_in_, up_, render_grad_, grad2d_);
        rt_.fill(v_mu2_, 0.f, 3 * (size_t)n);
        if (C_ > 0) {
            k_extras_bwd_.args(n, s_.width, s_.height, view, F_, A_, v_extras_, v_mu2_, grads_.extras);
            rt_.launch(k_extras_bwd_, Range(round_up(std::max<size_t>(n, 1), wg_)), Range(wg_));
        }
    }
    if (gflow_ && tracks) {
        StageScope stage(rt_, "gauss_flow_loss");
        gflow_->compute(t1, t2, tracks_.at(t1), count_, engine_->positions(), pos2_, engine_->depth(), engine_->alpha(),
                        cfg_.w_gflow, grads_.means, v_mu2_);
        ran.gflow = count_ > 0;
    }
    if (gmask_ && count_ > 0) {
        // At t2, a frame drawn on every step: the rendered frame t1 already holds the label loss.
        StageScope stage(rt_, "gauss_mask_loss");
        gmask_->compute(t2, params_, count_, basis2_, cfg_.w_gmask, v_mu2_);
        ran.gmask = true;
    }
    if (arap_runs()) {
        StageScope stage(rt_, "arap");
        arap_->compute(params_, basis1_, basis2_, grads_.means, v_mu2_);
        ran.arap = true;
    }
    if (smooth_ && count_ > 0) {
        StageScope stage(rt_, "smooth");
        smooth_->compute(params_, count_, cfg_.w_smooth);
        ran.smooth = true;
    }
    return ran;
}

void FitState::step(int it, std::mt19937& rng, std::vector<int>& order) {
    const int T = s_.frames;
    if (it % T == 0 || order.empty()) {
        order.resize(T);
        std::iota(order.begin(), order.end(), 0);
        std::shuffle(order.begin(), order.end(), rng);
    }
    const int t1 = order[it % T];
    // t2 is drawn on every step: the flow term runs where t1 has query points, ARAP on every step (it
    // compares the neighbourhoods at t1 and t2, so a step with t2 = t1 would hold no ARAP term at all).
    const int t2 = pair_frame(t1, T, cfg_.pair_near, cfg_.pair_near_range, rng);
    {
        StageScope stage(rt_, "basis");
        write_bases(t1, t2);
    }
    // Neighbours rebuilt every arap_every steps (and after densification) at the step's t1.
    if (arap_runs() && arap_->due(it)) {
        StageScope stage(rt_, "arap_rebuild");
        arap_->rebuild(params_, count_, cap_, basis1_, rng);
    }
    pass(t1, t2, true);
    {
        StageScope stage(rt_, "densify_stats");
        densifier_.accumulate(grad2d_, count_);
    }
    StageScope stage(rt_, "adam");
    optimise(it + 1);
}

void FitState::gradient(int t1, int t2) {
    write_bases(t1, t2);
    const Ran ran = pass(t1, t2, true);
    // Every group's gradient in full, formed as optimise() forms it.
    if (full_grads_.means.size() < grads_.means.size()) {
        SplatConfig sc;
        use_basis(sc, mc_);
        sc.C = A_;
        full_grads_ = GaussianBuffers::allocate(rt_, sc, cap_, "grad.full");
    }
    full_grads_.count = count_;
    for (const auto& g : param_groups(mc_)) {
        const size_t len = count_ * (size_t)g.width;
        if (len == 0) continue;
        auto& out = group_buffer(full_grads_, g.group);
        if (auto tg = traj_grad(g.group, ran.smooth)) adam_.expand(*tg, count_, out);
        else rt_.copy(group_buffer(grads_, g.group), out, len);
    }
}

std::optional<TrajGrad> FitState::traj_grad(Group g, bool smooth) const {
    TrajGrad tg;
    switch (g) {
        case Group::Means:  // dL/dmean = dL/dmu(t1) + dL/dmu(t2)
            tg.ga = &grads_.means, tg.gb = &v_mu2_, tg.wa = &ones_, tg.wb = &ones_, tg.nb = 1, tg.comps = 3;
            return tg;
        case Group::PosCoefs:
            tg.ga = &grads_.means, tg.gb = &v_mu2_, tg.wa = &basis1_, tg.wb = &basis2_, tg.nb = mc_.nb(), tg.comps = 3;
            if (smooth && smooth_) tg.gs = &smooth_->gradient();
            return tg;
        case Group::RotCoefs:  // the rotation is rendered at t1 only
            tg.ga = &grads_.quats, tg.wa = &basis1_, tg.nb = mc_.nb_rot(), tg.comps = 4;  // basis1_'s first nb_rot()
            return tg;
        default: return std::nullopt;
    }
}

void FitState::rebuild_arap(int t1, std::mt19937& rng) {
    if (!arap_runs()) return;
    write_bases(t1, t1);
    arap_->rebuild(params_, count_, cap_, basis1_, rng);
}

StepLoss FitState::loss(int t1, int t2) {
    write_bases(t1, t2);
    const Ran ran = pass(t1, t2, false);
    StepLoss l;
    const auto img = rt_.read(image_loss_.terms());
    l.render = cfg_.w_render * ImageLoss::loss(img[0], img[1]);
    if (use_depth_) l.depth = depth_w_ * (double)rt_.read(depth_loss_.terms(), 1)[0];
    if (ran.flow) l.flow = cfg_.w_flow * (double)rt_.read(flow_->stats(), 1)[0];
    if (ran.gflow) l.gflow = cfg_.w_gflow * (double)rt_.read(gflow_->stats(), 1)[0];
    if (ran.gmask) l.gmask = cfg_.w_gmask * (double)rt_.read(gmask_->stats(), 1)[0];
    if (ran.order) l.order = cfg_.w_order * (double)rt_.read(order_->stats(), 1)[0];
    const auto attr = rt_.read(attr_loss_.values());
    if (mc_.labels > 0 && cfg_.w_label > 0) l.label = cfg_.w_label * (double)attr[0];
    if (mc_.features > 0 && cfg_.w_feature > 0) l.feature = cfg_.w_feature * (double)attr[1];
    if (ran.arap) l.arap = rt_.read(arap_->energy())[0];
    if (ran.smooth) l.smooth = rt_.read(smooth_->energy())[0];
    return l;
}

void FitState::optimise(int t) {
    const float lr_pos = (float)exponential_lr(cfg_.lr_pos0, cfg_.lr_pos1, t, cfg_.iters);
    const float lr_poly = (float)exponential_lr(cfg_.lr_poly0, cfg_.lr_poly1, t, cfg_.iters);
    const float lr_four = (float)exponential_lr(cfg_.lr_fourier0, cfg_.lr_fourier1, t, cfg_.iters);
    const bool smooth = smooth_ && count_ > 0;
    for (const auto& g : param_groups(mc_)) {
        const size_t len = count_ * (size_t)g.width;
        if (len == 0) continue;
        auto& p = group_buffer(params_, g.group);
        const auto& gr = group_buffer(grads_, g.group);
        const auto tg = traj_grad(g.group, smooth);
        AdamMoments& mo = moments(g.group);
        const int slot = (int)g.group;
        switch (g.group) {
            // Trajectory coefficients: polynomial columns (P rows of 3 or 4 components), then Fourier.
            // The group's numerical-guard slot is its Group value (flags(), docs/training.md).
            // Their gradients in compact form (traj_grad()), formed inside the update.
            case Group::PosCoefs:
            case Group::RotCoefs: adam_.step_traj(p, *tg, mo.m, mo.v, count_, mc_.P, lr_poly, lr_four, t, slot); break;
            case Group::Means: adam_.step_traj(p, *tg, mo.m, mo.v, count_, 1, lr_pos, lr_pos, t, slot); break;
            case Group::Quats: adam_.step(p, gr, mo.m, mo.v, len, cfg_.lr_rot, t, slot); break;
            case Group::LogScales: adam_.step(p, gr, mo.m, mo.v, len, cfg_.lr_scale, t, slot); break;
            case Group::Opacity: adam_.step(p, gr, mo.m, mo.v, len, cfg_.lr_opacity, t, slot); break;
            case Group::Colors: adam_.step(p, gr, mo.m, mo.v, len, cfg_.lr_color, t, slot); break;
            case Group::Attributes: adam_.step(p, gr, mo.m, mo.v, len, cfg_.lr_attr, t, slot); break;
        }
    }
}

void FitState::request_losses() {
    sums_.gather(image_loss_.terms(), 3);
    sums_.gather(depth_loss_.terms(), 1);
    if (flow_) sums_.gather(flow_->stats(), 1);
    sums_.gather(attr_loss_.values(), 2);
    sums_.gather(arap_ ? arap_->energy() : zeros_, 1);
    sums_.gather(gflow_ ? gflow_->stats() : zeros_, 1);
    sums_.gather(smooth_ ? smooth_->energy() : zeros_, 1);
    sums_.gather(gmask_ ? gmask_->stats() : zeros_, 1);
    sums_.gather(order_ ? order_->stats() : zeros_, 1);
    sums_.gather(adam_.flags(), 3 * kGroupCount);
    sums_.start_read();
}

std::vector<float> FitState::losses() {
    auto v = sums_.wait();
    if (v.size() >= 3 * (size_t)kGroupCount) {
        flags_.assign(v.end() - 3 * kGroupCount, v.end());
        v.resize(v.size() - 3 * kGroupCount);
    }
    if (!flow_ && !v.empty()) v.insert(v.begin() + 4, 0.f);
    if (!use_depth_ && v.size() > 3) v[3] = 0.f;
    losses_ = v;
    return v;
}

namespace {

// The earliest step any flag holds, and what went non-finite then: values that already were (the origin),
// else gradients, else updates.
std::string describe_flags(const std::vector<float>& flags, const ModelConfig& mc) {
    float first = 0;
    for (float f : flags)
        if (f > 0 && (first == 0 || f < first)) first = f;
    if (first == 0) return {};
    static const char* what[] = {"values in", "gradients of", "updated values in"};
    for (int k = 0; k < 3; ++k) {
        std::string groups;
        for (const auto& g : param_groups(mc)) {
            const size_t s = 3 * (size_t)g.group + k;
            if (s < flags.size() && flags[s] == first) groups += std::string(groups.empty() ? "'" : ", '") + g.name + "'";
        }
        if (!groups.empty())
            return "non-finite " + std::string(what[k]) + " " + groups + " first at step " + std::to_string((int)first);
    }
    return {};
}

}  // namespace

std::string FitState::numeric_problem() const {
    if (auto f = describe_flags(flags_, mc_); !f.empty()) return f;
    static const char* names[] = {"l1", "ssim", "mse", "depth", "flow", "label", "feature", "arap", "gflow", "smooth", "gmask", "order"};
    for (size_t i = 0; i < losses_.size() && i < 12; ++i)
        if (!std::isfinite(losses_[i])) return std::string("a non-finite loss term '") + names[i] + "'";
    return {};
}

void FitState::poison(Group g) {
    auto& b = group_buffer(params_, g);
    if (b.size() > 0) rt_.fill(b, std::numeric_limits<float>::quiet_NaN(), 1);
}

std::string FitState::numeric_problem_now() {
    return describe_flags(rt_.read(adam_.flags(), 3 * (size_t)kGroupCount), mc_);
}

void FitState::densify(int it) {
    const size_t old_cap = cap_;
    if (!densifier_.densify(it, params_, moments_, count_, cap_)) return;
    if (cap_ != old_cap) allocate_step_arrays(cap_);
    rebuild_views();
    if (arap_) arap_->mark_stale();  // node and neighbour indices refer to the old arrays
}

void FitState::reset_opacity(int it) { densifier_.reset_opacity(it, params_, moments(Group::Opacity), count_); }

std::pair<double, double> FitState::evaluate(std::vector<double>* per_frame_psnr) {
    double psnr = 0, ssim = 0;
    if (C_ > 0) rt_.fill(extras_, 0.f);
    for (int t = 0; t < s_.frames; ++t) {
        engine_->forward(render_in_, cam_, (float)mc_.tau(t));
        image_loss_.evaluate(engine_->color(), targets_->frame(t));
        const auto terms = rt_.read(image_loss_.terms());
        const double p = psnr_from_mse(terms[2]);
        psnr += p;
        ssim += terms[1];
        if (per_frame_psnr) per_frame_psnr->push_back(p);
    }
    return {psnr / s_.frames, ssim / s_.frames};
}

std::vector<float> FitState::render(int t) {
    if (C_ > 0) rt_.fill(extras_, 0.f);
    engine_->forward(render_in_, cam_, (float)mc_.tau(t));
    return rt_.read(engine_->color());
}

}  // namespace vgr
