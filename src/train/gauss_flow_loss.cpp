// Owns: the host side of the per-Gaussian motion term (gauss_flow_loss.hpp): the track-cell grids, buffers
// and launch order of kernels/loss/gauss_flow.cl.
#include "train/gauss_flow_loss.hpp"

#include <algorithm>
#include <cmath>

namespace vgr {

GaussFlowLoss::GaussFlowLoss(Runtime& rt, const Scene& s, const ModelConfig& mc, float min_alpha, float z_margin,
                             float max_spread)
    : rt_(rt), W_(s.width), H_(s.height), T_(s.frames), npts_((size_t)s.track_points), bg_depth_(mc.background_depth),
      min_alpha_(min_alpha), z_margin_(z_margin), max_spread_(max_spread) {
    wg_ = std::min<size_t>(64, rt.device().max_work_group_size);
    const std::string opts = "-DWG=" + std::to_string(wg_);
    k_res_ = rt.kernel("loss/gauss_flow.cl", "gflow_residuals", opts);
    k_red_ = rt.kernel("loss/gauss_flow.cl", "gflow_reduce", opts);
    k_grad_ = rt.kernel("loss/gauss_flow.cl", "gflow_grad", opts);
    for (const auto& [q, tr] : s.tracks) cells_.emplace(q, track_cells(rt, s, q, tr));
    stats_ = rt.alloc<float>(2, "gflow.stats");
    rt.fill(stats_, 0.f);
}

void GaussFlowLoss::reserve(size_t capacity) {
    resid_ = rt_.alloc<float>(capacity * 2, "gflow.resid");
    wts_ = rt_.alloc<float>(capacity, "gflow.weights");
}

GaussFlowLoss::TrackCells GaussFlowLoss::track_cells(Runtime& rt, const Scene& s, int q, const std::vector<float>& tr) {
    const int np = s.track_points;
    auto at = [&](int j) { return &tr[((size_t)q * np + j) * 4]; };
    int vis = 0;
    for (int j = 0; j < np; ++j) vis += at(j)[2] > 0.5f;
    TrackCells c;
    c.cell = std::clamp((int)std::lround(std::sqrt((double)s.width * s.height / std::max(vis, 1))), 2, 64);
    c.gx = (s.width + c.cell - 1) / c.cell;
    c.gy = (s.height + c.cell - 1) / c.cell;
    std::vector<int32_t> cells((size_t)c.gx * c.gy, -1);
    std::vector<float> best(cells.size(), 1e30f);
    for (int j = 0; j < np; ++j) {
        const float* d = at(j);
        if (d[2] <= 0.5f) continue;
        const int cx = (int)std::floor((d[0] + 0.5f) / c.cell), cy = (int)std::floor((d[1] + 0.5f) / c.cell);
        if (cx < 0 || cy < 0 || cx >= c.gx || cy >= c.gy) continue;
        const float ex = d[0] - ((cx + 0.5f) * c.cell - 0.5f), ey = d[1] - ((cy + 0.5f) * c.cell - 0.5f);
        const float dist = ex * ex + ey * ey;
        const size_t k = (size_t)cy * c.gx + cx;
        if (dist < best[k]) best[k] = dist, cells[k] = j;
    }
    c.cells = rt.upload(cells, "gflow.cells");
    return c;
}

void GaussFlowLoss::compute(int t1, int t2, const Buffer<float>& tracks, size_t count, const Buffer<float>& pos1,
                            const Buffer<float>& pos2, const Buffer<float>& depth, const Buffer<float>& alpha, float weight,
                            Buffer<float>& v_mu1, Buffer<float>& v_mu2) {
    const uint32_t n = (uint32_t)count;
    if (n == 0) return;
    const TrackCells& c = cells_.at(t1);
    const size_t groups = (n + wg_ - 1) / wg_;
    if (partials_.size() < 3 * groups) partials_ = rt_.alloc<float>(3 * groups, "gflow.partials");
    k_res_.args(n, W_, H_, t1, t2, T_, (uint32_t)npts_, c.cell, c.gx, c.gy, bg_depth_, min_alpha_, z_margin_,
                max_spread_, pos1, pos2, tracks, c.cells, depth, alpha, resid_, wts_,
                partials_);
    rt_.launch(k_res_, Range(groups * wg_), Range(wg_));
    k_red_.args((uint32_t)groups, W_, H_, partials_, stats_);
    rt_.launch(k_red_, Range(wg_), Range(wg_));
    k_grad_.args(n, W_, H_, weight, resid_, wts_, stats_, v_mu1, v_mu2);
    rt_.launch(k_grad_, Range(round_up(n, wg_)), Range(wg_));
}

}  // namespace vgr
