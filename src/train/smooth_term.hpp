// Owns: the trajectory smoothness term as device work (kernels/loss/smooth.cl, docs/training.md "Smooth
// trajectories"): weight / N times the sum over Gaussians and axes of the squared acceleration of mu(tau)
// integrated over the clip, and its gradient on pos_coefs. The data terms see the trajectories at whole
// frames only; this term decides what they do in between (frame interpolation, slow motion).
#pragma once

#include <vector>

#include "host/runtime.hpp"
#include "model/model.hpp"
#include "vgr/splat.hpp"

namespace vgr {

// G [NB,NB] (row-major, double): G_jk = integral over tau in [0,1] of b_j''(tau) b_k''(tau), the basis of
// docs/conventions.md (tau^(j+1), cos(l pi tau), sin(l pi tau)); composite Simpson on 4096 intervals.
std::vector<double> acceleration_gram(int P, int L);

class SmoothTerm {
public:
    SmoothTerm(Runtime& rt, const ModelConfig& mc);
    // energy() <- weight / count * sum_i sum_d c_id^T G c_id over the first `count` Gaussians;
    // gradient() <- its gradient on pos_coefs. Nothing when count is 0.
    void compute(const GaussianBuffers& params, size_t count, float weight);
    const Buffer<float>& energy() const { return total_; }  // [1], weight included
    const Buffer<float>& gradient() const { return grad_; }  // [count, NB, 3]

private:
    Runtime& rt_;
    size_t wg_;
    Kernel k_grad_, k_reduce_;
    int nb_;
    Buffer<float> gram_, partials_, total_, grad_;  // [NB,NB], [3,G], [1], [N,NB,3]
};

}  // namespace vgr
