// Owns: the host side of densification (densify.hpp): statistics, decisions, the compaction of the
// parameter and Adam arrays and the opacity reset, as launches of kernels/train/densify.cl.
#include "train/densify.hpp"

#include <algorithm>

namespace vgr {

Densifier::Densifier(Runtime& rt, const TrainConfig& cfg, const ModelConfig& mc)
    : rt_(rt), cfg_(cfg), mc_(mc), sort_(rt) {
    wg_ = std::min<size_t>(64, rt.device().max_work_group_size);
    k_stats_ = rt.kernel("train/densify.cl", "densify_stats");
    k_decide_ = rt.kernel("train/densify.cl", "densify_decide");
    k_copy_ = rt.kernel("train/densify.cl", "densify_copy");
    k_split_ = rt.kernel("train/densify.cl", "densify_split");
    k_reset_ = rt.kernel("train/densify.cl", "opacity_reset");
}

void Densifier::reserve(size_t cap) {
    accum_ = rt_.alloc<float>(cap, "densify.accum");
    denom_ = rt_.alloc<float>(cap, "densify.denom");
    rt_.fill(accum_, 0.f);
    rt_.fill(denom_, 0.f);
    action_ = rt_.alloc<uint8_t>(cap, "densify.action");
    dcount_ = rt_.alloc<uint32_t>(cap, "densify.count");
    doffset_ = rt_.alloc<uint32_t>(cap, "densify.offset");
}

void Densifier::accumulate(const Buffer<float>& grad2d, size_t count) {
    const uint32_t n = (uint32_t)count;
    k_stats_.args(n, grad2d, accum_, denom_);
    rt_.launch(k_stats_, Range(round_up(std::max<size_t>(n, 1), wg_)), Range(wg_));
}

void Densifier::copy_rows(const Buffer<float>& src, Buffer<float>& dst, int width, int moments, size_t count) {
    k_copy_.args((uint32_t)count, width, moments, action_, doffset_, src, dst);
    rt_.launch(k_copy_, Range(round_up(std::max<size_t>(count, 1), wg_)), Range(wg_));
}

bool Densifier::densify(int it, GaussianBuffers& params, std::vector<AdamMoments>& moments, size_t& count,
                        size_t& cap) {
    const bool grow = it < until();
    const uint32_t n = (uint32_t)count;
    const float split_scale = cfg_.percent_dense * 2.0f;  // the canonical space spans [-1, 1]
    auto decide = [&](int g) {
        // The statistic carries the render loss weight (5 in the paper, 1 in 3DGS, whose 2e-4 this is).
        // After an opacity reset (to 0.01, below min_opacity 0.05) opacities need steps to recover:
        // no opacity pruning in the `opacity_grace` steps that follow one (docs/training.md).
        const bool grace = last_reset_ >= 0 && it - last_reset_ < cfg_.opacity_grace;
        k_decide_.args(n, cfg_.grad_threshold * std::max(cfg_.w_render, 1e-6f), split_scale,
                       grace ? 0.f : cfg_.min_opacity, cfg_.max_scale, g, accum_, denom_, params.log_scales,
                       params.opacity_logits, action_, dcount_);
        rt_.launch(k_decide_, Range(round_up(n, wg_)), Range(wg_));
        return sort_.scan(dcount_, doffset_, n, true);
    };
    uint32_t total = decide(grow ? 1 : 0);
    if (total > cfg_.max_gaussians) total = decide(0);
    if (total == 0) total = decide(0);  // never prune everything away in one go
    if (total == 0) return false;
    const size_t new_cap = total > cap ? std::max<size_t>(total, cap + cap / 2) : cap;
    GaussianBuffers np;
    np.count = total;
    std::vector<AdamMoments> nm;
    for (const auto& g : param_groups(mc_)) {
        const int w = g.width;
        auto& src = group_buffer(params, g.group);
        auto dst = rt_.alloc<float>(new_cap * (size_t)w, src.name());
        if (w > 0) copy_rows(src, dst, w, 0, count);
        group_buffer(np, g.group) = std::move(dst);
        AdamMoments& msrc = moments[(size_t)g.group];
        AdamMoments mdst;
        mdst.m = rt_.alloc<float>(new_cap * (size_t)w, msrc.m.name());
        if (w > 0) copy_rows(msrc.m, mdst.m, w, 1, count);
        mdst.v = rt_.alloc<float>(new_cap * (size_t)w, msrc.v.name());
        if (w > 0) copy_rows(msrc.v, mdst.v, w, 1, count);
        nm.push_back(std::move(mdst));
    }
    k_split_.args(n, (uint32_t)it, action_, doffset_, np.means, np.quats, np.log_scales);
    rt_.launch(k_split_, Range(round_up(n, wg_)), Range(wg_));
    params = std::move(np);
    moments = std::move(nm);
    count = total;
    if (new_cap != cap) {
        cap = new_cap;
        reserve(cap);
    }
    rt_.fill(accum_, 0.f);
    rt_.fill(denom_, 0.f);
    return true;
}

void Densifier::reset_opacity(int it, GaussianBuffers& params, AdamMoments& opacity, size_t count) {
    last_reset_ = it;
    k_reset_.args((uint32_t)count, opacity_logit(0.01f), params.opacity_logits);
    rt_.launch(k_reset_, Range(round_up(std::max<size_t>(count, 1), wg_)), Range(wg_));
    rt_.fill(opacity.m, 0.f);
    rt_.fill(opacity.v, 0.f);
}

}  // namespace vgr
