// Owns: the host side of the depth loss — buffers, radix-select chunking and launch order of
// kernels/loss/depth.cl (and reduce.cl for the sums). Deterministic, no atomics, nothing read back.
#include "train/depth_loss.hpp"

#include <algorithm>

#include "train/work_group.hpp"

namespace vgr {

// --- DepthLoss ---------------------------------------------------------------------------------------

DepthLoss::DepthLoss(Runtime& rt, int width, int height) : rt_(rt), W_(width), H_(height) {
    if (width <= 0 || height <= 0 || width > 16384 || height > 16384)
        throw InputError("depth loss: size " + std::to_string(width) + "x" + std::to_string(height) +
                         " is outside 1..16384");
    n_ = (size_t)W_ * H_;
    wg_ = build_with_wg(loss_work_group(rt.device()), [&](const std::string& opt) {
        const char* f = "loss/depth.cl";
        k_count_ = rt.kernel(f, "depth_select_count", opt);
        k_digits_ = rt.kernel(f, "depth_select_digits", opt);
        k_pick_ = rt.kernel(f, "depth_select_pick", opt);
        k_stats_a_ = rt.kernel(f, "depth_stats_a", opt);
        k_stats_b_ = rt.kernel(f, "depth_stats_b", opt);
        k_normalize_ = rt.kernel(f, "depth_normalize", opt);
        k_finish_ = rt.kernel(f, "depth_finish", opt);
        k_grad_ = rt.kernel(f, "depth_grad", opt);
        k_mstats_ = rt.kernel(f, "depth_metric_stats", opt);
        k_mfinish_ = rt.kernel(f, "depth_metric_finish", opt);
        k_mgrad_ = rt.kernel(f, "depth_metric_grad", opt);
        k_reduce_ = rt.kernel("loss/reduce.cl", "reduce_partials", opt);
        return std::min({k_count_.max_work_group(), k_digits_.max_work_group(), k_stats_a_.max_work_group(),
                         k_stats_b_.max_work_group(), k_normalize_.max_work_group(), k_grad_.max_work_group(),
                         k_mstats_.max_work_group(), k_mgrad_.max_work_group(),
                         k_reduce_.max_work_group()});
    });
    groups_ = round_up(n_, wg_) / wg_;
    // Radix-select chunks: enough work-items to fill the device, each walking a contiguous chunk.
    nt_wg_ = wg_;
    nt_ = round_up(std::clamp<size_t>((size_t)rt.device().compute_units * 32, 64, 1024), nt_wg_);
    sel_ = rt.alloc<uint32_t>(3, "depth_loss.select");
    counts_ = rt.alloc<uint32_t>(nt_ * 256, "depth_loss.digit_counts");
    nvalid_ = rt.alloc<uint32_t>(nt_, "depth_loss.valid_counts");
    digits_ = rt.alloc<uint32_t>(256, "depth_loss.digits");
    partials_ = rt.alloc<float>(3 * groups_, "depth_loss.partials");
    sums_a_ = rt.alloc<float>(3, "depth_loss.sums_a");
    sums_b_ = rt.alloc<float>(3, "depth_loss.sums_b");
    coefs_ = rt.alloc<float>(4, "depth_loss.coefs");
    terms_ = rt.alloc<float>(4, "depth_loss.terms");
    info_ = rt.alloc<float>(3, "depth_loss.normalize_info");
    no_mask_ = rt.alloc<uint8_t>(1, "depth_loss.no_mask");
    rt.fill(sel_, 0u);
    rt.fill(terms_, 0.0f);
    rt.fill(info_, 0.0f);
    rt.fill(no_mask_, (uint8_t)1);
}

const Buffer<uint8_t>& DepthLoss::mask_or_dummy(const Buffer<uint8_t>* mask) const {
    if (!mask) return no_mask_;
    need_values("depth loss", mask->name(), mask->size(), n_);
    return *mask;
}

void DepthLoss::check(const std::string& what, size_t have) const { need_values("depth loss", what, have, n_); }

void DepthLoss::median_and_scale(const Buffer<float>& X, const Buffer<uint8_t>& mask, int use_mask) {
    const uint32_t n = (uint32_t)n_, nt = (uint32_t)nt_, chunk = (uint32_t)((n_ + nt_ - 1) / nt_);
    for (int pass = 0; pass < 4; ++pass) {
        const uint32_t shift = (uint32_t)(24 - 8 * pass);
        k_count_.args(n, chunk, shift, use_mask, X, mask, sel_, counts_, nvalid_);
        rt_.launch(k_count_, Range(nt_), Range(nt_wg_));
        k_digits_.args(nt, counts_, digits_);
        rt_.launch(k_digits_, Range(round_up(256, wg_)), Range(wg_));
        k_pick_.args(nt, shift, nvalid_, digits_, sel_);
        rt_.launch(k_pick_, Range(1), Range(1));
    }
    k_stats_a_.args(n, use_mask, X, mask, sel_, partials_);
    rt_.launch(k_stats_a_, Range(groups_ * wg_), Range(wg_));
    k_reduce_.args((uint32_t)groups_, 1.0f, partials_, sums_a_);
    rt_.launch(k_reduce_, Range(wg_, 3), Range(wg_, 1));
}

void DepthLoss::normalize(const Buffer<float>& X, const Buffer<uint8_t>* mask, Buffer<float>& Xn) {
    check(X.name(), X.size());
    check(Xn.name(), Xn.size());
    const auto& mk = mask_or_dummy(mask);
    const int use_mask = mask ? 1 : 0;
    median_and_scale(X, mk, use_mask);
    k_normalize_.args((uint32_t)n_, use_mask, X, mk, sel_, sums_a_, Xn, info_);
    rt_.launch(k_normalize_, Range(groups_ * wg_), Range(wg_));
}

void DepthLoss::compute(const Buffer<float>& D, const Buffer<float>& Pn, const Buffer<uint8_t>* mask, float weight,
                        Buffer<float>& grad, bool accumulate) {
    check(D.name(), D.size());
    check(Pn.name(), Pn.size());
    check(grad.name(), grad.size());
    const auto& mk = mask_or_dummy(mask);
    const int use_mask = mask ? 1 : 0;
    const uint32_t n = (uint32_t)n_;
    median_and_scale(D, mk, use_mask);
    k_stats_b_.args(n, use_mask, D, Pn, mk, sel_, sums_a_, partials_);
    rt_.launch(k_stats_b_, Range(groups_ * wg_), Range(wg_));
    k_reduce_.args((uint32_t)groups_, 1.0f, partials_, sums_b_);
    rt_.launch(k_reduce_, Range(wg_, 3), Range(wg_, 1));
    k_finish_.args(weight, sel_, sums_a_, sums_b_, terms_, coefs_);
    rt_.launch(k_finish_, Range(1), Range(1));
    k_grad_.args(n, use_mask, (int)(accumulate ? 1 : 0), D, Pn, mk, sel_, coefs_, grad);
    rt_.launch(k_grad_, Range(groups_ * wg_), Range(wg_));
}

void DepthLoss::compute_metric(const Buffer<float>& D, const Buffer<float>& P, const Buffer<uint8_t>* mask,
                               float weight, Buffer<float>& grad, bool accumulate) {
    check(D.name(), D.size());
    check(P.name(), P.size());
    check(grad.name(), grad.size());
    const auto& mk = mask_or_dummy(mask);
    const int use_mask = mask ? 1 : 0;
    const uint32_t n = (uint32_t)n_;
    k_mstats_.args(n, use_mask, D, P, mk, partials_);
    rt_.launch(k_mstats_, Range(groups_ * wg_), Range(wg_));
    k_reduce_.args((uint32_t)groups_, 1.0f, partials_, sums_b_);
    rt_.launch(k_reduce_, Range(wg_, 3), Range(wg_, 1));
    k_mfinish_.args(sums_b_, terms_);
    rt_.launch(k_mfinish_, Range(1), Range(1));
    k_mgrad_.args(n, use_mask, (int)(accumulate ? 1 : 0), weight, D, P, mk, sums_b_, grad);
    rt_.launch(k_mgrad_, Range(groups_ * wg_), Range(wg_));
}

}  // namespace vgr
