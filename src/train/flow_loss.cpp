// Owns: the host side of the pixel flow / track loss (flow_loss.hpp): buffers and launch order of
// kernels/loss/flow.cl — residuals and sort keys, the device radix sort, the threshold and sums, the gradient.
#include "train/flow_loss.hpp"

#include <algorithm>

namespace vgr {

FlowLoss::FlowLoss(Runtime& rt, int width, int height, int frames, size_t points, float min_alpha)
    : rt_(rt), W_(width), H_(height), T_(frames), npts_(points), min_alpha_(min_alpha), sort_(rt) {
    wg_ = std::min<size_t>(64, rt.device().max_work_group_size);
    k_res_ = rt.kernel("loss/flow.cl", "flow_residuals");
    k_red_ = rt.kernel("loss/flow.cl", "flow_reduce");
    k_grad_ = rt.kernel("loss/flow.cl", "flow_grad");
    resid_ = rt.alloc<float>(npts_, "flow.resid");
    keys_ = rt.alloc<uint32_t>(npts_, "flow.keys");
    index_ = rt.alloc<uint32_t>(npts_, "flow.index");
    keys_tmp_ = rt.alloc<uint32_t>(npts_, "flow.keys_tmp");
    index_tmp_ = rt.alloc<uint32_t>(npts_, "flow.index_tmp");
    stats_ = rt.alloc<float>(4, "flow.stats");
    rt.fill(stats_, 0.f);
}

void FlowLoss::compute(int t1, int t2, const Buffer<float>& tracks, const Buffer<float>& extras,
                       const Buffer<float>& alpha, float weight, Buffer<float>& v_extras) {
    const uint32_t np = (uint32_t)npts_;
    k_res_.args(np, W_, H_, t1, t2, tracks, extras, alpha, min_alpha_, resid_, keys_, index_);
    rt_.launch(k_res_, Range(round_up(np, wg_)), Range(wg_));
    sort_.sort_pairs(keys_, index_, keys_tmp_, index_tmp_, npts_, 32);
    k_red_.args(np, W_, H_, t1, t2, T_, tracks, keys_, resid_, stats_);
    rt_.launch(k_red_, Range(1), Range(1));
    k_grad_.args(np, W_, H_, t1, t2, T_, weight, tracks, extras, alpha, resid_, stats_, v_extras);
    rt_.launch(k_grad_, Range(1), Range(1));
}

}  // namespace vgr
