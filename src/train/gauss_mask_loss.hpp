// Owns: the per-Gaussian mask term as device work (kernels/loss/gauss_mask.cl, docs/training.md "Gaussian
// mask term"): the distance field of every object's mask at every frame, the per-Gaussian residuals, the
// total (stats()) and the gradient on the position at the term's frame.
#pragma once

#include <cstdint>
#include <vector>

#include "host/runtime.hpp"
#include "model/model.hpp"
#include "train/scene.hpp"
#include "vgr/splat.hpp"

namespace vgr {

// The distance field the term reads: [objects, T, H, W] of the distance in px from object k's mask at frame t
// (0 on the mask) in units of 1/32 px, at most 65533; 65534 on another object's mask and on the occluders of
// the masks' layered depth (k may be hidden behind them there: no pull); 65535 everywhere in frames where k
// is not seen.
std::vector<uint16_t> mask_distance_field(const Scene& s);

class GaussMaskLoss {
public:
    static constexpr uint16_t kUnseen = 65535, kOther = 65534;
    static constexpr float kScale = 32.f;  // field units per px
    // range: px scale of the saturating penalty (docs/training.md).
    GaussMaskLoss(Runtime& rt, const Scene& s, const ModelConfig& mc, float range);
    void reserve(size_t capacity);
    // The term at frame t for the first `count` Gaussians of params (basis [NB] at t). stats() <- [loss
    // before the weight, counted Gaussians]; weight times the gradient on each Gaussian's position at t
    // added to v_mu [N,3]. Nothing when count is 0.
    void compute(int t, const GaussianBuffers& params, size_t count, const Buffer<float>& basis, float weight,
                 Buffer<float>& v_mu);
    const Buffer<float>& stats() const { return stats_; }  // [2]

private:
    Runtime& rt_;
    int W_, H_, T_, K_, A_;
    size_t wg_;
    float range_;
    Kernel k_res_, k_red_, k_grad_;
    Buffer<uint16_t> dist_;                        // [K,T,H,W]
    Buffer<float> dpix_, partials_, stats_;        // [cap,2], [3,G], [2]
};

}  // namespace vgr
