// Owns: the scale- and shift-invariant depth loss as device work (kernels/loss/depth.cl): the exact device
// median, the normalisation of a map over its valid pixels, L = mean (Dn - Pn)^2 and dL/dD; and its metric
// form without the normalisation. Results stay in
// device buffers (read them with LossSums). Formulas and the median's derivative: docs/losses.md.
#pragma once

#include <cstdint>

#include "host/runtime.hpp"

namespace vgr {

// Depth loss on [H,W] maps: each map normalised over the valid pixels (mask [H,W] uint8, 1 = use; nullptr:
// every pixel) as (X - median X) / max(mean|X - median X|, 1e-6), then L = mean over valid pixels of
// (Dn - Pn)^2. The median is the lower median, found exactly on the device every call.
class DepthLoss {
public:
    DepthLoss(Runtime& rt, int width, int height);
    // Xn [H,W] <- normalised X (0 on invalid pixels): for the prior, once per frame.
    // normalize_info() <- [median, scale, n_valid].
    void normalize(const Buffer<float>& X, const Buffer<uint8_t>* mask, Buffer<float>& Xn);
    const Buffer<float>& normalize_info() const { return info_; }  // [3]
    // D [H,W] rendered depth, Pn [H,W] normalised prior (normalize()), the same mask as Pn's.
    // terms() <- [loss, median D, scale D, n_valid]; grad [H,W] <- weight * dL/dD (0 on invalid pixels),
    // added when accumulate.
    void compute(const Buffer<float>& D, const Buffer<float>& Pn, const Buffer<uint8_t>* mask, float weight,
                 Buffer<float>& grad, bool accumulate = false);
    // The metric form (no normalisation), for a prior of the render's own depths: P [H,W] as is.
    // terms() <- [loss, 0, 1, n_valid]; grad [H,W] <- weight * dL/dD, L = mean over valid (D - P)^2.
    void compute_metric(const Buffer<float>& D, const Buffer<float>& P, const Buffer<uint8_t>* mask, float weight,
                        Buffer<float>& grad, bool accumulate = false);
    const Buffer<float>& terms() const { return terms_; }  // [4]
    int width() const { return W_; }
    int height() const { return H_; }

private:
    // Median (sel_) and the sums of |X - m|, sign(X - m), ties (sums_a_) of X over the valid pixels.
    void median_and_scale(const Buffer<float>& X, const Buffer<uint8_t>& mask, int use_mask);
    const Buffer<uint8_t>& mask_or_dummy(const Buffer<uint8_t>* mask) const;
    void check(const std::string& what, size_t have) const;
    Runtime& rt_;
    int W_, H_;
    size_t n_, wg_, groups_, nt_, nt_wg_;
    Kernel k_count_, k_digits_, k_pick_, k_stats_a_, k_stats_b_, k_normalize_, k_finish_, k_grad_, k_reduce_, k_mstats_, k_mfinish_, k_mgrad_;
    Buffer<uint32_t> sel_;      // [3] key prefix, rank, n_valid
    Buffer<uint32_t> counts_;   // [NT,256]
    Buffer<uint32_t> nvalid_;   // [NT]
    Buffer<uint32_t> digits_;   // [256]
    Buffer<float> partials_;    // [3,G]
    Buffer<float> sums_a_, sums_b_, coefs_, terms_, info_;
    Buffer<uint8_t> no_mask_;   // [1] bound when there is no mask
};

}  // namespace vgr
