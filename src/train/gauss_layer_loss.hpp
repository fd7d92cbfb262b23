// Owns: the per-Gaussian layer term as device work (kernels/loss/gauss_layer.cl, docs/training.md
// "Per-Gaussian layer term"): where the depth prior is the masks' layered one, each labelled Gaussian's depth
// at the term's frame in front of the background on its object's mask and behind it off the mask; the
// per-Gaussian residuals, the total (stats()) and the gradient on z at that frame.
#pragma once

#include <cstdint>

#include "host/runtime.hpp"
#include "model/model.hpp"
#include "train/scene.hpp"
#include "vgr/splat.hpp"

namespace vgr {

class GaussLayerLoss {
public:
    // margin: fraction of the layers' separation a Gaussian keeps from the background's depth; range: px
    // scale over which the push behind grows with the distance from the mask (docs/training.md). dist:
    // mask_distance_field(s) on the device, kept by reference.
    GaussLayerLoss(Runtime& rt, const Scene& s, const ModelConfig& mc, float margin, float range,
                   const Buffer<uint16_t>& dist);
    void reserve(size_t capacity);
    // The term at frame t for the first `count` Gaussians of params (basis [NB] at t), with the layers'
    // depths from the depth loss's terms [4] (DepthLoss::terms()) of a frame whose normalised prior has the
    // background at pb and the layers pg apart (layer_offsets()). stats() <- [loss before the weight, counted
    // Gaussians]; weight times the gradient on each Gaussian's z at t added to v_mu [N,3]. Nothing when
    // count is 0.
    void compute(int t, const GaussianBuffers& params, size_t count, const Buffer<float>& basis,
                 const Buffer<float>& depth_terms, float pb, float pg, float weight, Buffer<float>& v_mu);
    const Buffer<float>& stats() const { return stats_; }  // [2]

private:
    Runtime& rt_;
    int W_, H_, T_, K_, A_;
    size_t wg_;
    float margin_, range_;
    Kernel k_res_, k_red_, k_grad_;
    const Buffer<uint16_t>& dist_;            // [K,T,H,W]
    Buffer<float> dz_, partials_, stats_;     // [cap], [3,G], [2]
};

// The background's value and the layers' separation in a prior normalised as DepthLoss::normalize does
// (info [median, scale, n_valid]): pb = (1 - median) / scale, pg = 0.5 / scale (the masks' layered prior
// has the background at 1.0 and objects at 0.5). {0, 0} when the frame's prior has no layers (scale 0).
std::pair<float, float> layer_offsets(float median, float scale);

}  // namespace vgr
