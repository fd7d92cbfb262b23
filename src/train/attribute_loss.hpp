// Owns: the label and feature losses as device work (kernels/loss/attributes.cl): the mean squared error of
// rendered attribute channels against target planes, its gradient added to the channels' upstream
// gradient, and the per-slot values (values(): [label, feature]) in a device buffer.
#pragma once

#include "host/runtime.hpp"

namespace vgr {

class AttributeLoss {
public:
    enum Slot : uint32_t { Labels = 0, Features = 1 };
    // hw: pixels of a plane.
    AttributeLoss(Runtime& rt, size_t hw);
    // values()[slot] <- mean over pixels and the K planes [c0, c0 + K) of extras [C,H,W] of
    // (extras - target)^2 (target [K,H,W]); v_extras [C,H,W] += weight * its gradient.
    void compute(const Buffer<float>& extras, int c0, int K, const Buffer<float>& target, float weight, Slot slot,
                 Buffer<float>& v_extras);
    const Buffer<float>& values() const { return loss_; }  // [2] label, feature (before the weights)

private:
    Runtime& rt_;
    size_t hw_, wg_, groups_;
    Kernel k_mse_, k_reduce_;
    Buffer<float> partials_, loss_;  // [groups], [2]
};

}  // namespace vgr
