// Owns: the render loss as device work on the runtime's queue — 0.8 L1 + 0.2 (1 - SSIM) on [3,H,W] images
// with its gradient and the MSE for PSNR (kernels/loss/ssim.cl) — and a standalone MSE (kernels/loss/
// reduce.cl). Results stay in device buffers (read them with LossSums). Formulas: docs/losses.md.
#pragma once

#include "host/runtime.hpp"

namespace vgr {

// PSNR of images in [0, 1] from their mean squared error: -10 log10(mse) (infinity at 0).
double psnr_from_mse(double mse);

// Render loss on planar [3,H,W] float images x (rendered) and y (target).
class ImageLoss {
public:
    ImageLoss(Runtime& rt, int width, int height);
    // terms() <- [l1, ssim, mse] (means over the 3HW values); grad [3,H,W] <- weight * dL/dx, added to
    // grad's contents when accumulate.
    void compute(const Buffer<float>& x, const Buffer<float>& y, float weight, Buffer<float>& grad,
                 bool accumulate = false);
    // terms() only, no gradient.
    void evaluate(const Buffer<float>& x, const Buffer<float>& y);
    const Buffer<float>& terms() const { return terms_; }  // [3] l1, ssim, mse
    // L from the terms: 0.8 l1 + 0.2 (1 - ssim).
    static double loss(double l1, double ssim);
    int width() const { return W_; }
    int height() const { return H_; }

private:
    void forward(const Buffer<float>& x, const Buffer<float>& y, float ssim_scale);
    Runtime& rt_;
    int W_, H_;
    size_t wg_, gx_, hp_, ws_, groups_;  // work-group, launch width Wx, padded rows Hp and row stride Ws
    Kernel k_pad_, k_h5_, k_v5_, k_sums_, k_h3_, k_grad_, k_reduce_;
    // Hp = H + 10 rows, Ws = Wx + 10 columns: zero-bordered planes of the 'same' convolution (ssim.cl).
    Buffer<float> xp_, yp_;   // [3,Hp,Ws]
    Buffer<float> h5_;        // [5,3,Hp,Wx] horizontal blurs; its first [3,3,Hp,Wx] reused by the backward
    Buffer<float> coef_;      // [3,3,Hp,Ws]
    Buffer<float> smap_;      // [3H,Wx] the SSIM map
    Buffer<float> partials_;  // [3,G]
    Buffer<float> terms_;     // [3]
};

// Mean squared error of two float arrays of n values (for PSNR without the SSIM work).
class MeanSquaredError {
public:
    MeanSquaredError(Runtime& rt, size_t n);
    void compute(const Buffer<float>& a, const Buffer<float>& b);
    const Buffer<float>& value() const { return value_; }  // [1]

private:
    Runtime& rt_;
    size_t n_, wg_, groups_;
    Kernel k_partials_, k_reduce_;
    Buffer<float> partials_, value_;
};

}  // namespace vgr
