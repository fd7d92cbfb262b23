// Plain double-precision CPU reference of the trainer's losses and optimiser (docs/losses.md): the render
// loss (L1 + SSIM with a direct 2D window), MSE, the scale- and shift-invariant depth loss, the occlusion-order
// hinge and Adam.
// Owns: nothing but the formulas, written independently of kernels/loss and kernels/optim; slow on purpose.
#pragma once

#include <cstdint>
#include <vector>

namespace vgr::ref {

// L = 0.8 mean|x - y| + 0.2 (1 - mean SSIM(x, y)) over planar [3,H,W] images; SSIM per channel with the
// normalised 11x11 Gaussian window (sigma 1.5), zero-padded 'same' convolution, C1 = 0.01^2, C2 = 0.03^2.
struct ImageLossResult {
    double l1 = 0, ssim = 0, mse = 0, loss = 0;
    std::vector<double> grad;  // [3,H,W] weight * dL/dx (L1 subgradient sign(x - y), 0 at 0)
};
ImageLossResult image_loss(const std::vector<double>& x, const std::vector<double>& y, int W, int H,
                           double weight = 1.0, bool with_grad = true);
// The 11-tap window, exp(-(i-5)^2 / 4.5) / sum.
std::vector<double> ssim_window();

// mean (a - b)^2
double mse(const std::vector<double>& a, const std::vector<double>& b);

// Normalisation over the valid pixels (mask empty: all valid; else 1 = use): median = lower median
// (sorted[(n-1)/2]), scale = max(mean|X - median|, eps), Xn = (X - median) / scale, 0 on invalid pixels.
struct DepthNorm {
    double median = 0, scale = 0;
    int n = 0;
    std::vector<double> xn;  // [H,W]
};
constexpr double kDepthScaleEps = 1e-6;
DepthNorm normalize_depth(const std::vector<double>& X, const std::vector<uint8_t>& mask);

// L = mean over valid pixels of (Dn - Pn)^2, Dn the normalisation of D, Pn a normalised prior.
// grad [H,W] = weight * dL/dD including the scale term and the median's own derivative (the pixels equal
// to the median move it; split evenly over ties), 0 on invalid pixels.
struct DepthLossResult {
    double loss = 0, median = 0, scale = 0;
    int n = 0;
    std::vector<double> grad;
};
DepthLossResult depth_loss(const std::vector<double>& D, const std::vector<double>& Pn,
                           const std::vector<uint8_t>& mask, double weight = 1.0);

// Occlusion order (kernels/loss/order.cl): pairs [n,4] of pixels (x, y behind, x, y in front) of a [H,W]
// depth D; L = (1/n) sum max(0, D[front] - D[behind] + margin); grad [H,W] = weight * dL/dD (the hinge's
// derivative 1 where it is positive, 0 elsewhere).
struct OrderLossResult {
    double loss = 0;
    std::vector<double> grad;
};
OrderLossResult order_loss(const std::vector<double>& D, int W, const std::vector<int>& pairs, double margin,
                           double weight = 1.0);

// One Adam step in place (t >= 1): m = b1 m + (1-b1) g; v = b2 v + (1-b2) g^2;
// p -= lr (m / (1 - b1^t)) / (sqrt(v / (1 - b2^t)) + eps).
void adam_step(std::vector<double>& p, const std::vector<double>& g, std::vector<double>& m,
               std::vector<double>& v, double lr, int t, double b1, double b2, double eps);

}  // namespace vgr::ref
