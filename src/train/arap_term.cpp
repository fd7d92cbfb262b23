// Owns: the host side of the ARAP term (arap_term.hpp): node sampling, buffers and launch order of
// kernels/train/arap.cl.
#include "train/arap_term.hpp"

#include <algorithm>
#include <numeric>

namespace vgr {

ArapTerm::ArapTerm(Runtime& rt, const ModelConfig& mc, const TrainConfig& cfg)
    : rt_(rt), nodes_max_(cfg.arap_nodes), every_(cfg.arap_every), radius_(cfg.arap_radius), weight_(cfg.w_arap) {
    wg_ = std::min<size_t>(64, rt.device().max_work_group_size);
    const std::string traj = "-DTRAJ_P=" + std::to_string(mc.P) + " -DTRAJ_L=" + std::to_string(mc.L);
    k_positions_ = rt.kernel("train/arap.cl", "eval_positions", traj);
    k_knn_ = rt.kernel("train/arap.cl", "arap_knn", traj);
    k_energy_ = rt.kernel("train/arap.cl", "arap_energy", traj);
    k_scatter_ = rt.kernel("train/arap.cl", "arap_scatter", traj);
    energy_ = rt.alloc<float>((size_t)nodes_max_, "arap.energy");
    rec_ = rt.alloc<float>((size_t)nodes_max_ * (kK + 1) * 6, "arap.records");
    nodes_ = rt.alloc<uint32_t>((size_t)nodes_max_, "arap.nodes");
    nbr_ = rt.alloc<int32_t>((size_t)nodes_max_ * kK, "arap.neighbours");
    total_ = rt.alloc<float>(1, "arap.total");
    rt.fill(total_, 0.f);
}

void ArapTerm::rebuild(const GaussianBuffers& params, size_t count, size_t capacity, const Buffer<float>& basis1,
                       std::mt19937& rng) {
    const uint32_t n = (uint32_t)count;
    const uint32_t m = (uint32_t)std::min<size_t>((size_t)nodes_max_, count);
    std::vector<uint32_t> idx(count);
    std::iota(idx.begin(), idx.end(), 0u);
    for (uint32_t k = 0; k < m; ++k) std::swap(idx[k], idx[k + rng() % (count - k)]);
    idx.resize(m);
    rt_.write(nodes_, idx);
    if (pos_.size() < 3 * count) pos_ = rt_.alloc<float>(3 * capacity, "arap.positions");
    k_positions_.args(n, params.means, params.pos_coefs, basis1, pos_);
    rt_.launch(k_positions_, Range(round_up(n, wg_)), Range(wg_));
    k_knn_.args(m, n, radius_ * radius_, nodes_, pos_, nbr_);
    rt_.launch(k_knn_, Range(round_up(m, wg_)), Range(wg_));
    m_ = m;
    stale_ = false;
}

void ArapTerm::compute(const GaussianBuffers& params, const Buffer<float>& basis1, const Buffer<float>& basis2,
                       GaussianBuffers& grads) {
    k_energy_.args(m_, weight_, nodes_, nbr_, params.means, params.pos_coefs, basis1, basis2, rec_, energy_);
    rt_.launch(k_energy_, Range(round_up(m_, wg_)), Range(wg_));
    k_scatter_.args(m_, nodes_, nbr_, basis1, basis2, rec_, energy_, grads.means, grads.pos_coefs, total_);
    rt_.launch(k_scatter_, Range(1), Range(1));
}

std::vector<uint32_t> ArapTerm::nodes() const { return rt_.read(nodes_, m_); }
std::vector<int32_t> ArapTerm::neighbours() const { return rt_.read(nbr_, (size_t)m_ * kK); }

bool ArapTerm::restore(const std::vector<uint32_t>& nodes, const std::vector<int32_t>& nbr, size_t count) {
    const size_t m = std::min<size_t>((size_t)nodes_max_, count);
    bool ok = nodes.size() == m && nbr.size() == m * kK;
    for (uint32_t v : nodes) ok = ok && v < count;
    for (int32_t v : nbr) ok = ok && v >= -1 && v < (int32_t)count;
    if (!ok) return false;
    rt_.write(nodes_, nodes);
    rt_.write(nbr_, nbr);
    m_ = (uint32_t)m;
    stale_ = false;
    return true;
}

}  // namespace vgr
