// Owns: the host side of the occlusion-order term (order_loss.hpp): the pairs sorted by frame and uploaded
// once, the launches of kernels/loss/order.cl.
#include "train/order_loss.hpp"

#include <algorithm>

namespace vgr {

OrderLoss::OrderLoss(Runtime& rt, const Scene& s) : rt_(rt), W_(s.width) {
    wg_ = std::min<size_t>(64, rt.device().max_work_group_size);
    const std::string opts = "-DWG=" + std::to_string(wg_);
    k_hinge_ = rt.kernel("loss/order.cl", "order_hinge", opts);
    k_reduce_ = rt.kernel("loss/order.cl", "order_reduce", opts);
    const size_t P = s.order_pairs.size() / 5;
    std::vector<size_t> idx(P);
    for (size_t i = 0; i < P; ++i) idx[i] = i;
    std::stable_sort(idx.begin(), idx.end(), [&](size_t a, size_t b) { return s.order_pairs[5 * a] < s.order_pairs[5 * b]; });
    std::vector<int> rows(std::max<size_t>(P, 1) * 4, 0);
    first_.assign((size_t)s.frames + 1, 0);
    for (size_t k = 0; k < P; ++k) {
        const float* r = &s.order_pairs[5 * idx[k]];
        for (int c = 0; c < 4; ++c) rows[4 * k + c] = (int)r[1 + c];
        ++first_[(size_t)r[0] + 1];
    }
    for (size_t t = 1; t < first_.size(); ++t) first_[t] += first_[t - 1];
    pairs_ = rt.upload(rows, "order.pairs");
    stats_ = rt.alloc<float>(2, "order.stats");
    rt.fill(stats_, 0.f);
}

void OrderLoss::compute(int t, const Buffer<float>& depth, float weight, float margin, Buffer<float>& grad) {
    if (!has(t)) return;
    const size_t n = first_[t + 1] - first_[t], groups = (n + wg_ - 1) / wg_;
    if (partials_.size() < 3 * groups) partials_ = rt_.alloc<float>(3 * groups, "order.partials");
    k_hinge_.args((uint32_t)first_[t], (uint32_t)n, W_, margin, weight / (float)n, pairs_, depth, grad, partials_);
    rt_.launch(k_hinge_, Range(groups * wg_), Range(wg_));
    k_reduce_.args((uint32_t)groups, partials_, stats_);
    rt_.launch(k_reduce_, Range(wg_), Range(wg_));
}

}  // namespace vgr
