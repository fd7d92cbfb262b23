// Owns: the host side of the smoothness term (smooth_term.hpp): the Gram matrix and the launches.
#include "train/smooth_term.hpp"

#include <algorithm>
#include <cmath>

namespace vgr {

namespace {

// The NB second derivatives of the basis at tau.
std::vector<double> basis_second_derivatives(int P, int L, double tau) {
    const double pi = 3.14159265358979323846;
    std::vector<double> d;
    for (int j = 0; j < P; ++j) {
        const int p = j + 1;
        d.push_back(p >= 2 ? p * (p - 1) * std::pow(tau, p - 2) : 0.0);
    }
    for (int l = 1; l <= L; ++l) {
        const double w = l * pi;
        d.push_back(-w * w * std::cos(w * tau));
        d.push_back(-w * w * std::sin(w * tau));
    }
    return d;
}

}  // namespace

std::vector<double> acceleration_gram(int P, int L) {
    const int NB = P + 2 * L, n = 4096;
    std::vector<double> G((size_t)NB * NB, 0.0);
    for (int s = 0; s <= n; ++s) {
        const double w = (s == 0 || s == n) ? 1.0 : (s % 2 ? 4.0 : 2.0);
        const auto d = basis_second_derivatives(P, L, (double)s / n);
        for (int j = 0; j < NB; ++j)
            for (int k = 0; k < NB; ++k) G[(size_t)j * NB + k] += w * d[j] * d[k];
    }
    for (auto& g : G) g /= 3.0 * n;
    return G;
}

SmoothTerm::SmoothTerm(Runtime& rt, const ModelConfig& mc) : rt_(rt), nb_(mc.nb()) {
    wg_ = 64;
    while (wg_ > rt.device().max_work_group_size) wg_ /= 2;
    const std::string opts = "-DTRAJ_P=" + std::to_string(mc.P) + " -DTRAJ_L=" + std::to_string(mc.L) + " -DWG=" + std::to_string(wg_);
    k_grad_ = rt.kernel("loss/smooth.cl", "smooth_grad", opts);
    k_reduce_ = rt.kernel("loss/reduce.cl", "reduce_partials", "-DWG=" + std::to_string(wg_));
    const auto G = acceleration_gram(mc.P, mc.L);
    gram_ = rt.upload(std::vector<float>(G.begin(), G.end()), "smooth.gram");
    total_ = rt.alloc<float>(1, "smooth.total");
    rt.fill(total_, 0.f);
}

void SmoothTerm::compute(const GaussianBuffers& params, size_t count, float weight) {
    if (count == 0) return;
    if (grad_.size() < count * (size_t)nb_ * 3) grad_ = rt_.alloc<float>(params.pos_coefs.size(), "smooth.grad");
    const size_t groups = (count + wg_ - 1) / wg_;
    if (partials_.size() < 3 * groups) partials_ = rt_.alloc<float>(3 * groups, "smooth.partials");
    const float scale = weight / (float)count;
    k_grad_.args((uint32_t)count, scale, gram_, params.pos_coefs, grad_, partials_);
    rt_.launch(k_grad_, Range(groups * wg_), Range(wg_));
    k_reduce_.args((uint32_t)groups, scale, partials_, total_);
    rt_.launch(k_reduce_, Range(wg_, 1), Range(wg_, 1));
}

}  // namespace vgr
