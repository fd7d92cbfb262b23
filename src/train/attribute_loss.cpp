// Owns: the host side of the attribute (label / feature) loss (attribute_loss.hpp): buffers and launches of
// kernels/loss/attributes.cl.
#include "train/attribute_loss.hpp"

#include <algorithm>

namespace vgr {

AttributeLoss::AttributeLoss(Runtime& rt, size_t hw) : rt_(rt), hw_(hw) {
    wg_ = std::min<size_t>(64, rt.device().max_work_group_size);
    groups_ = (hw_ + wg_ - 1) / wg_;
    k_mse_ = rt.kernel("loss/attributes.cl", "attr_mse");
    k_reduce_ = rt.kernel("loss/attributes.cl", "attr_reduce", "-DATTR_WG=" + std::to_string(wg_));
    partials_ = rt.alloc<float>(groups_, "attr.partials");
    loss_ = rt.alloc<float>(2, "attr.loss");
    rt.fill(loss_, 0.f);
}

void AttributeLoss::compute(const Buffer<float>& extras, int c0, int K, const Buffer<float>& target, float weight,
                            Slot slot, Buffer<float>& v_extras) {
    k_mse_.args((uint32_t)hw_, c0, K, weight, extras, target, v_extras, partials_, Local{wg_ * sizeof(float)});
    rt_.launch(k_mse_, Range(groups_ * wg_), Range(wg_));
    k_reduce_.args((uint32_t)groups_, (uint32_t)slot, partials_, loss_);
    rt_.launch(k_reduce_, Range(wg_), Range(wg_));
}

}  // namespace vgr
