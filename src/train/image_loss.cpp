// Owns: the host side of the render loss and the MSE — buffers, padded-plane layout, work-group size and
// launch order of kernels/loss/{ssim,reduce}.cl. Reductions are per-work-group partial sums, then one
// fixed-order reduce_partials launch: deterministic, no atomics, nothing read back.
#include "train/image_loss.hpp"

#include <cmath>
#include <limits>

#include "../../kernels/loss/loss_constants.h"
#include "train/work_group.hpp"

namespace vgr {

double psnr_from_mse(double mse) {
    if (!(mse > 0)) return std::numeric_limits<double>::infinity();
    return -10.0 * std::log10(mse);
}

// --- ImageLoss ---------------------------------------------------------------------------------------

ImageLoss::ImageLoss(Runtime& rt, int width, int height) : rt_(rt), W_(width), H_(height) {
    if (width <= 0 || height <= 0 || width > 16384 || height > 16384)
        throw InputError("image loss: size " + std::to_string(width) + "x" + std::to_string(height) +
                         " is outside 1..16384");
    wg_ = build_with_wg(loss_work_group(rt.device()), [&](const std::string& opt) {
        k_pad_ = rt.kernel("loss/ssim.cl", "ssim_pad", opt);
        k_h5_ = rt.kernel("loss/ssim.cl", "ssim_blur_h5", opt);
        k_v5_ = rt.kernel("loss/ssim.cl", "ssim_blur_v5", opt);
        k_sums_ = rt.kernel("loss/ssim.cl", "ssim_sums", opt);
        k_h3_ = rt.kernel("loss/ssim.cl", "ssim_blur_h3", opt);
        k_grad_ = rt.kernel("loss/ssim.cl", "ssim_grad", opt);
        k_reduce_ = rt.kernel("loss/reduce.cl", "reduce_partials", opt);
        return std::min({k_pad_.max_work_group(), k_h5_.max_work_group(), k_v5_.max_work_group(),
                         k_sums_.max_work_group(), k_h3_.max_work_group(), k_grad_.max_work_group(),
                         k_reduce_.max_work_group()});
    });
    const size_t R = VGR_SSIM_RADIUS;
    gx_ = round_up((size_t)W_, wg_);
    hp_ = (size_t)H_ + 2 * R;
    ws_ = gx_ + 2 * R;
    groups_ = round_up(3 * (size_t)H_, wg_) / wg_;
    // The zero borders of the padded planes are written here once; the kernels only write zeros there.
    xp_ = rt.alloc<float>(3 * hp_ * ws_, "image_loss.x_padded");
    yp_ = rt.alloc<float>(3 * hp_ * ws_, "image_loss.y_padded");
    h5_ = rt.alloc<float>(5 * 3 * hp_ * gx_, "image_loss.blur_h");
    coef_ = rt.alloc<float>(3 * 3 * hp_ * ws_, "image_loss.coef");
    smap_ = rt.alloc<float>(3 * (size_t)H_ * gx_, "image_loss.ssim_map");
    rt.fill(xp_, 0.0f);
    rt.fill(yp_, 0.0f);
    rt.fill(coef_, 0.0f);
    partials_ = rt.alloc<float>(3 * groups_, "image_loss.partials");
    terms_ = rt.alloc<float>(3, "image_loss.terms");
    rt.fill(terms_, 0.0f);
}

double ImageLoss::loss(double l1, double ssim) {
    return (double)VGR_RENDER_L1_WEIGHT * l1 + (double)VGR_RENDER_SSIM_WEIGHT * (1.0 - ssim);
}

void ImageLoss::forward(const Buffer<float>& x, const Buffer<float>& y, float ssim_scale) {
    const size_t n = 3 * (size_t)W_ * H_;
    need_values("image loss", x.name(), x.size(), n);
    need_values("image loss", y.name(), y.size(), n);
    const int wx = (int)gx_, ws = (int)ws_, hp = (int)hp_;
    const Range local(wg_, 1);
    k_pad_.args(W_, H_, ws, x, y, xp_, yp_);
    rt_.launch(k_pad_, Range(gx_, 3 * (size_t)H_), local);
    k_h5_.args(wx, hp, ws, xp_, yp_, h5_);
    rt_.launch(k_h5_, Range(gx_, 3 * hp_), local);
    k_v5_.args(W_, H_, wx, ws, ssim_scale, h5_, coef_, smap_);
    rt_.launch(k_v5_, Range(gx_, 3 * (size_t)H_), local);
    k_sums_.args(W_, H_, wx, ws, smap_, xp_, yp_, partials_);
    rt_.launch(k_sums_, Range(groups_ * wg_), Range(wg_));
    k_reduce_.args((uint32_t)groups_, (float)(1.0 / (double)n), partials_, terms_);
    rt_.launch(k_reduce_, Range(wg_, 3), Range(wg_, 1));
}

void ImageLoss::evaluate(const Buffer<float>& x, const Buffer<float>& y) { forward(x, y, 0.0f); }

void ImageLoss::compute(const Buffer<float>& x, const Buffer<float>& y, float weight, Buffer<float>& grad,
                        bool accumulate) {
    const size_t n = 3 * (size_t)W_ * H_;
    need_values("image loss", grad.name(), grad.size(), n);
    const double inv_n = 1.0 / (double)n;
    forward(x, y, (float)(-(double)VGR_RENDER_SSIM_WEIGHT * weight * inv_n));
    const int wx = (int)gx_, ws = (int)ws_, hp = (int)hp_;
    const Range local(wg_, 1);
    k_h3_.args(wx, hp, ws, coef_, h5_);
    rt_.launch(k_h3_, Range(gx_, 3 * hp_), local);
    k_grad_.args(W_, H_, wx, ws, (float)((double)VGR_RENDER_L1_WEIGHT * weight * inv_n), (int)(accumulate ? 1 : 0),
                 h5_, xp_, yp_, grad);
    rt_.launch(k_grad_, Range(gx_, 3 * (size_t)H_), local);
}

// --- MeanSquaredError --------------------------------------------------------------------------------

MeanSquaredError::MeanSquaredError(Runtime& rt, size_t n) : rt_(rt), n_(n) {
    if (n == 0 || n > 0xFFFFFFFFull) throw InputError("mean squared error: " + std::to_string(n) + " values");
    wg_ = build_with_wg(loss_work_group(rt.device()), [&](const std::string& opt) {
        k_partials_ = rt.kernel("loss/reduce.cl", "sq_diff_partials", opt);
        k_reduce_ = rt.kernel("loss/reduce.cl", "reduce_partials", opt);
        return std::min(k_partials_.max_work_group(), k_reduce_.max_work_group());
    });
    groups_ = round_up(n_, wg_) / wg_;
    partials_ = rt.alloc<float>(groups_, "mse.partials");
    value_ = rt.alloc<float>(1, "mse.value");
    rt.fill(value_, 0.0f);
}

void MeanSquaredError::compute(const Buffer<float>& a, const Buffer<float>& b) {
    need_values("mean squared error", a.name(), a.size(), n_);
    need_values("mean squared error", b.name(), b.size(), n_);
    k_partials_.args((uint32_t)n_, a, b, partials_);
    rt_.launch(k_partials_, Range(groups_ * wg_), Range(wg_));
    k_reduce_.args((uint32_t)groups_, (float)(1.0 / (double)n_), partials_, value_);
    rt_.launch(k_reduce_, Range(wg_, 1), Range(wg_, 1));
}

}  // namespace vgr
