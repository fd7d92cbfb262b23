// Owns: the host side of the attribute (label / feature) loss (attribute_loss.hpp): buffers and launches of
// kernels/loss/attributes.cl.
#include "train/attribute_loss.hpp"

#include <algorithm>
#include <cmath>

#include "host/errors.hpp"

namespace vgr {

std::vector<float> label_pixel_weights(const std::vector<uint8_t>& ids, int labels, float balance) {
    std::vector<float> w(2 * (size_t)std::max(labels, 0), 1.f);
    if (balance == 0.f || ids.empty()) return w;
    std::vector<size_t> count((size_t)labels + 1, 0);
    for (uint8_t id : ids)
        if (id > 0 && id <= labels) ++count[id];
    for (int k = 0; k < labels; ++k) {
        const double f = (double)count[(size_t)k + 1] / (double)ids.size();
        if (f <= 0.0 || f >= 1.0) continue;
        const double on = std::min(std::pow(0.5 / f, (double)balance), kMaxLabelWeight);
        const double off = std::pow(0.5 / (1.0 - f), (double)balance);
        const double mean = f * on + (1.0 - f) * off;
        w[2 * (size_t)k] = (float)(on / mean), w[2 * (size_t)k + 1] = (float)(off / mean);
    }
    return w;
}

AttributeLoss::AttributeLoss(Runtime& rt, size_t hw) : rt_(rt), hw_(hw) {
    wg_ = std::min<size_t>(64, rt.device().max_work_group_size);
    groups_ = (hw_ + wg_ - 1) / wg_;
    k_mse_ = rt.kernel("loss/attributes.cl", "attr_mse");
    k_reduce_ = rt.kernel("loss/attributes.cl", "attr_reduce", "-DATTR_WG=" + std::to_string(wg_));
    partials_ = rt.alloc<float>(groups_, "attr.partials");
    loss_ = rt.alloc<float>(2, "attr.loss");
    rt.fill(loss_, 0.f);
}

void AttributeLoss::compute(const Buffer<float>& extras, int c0, int K, const Buffer<float>& target,
                            const Buffer<float>& pix_w, float weight, Slot slot, Buffer<float>& v_extras) {
    if (pix_w.size() != 2 * (size_t)K) throw LaunchError("attribute loss: pixel weights are not [K, 2]");
    k_mse_.args((uint32_t)hw_, c0, K, weight, extras, target, pix_w, v_extras, partials_, Local{wg_ * sizeof(float)});
    rt_.launch(k_mse_, Range(groups_ * wg_), Range(wg_));
    k_reduce_.args((uint32_t)groups_, (uint32_t)slot, partials_, loss_);
    rt_.launch(k_reduce_, Range(wg_), Range(wg_));
}

}  // namespace vgr
