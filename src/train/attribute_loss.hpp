// Owns: the label and feature losses as device work (kernels/loss/attributes.cl): the mean squared error of
// rendered attribute channels against target planes, its gradient added to the channels' upstream
// gradient, and the per-slot values (values(): [label, feature]) in a device buffer.
#pragma once

#include <cstdint>
#include <vector>

#include "host/runtime.hpp"

namespace vgr {

// The label loss's pixel weights of one frame, [labels,2] (on object k, elsewhere), from its mask ids [H,W]
// (0 background, k object k = label plane k - 1): with the object's share f of the pixels and balance b,
// (0.5 / f)^b on the object and (0.5 / (1 - f))^b elsewhere, scaled so that the pixels' mean weight is 1
// (b = 1: the object and the rest weigh the same in total; b = 0, an object not in the frame, or no ids:
// all ones). The object's weight is capped at kMaxLabelWeight before the scaling.
inline constexpr double kMaxLabelWeight = 50.0;
std::vector<float> label_pixel_weights(const std::vector<uint8_t>& ids, int labels, float balance);

class AttributeLoss {
public:
    enum Slot : uint32_t { Labels = 0, Features = 1 };
    // hw: pixels of a plane.
    AttributeLoss(Runtime& rt, size_t hw);
    // values()[slot] <- mean over pixels and the K planes [c0, c0 + K) of extras [C,H,W] of
    // w (extras - target)^2 (target [K,H,W]; w = pix_w[k, 0] where the target is above 0.5, pix_w[k, 1]
    // elsewhere, pix_w [K,2]); v_extras [C,H,W] += weight * its gradient.
    void compute(const Buffer<float>& extras, int c0, int K, const Buffer<float>& target, const Buffer<float>& pix_w,
                 float weight, Slot slot, Buffer<float>& v_extras);
    const Buffer<float>& values() const { return loss_; }  // [2] label, feature (before the weights)

private:
    Runtime& rt_;
    size_t hw_, wg_, groups_;
    Kernel k_mse_, k_reduce_;
    Buffer<float> partials_, loss_;  // [groups], [2]
};

}  // namespace vgr
