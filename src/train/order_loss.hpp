// Owns: the occlusion-order term as device work (kernels/loss/order.cl, docs/training.md "Occlusion order"):
// the scene's depth-order pairs grouped by frame on the device, the hinge on the rendered depth of each
// pair, the total (stats()) and dL/dD added to the depth's upstream gradient.
#pragma once

#include <vector>

#include "host/runtime.hpp"
#include "train/scene.hpp"

namespace vgr {

class OrderLoss {
public:
    // The pairs of s.order_pairs ([P,5]: t, behind x, y, front x, y), checked by load_scene.
    OrderLoss(Runtime& rt, const Scene& s);
    bool has(int t) const { return t >= 0 && t + 1 < (int)first_.size() && first_[t + 1] > first_[t]; }
    // The term at frame t on D [H,W]: stats() <- [mean hinge before the weight, pairs]; weight x dL/dD added
    // to grad [H,W]. Nothing where frame t has no pairs.
    void compute(int t, const Buffer<float>& depth, float weight, float margin, Buffer<float>& grad);
    const Buffer<float>& stats() const { return stats_; }  // [2]
    size_t pairs() const { return first_.empty() ? 0 : first_.back(); }

private:
    Runtime& rt_;
    int W_;
    size_t wg_;
    std::vector<size_t> first_;  // [T+1] each frame's first pair
    Kernel k_hinge_, k_reduce_;
    Buffer<int> pairs_;                // [P,4] by frame
    Buffer<float> partials_, stats_;   // [3,G], [2]
};

}  // namespace vgr
