// Owns: densification as device work (kernels/train/densify.cl, docs/training.md): the per-Gaussian
// statistics accumulated every step, the clone / split / prune decisions and the compaction of every
// parameter array and its Adam moments, and the opacity reset.
#pragma once

#include <vector>

#include "host/runtime.hpp"
#include "model/model.hpp"
#include "primitives/device_sort.hpp"
#include "train/adam.hpp"
#include "train/config.hpp"
#include "vgr/splat.hpp"

namespace vgr {

class Densifier {
public:
    Densifier(Runtime& rt, const TrainConfig& cfg, const ModelConfig& mc);
    // Statistics and decision arrays for up to `capacity` Gaussians; the statistics start at zero.
    void reserve(size_t capacity);
    // Adds one step's densification statistic grad2d [N] (from the engine's backward) of `count` Gaussians.
    void accumulate(const Buffer<float>& grad2d, size_t count);
    // Densification at step `it` (clones and splits while it < until(), prunes): replaces params and moments
    // (one per parameter group, in Group order) by the new arrays, updates count and capacity (grown by at
    // least half when needed) and zeroes the statistics. False when nothing changed (every Gaussian would go).
    bool densify(int it, GaussianBuffers& params, std::vector<AdamMoments>& moments, size_t& count, size_t& capacity);
    // Opacities capped at 0.01 and their Adam moments zeroed; no opacity pruning for opacity_grace steps.
    void reset_opacity(int it, GaussianBuffers& params, AdamMoments& opacity, size_t count);
    // The step densification stops at (densify_until, or 3/4 of the iterations).
    int until() const { return cfg_.densify_until >= 0 ? cfg_.densify_until : cfg_.iters * 3 / 4; }

    // The statistics accumulated since the last densification (for checkpoints).
    Buffer<float>& accum() { return accum_; }  // [cap]
    Buffer<float>& denom() { return denom_; }  // [cap]

private:
    void copy_rows(const Buffer<float>& src, Buffer<float>& dst, int width, int moments, size_t count);
    Runtime& rt_;
    TrainConfig cfg_;
    ModelConfig mc_;
    size_t wg_;
    int last_reset_ = -1;
    DeviceSort sort_;
    Kernel k_stats_, k_decide_, k_copy_, k_split_, k_reset_;
    Buffer<float> accum_, denom_;       // [cap]
    Buffer<uint8_t> action_;            // [cap]
    Buffer<uint32_t> dcount_, doffset_; // [cap]
};

}  // namespace vgr
