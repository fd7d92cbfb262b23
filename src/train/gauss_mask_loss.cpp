// Owns: the host side of the per-Gaussian mask term (gauss_mask_loss.hpp): the masks' distance fields
// (OpenCV's exact Euclidean distance transform), buffers and launch order of kernels/loss/gauss_mask.cl.
#include "train/gauss_mask_loss.hpp"

#include <algorithm>
#include <cmath>

#include <opencv2/imgproc.hpp>

namespace vgr {

std::vector<uint16_t> mask_distance_field(const Scene& s) {
    const int W = s.width, H = s.height, T = s.frames, K = s.objects;
    const size_t hw = (size_t)W * H;
    std::vector<uint16_t> out((size_t)K * T * hw, GaussMaskLoss::kUnseen);
    if (s.label_ids.empty()) return out;
    cv::Mat outside(H, W, CV_8U), dist;
    for (int k = 0; k < K; ++k)
        for (int t = 0; t < T; ++t) {
            const auto& ids = s.label_ids[(size_t)t];
            bool seen = false;
            for (int y = 0; y < H; ++y)
                for (int x = 0; x < W; ++x) {
                    const bool on = ids[(size_t)y * W + x] == k + 1;
                    outside.at<uint8_t>(y, x) = on ? 0 : 255;
                    seen = seen || on;
                }
            if (!seen) continue;
            cv::distanceTransform(outside, dist, cv::DIST_L2, cv::DIST_MASK_PRECISE, CV_32F);
            uint16_t* o = &out[((size_t)k * T + t) * hw];
            for (int y = 0; y < H; ++y)
                for (int x = 0; x < W; ++x) {
                    const size_t p = (size_t)y * W + x;
                    const float d = std::round(dist.at<float>(y, x) * GaussMaskLoss::kScale);
                    // Another object's pixels, and occluders of the masks' layered depth: k may be hidden there.
                    o[p] = (ids[p] != 0 && ids[p] != k + 1) || is_mask_occluder(s, t, p)
                               ? GaussMaskLoss::kOther
                               : (uint16_t)std::min(d, (float)(GaussMaskLoss::kOther - 1));
                }
        }
    return out;
}

GaussMaskLoss::GaussMaskLoss(Runtime& rt, const Scene& s, const ModelConfig& mc, float range)
    : rt_(rt), W_(s.width), H_(s.height), T_(s.frames), K_(mc.labels), A_(mc.attributes()), range_(range) {
    if (K_ <= 0 || K_ != s.objects || s.label_ids.empty())
        throw InputError("the Gaussian mask term needs the scene's masks as the model's labels");
    wg_ = std::min<size_t>(64, rt.device().max_work_group_size);
    const std::string opts = "-DTRAJ_P=" + std::to_string(mc.P) + " -DTRAJ_L=" + std::to_string(mc.L) +
                             " -DWG=" + std::to_string(wg_);
    k_res_ = rt.kernel("loss/gauss_mask.cl", "gmask_residuals", opts);
    k_red_ = rt.kernel("loss/gauss_mask.cl", "gmask_reduce", opts);
    k_grad_ = rt.kernel("loss/gauss_mask.cl", "gmask_grad", opts);
    dist_ = rt.upload(mask_distance_field(s), "gmask.distance");
    stats_ = rt.alloc<float>(2, "gmask.stats");
    rt.fill(stats_, 0.f);
}

void GaussMaskLoss::reserve(size_t capacity) { dpix_ = rt_.alloc<float>(capacity * 2, "gmask.dpix"); }

void GaussMaskLoss::compute(int t, const GaussianBuffers& params, size_t count, const Buffer<float>& basis, float weight,
                            Buffer<float>& v_mu) {
    const uint32_t n = (uint32_t)count;
    if (n == 0) return;
    const size_t groups = (n + wg_ - 1) / wg_;
    if (partials_.size() < 3 * groups) partials_ = rt_.alloc<float>(3 * groups, "gmask.partials");
    k_res_.args(n, W_, H_, t, T_, K_, A_, range_, params.means, params.pos_coefs, basis, params.extras, dist_, dpix_,
                partials_);
    rt_.launch(k_res_, Range(groups * wg_), Range(wg_));
    k_red_.args((uint32_t)groups, W_, H_, partials_, stats_);
    rt_.launch(k_red_, Range(wg_), Range(wg_));
    k_grad_.args(n, W_, H_, weight, dpix_, stats_, v_mu);
    rt_.launch(k_grad_, Range(round_up(n, wg_)), Range(wg_));
}

}  // namespace vgr
