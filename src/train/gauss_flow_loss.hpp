// Owns: the per-Gaussian motion term as device work (kernels/loss/gauss_flow.cl, docs/training.md "Gaussian
// flow"): the grid of one track point per cell of every query frame, the per-Gaussian residuals and
// weights, the total (stats()) and the gradient on the trajectory coefficients.
#pragma once

#include <map>

#include "host/runtime.hpp"
#include "model/model.hpp"
#include "train/scene.hpp"
#include "vgr/splat.hpp"

namespace vgr {

class GaussFlowLoss {
public:
    // z_margin: depth a Gaussian may lie behind the rendered surface and still count (1e30: no depth test);
    // max_spread: px of disagreement of neighbouring tracks that makes a motion boundary.
    GaussFlowLoss(Runtime& rt, const Scene& s, const ModelConfig& mc, float min_alpha, float z_margin,
                  float max_spread);
    // Per-Gaussian arrays for up to `capacity` Gaussians.
    void reserve(size_t capacity);
    // The term between t1 and t2 for the first `count` Gaussians, at positions pos1, pos2 [N,3] (at t1 and
    // t2), with tracks [T,Np,4] of query frame t1 and depth, alpha [H,W] rendered at t1. stats() <- [loss
    // before the weight, counted Gaussians]; weight times the gradient on each Gaussian's motion added to
    // v_mu2 [N,3] (its position at t2) and subtracted from v_mu1 (at t1). Nothing when count is 0.
    void compute(int t1, int t2, const Buffer<float>& tracks, size_t count, const Buffer<float>& pos1,
                 const Buffer<float>& pos2, const Buffer<float>& depth, const Buffer<float>& alpha, float weight,
                 Buffer<float>& v_mu1, Buffer<float>& v_mu2);
    const Buffer<float>& stats() const { return stats_; }  // [2]

private:
    // The grid over query frame q (kernels/loss/gauss_flow.cl): cell size from the density of the points
    // visible at q; in each cell the point nearest its centre.
    struct TrackCells {
        int cell = 8, gx = 1, gy = 1;
        Buffer<int32_t> cells;  // [GY,GX]
    };
    static TrackCells track_cells(Runtime& rt, const Scene& s, int q, const std::vector<float>& tr);

    Runtime& rt_;
    int W_, H_, T_;
    size_t npts_, wg_;
    float bg_depth_, min_alpha_, z_margin_, max_spread_;
    Kernel k_res_, k_red_, k_grad_;
    std::map<int, TrackCells> cells_;
    Buffer<float> resid_, wts_, partials_, stats_;  // [cap,2], [cap], [3,G], [2]
};

}  // namespace vgr
