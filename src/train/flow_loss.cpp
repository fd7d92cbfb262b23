// Owns: the host side of the pixel flow / track loss (flow_loss.hpp): buffers and launch order of
// kernels/loss/flow.cl — residuals and sort keys, the device radix sort, the threshold and sums, the gradient.
#include "train/flow_loss.hpp"

#include <algorithm>

namespace vgr {

FlowLoss::FlowLoss(Runtime& rt, int width, int height, int frames, size_t points, float min_alpha)
    : rt_(rt), W_(width), H_(height), T_(frames), npts_(points), min_alpha_(min_alpha), sort_(rt) {
    wg_ = 1;
    while (wg_ * 2 <= std::min<size_t>(64, rt.device().max_work_group_size)) wg_ *= 2;
    const std::string opt = "-DFLOW_WG=" + std::to_string(wg_);
    k_res_ = rt.kernel("loss/flow.cl", "flow_residuals", opt);
    k_thr_ = rt.kernel("loss/flow.cl", "flow_threshold", opt);
    k_part_ = rt.kernel("loss/flow.cl", "flow_partials", opt);
    k_finish_ = rt.kernel("loss/flow.cl", "flow_finish", opt);
    k_keys_ = rt.kernel("loss/flow.cl", "flow_pixel_keys", opt);
    k_grad_ = rt.kernel("loss/flow.cl", "flow_grad", opt);
    groups_ = std::max<size_t>(1, (npts_ + wg_ - 1) / wg_);
    resid_ = rt.alloc<float>(std::max<size_t>(npts_, 1), "flow.resid");
    keys_ = rt.alloc<uint32_t>(std::max<size_t>(npts_, 1), "flow.keys");
    index_ = rt.alloc<uint32_t>(std::max<size_t>(npts_, 1), "flow.index");
    keys_tmp_ = rt.alloc<uint32_t>(std::max<size_t>(npts_, 1), "flow.keys_tmp");
    index_tmp_ = rt.alloc<uint32_t>(std::max<size_t>(npts_, 1), "flow.index_tmp");
    partials_ = rt.alloc<float>(3 * groups_, "flow.partials");
    stats_ = rt.alloc<float>(4, "flow.stats");
    rt.fill(stats_, 0.f);
}

const FlowLoss::PixelGroups& FlowLoss::pixel_groups(int t1, const Buffer<float>& tracks) {
    auto it = groups_by_frame_.find(t1);
    if (it != groups_by_frame_.end()) return it->second;
    PixelGroups g;
    const size_t n = std::max<size_t>(npts_, 1);
    g.keys = rt_.alloc<uint32_t>(n, "flow.pixel_keys");
    g.points = rt_.alloc<uint32_t>(n, "flow.pixel_points");
    const uint32_t np = (uint32_t)npts_;
    k_keys_.args(np, W_, H_, t1, tracks, g.keys, g.points);
    rt_.launch(k_keys_, Range(round_up(std::max<size_t>(np, 1), wg_)), Range(wg_));
    // Enough low bits that every pixel index is below 2^bits - 1: ~0 (invalid) then still sorts last.
    int bits = 1;
    while (bits < 32 && ((uint64_t)1 << bits) <= (uint64_t)W_ * H_) ++bits;
    sort_.sort_pairs(g.keys, g.points, keys_tmp_, index_tmp_, npts_, bits);
    return groups_by_frame_.emplace(t1, std::move(g)).first->second;
}

void FlowLoss::compute(int t1, int t2, const Buffer<float>& tracks, const Buffer<float>& extras,
                       const Buffer<float>& alpha, float weight, Buffer<float>& v_extras) {
    const uint32_t np = (uint32_t)npts_;
    if (np == 0) return;
    const PixelGroups& pg = pixel_groups(t1, tracks);
    const Range all(round_up(np, wg_)), local(wg_);
    k_res_.args(np, W_, H_, t1, t2, tracks, extras, alpha, min_alpha_, resid_, keys_, index_);
    rt_.launch(k_res_, all, local);
    sort_.sort_pairs(keys_, index_, keys_tmp_, index_tmp_, npts_, 32);
    k_thr_.args(np, keys_, stats_);
    rt_.launch(k_thr_, Range(1), Range(1));
    k_part_.args(np, t1, t2, T_, tracks, resid_, stats_, partials_);
    rt_.launch(k_part_, Range(groups_ * wg_), local);
    k_finish_.args((uint32_t)groups_, W_, H_, partials_, stats_);
    rt_.launch(k_finish_, Range(wg_), local);
    k_grad_.args(np, W_, H_, t1, t2, T_, weight, tracks, pg.keys, pg.points, extras, alpha, resid_, stats_, v_extras);
    rt_.launch(k_grad_, all, local);
}

}  // namespace vgr
