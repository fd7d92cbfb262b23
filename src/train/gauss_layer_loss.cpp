// Owns: the host side of the per-Gaussian layer term (gauss_layer_loss.hpp): buffers and launch order of
// kernels/loss/gauss_layer.cl, and the layers' offsets in a normalised prior.
#include "train/gauss_layer_loss.hpp"

#include <algorithm>

namespace vgr {

std::pair<float, float> layer_offsets(float median, float scale) {
    if (!(scale > 1e-12f)) return {0.f, 0.f};
    return {(1.f - median) / scale, 0.5f / scale};
}

GaussLayerLoss::GaussLayerLoss(Runtime& rt, const Scene& s, const ModelConfig& mc, float margin, float range,
                               const Buffer<uint16_t>& dist)
    : rt_(rt), W_(s.width), H_(s.height), T_(s.frames), K_(mc.labels), A_(mc.attributes()), margin_(margin),
      range_(range), dist_(dist) {
    if (K_ <= 0 || K_ != s.objects || s.label_ids.empty())
        throw InputError("the Gaussian layer term needs the scene's masks as the model's labels");
    if (dist_.size() != (size_t)K_ * T_ * W_ * H_) throw Error("the Gaussian layer term's distance field has the wrong size");
    wg_ = std::min<size_t>(64, rt.device().max_work_group_size);
    const std::string opts = "-DTRAJ_P=" + std::to_string(mc.P) + " -DTRAJ_L=" + std::to_string(mc.L) +
                             " -DWG=" + std::to_string(wg_);
    k_res_ = rt.kernel("loss/gauss_layer.cl", "glayer_residuals", opts);
    k_red_ = rt.kernel("loss/gauss_layer.cl", "glayer_reduce", opts);
    k_grad_ = rt.kernel("loss/gauss_layer.cl", "glayer_grad", opts);
    stats_ = rt.alloc<float>(2, "glayer.stats");
    rt.fill(stats_, 0.f);
}

void GaussLayerLoss::reserve(size_t capacity) { dz_ = rt_.alloc<float>(capacity, "glayer.dz"); }

void GaussLayerLoss::compute(int t, const GaussianBuffers& params, size_t count, const Buffer<float>& basis,
                             const Buffer<float>& depth_terms, float pb, float pg, float weight, Buffer<float>& v_mu) {
    const uint32_t n = (uint32_t)count;
    if (n == 0) return;
    const size_t groups = (n + wg_ - 1) / wg_;
    if (partials_.size() < 3 * groups) partials_ = rt_.alloc<float>(3 * groups, "glayer.partials");
    k_res_.args(n, W_, H_, t, T_, K_, A_, pb, pg, margin_, range_, params.means, params.pos_coefs, basis, params.extras,
                dist_, depth_terms, dz_, partials_);
    rt_.launch(k_res_, Range(groups * wg_), Range(wg_));
    k_red_.args((uint32_t)groups, pg, partials_, depth_terms, stats_);
    rt_.launch(k_red_, Range(wg_), Range(wg_));
    k_grad_.args(n, weight, pg, dz_, depth_terms, stats_, v_mu);
    rt_.launch(k_grad_, Range(round_up(n, wg_)), Range(wg_));
}

}  // namespace vgr
