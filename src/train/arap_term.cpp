// Owns: the host side of the ARAP term (arap_term.hpp): node sampling, buffers and launch order of
// kernels/train/arap.cl.
#include "train/arap_term.hpp"

#include <algorithm>
#include <numeric>

namespace vgr {

ArapTerm::ArapTerm(Runtime& rt, const ModelConfig& mc, const TrainConfig& cfg)
    : rt_(rt), nodes_max_(cfg.arap_nodes), every_(cfg.arap_every), radius_(cfg.arap_radius), weight_(cfg.w_arap),
      sort_(rt) {
    wg_ = std::min<size_t>(64, rt.device().max_work_group_size);
    const std::string traj = "-DTRAJ_P=" + std::to_string(mc.P) + " -DTRAJ_L=" + std::to_string(mc.L);
    k_positions_ = rt.kernel("train/extras.cl", "eval_positions", traj);
    k_knn_ = rt.kernel("train/arap.cl", "arap_knn", traj);
    k_energy_ = rt.kernel("train/arap.cl", "arap_energy", traj);
    k_keys_ = rt.kernel("train/arap.cl", "arap_target_keys", traj);
    k_scatter_ = rt.kernel("train/arap.cl", "arap_scatter", traj);
    red_wg_ = 1;
    while (red_wg_ * 2 <= std::min<size_t>(64, rt.device().max_work_group_size)) red_wg_ *= 2;
    k_total_ = rt.kernel("loss/reduce.cl", "reduce_partials", "-DWG=" + std::to_string(red_wg_));
    const size_t nrec = (size_t)std::max(nodes_max_, 1) * (kK + 1);
    tkeys_ = rt.alloc<uint32_t>(nrec, "arap.target_keys");
    trec_ = rt.alloc<uint32_t>(nrec, "arap.target_records");
    tkeys_tmp_ = rt.alloc<uint32_t>(nrec, "arap.target_keys_tmp");
    trec_tmp_ = rt.alloc<uint32_t>(nrec, "arap.target_records_tmp");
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
    // Non-blocking: the previous write from nodes_host_ must have finished before it is replaced.
    if (nodes_written_) {
        cl_event ev = nodes_written_.get();
        check_cl(clWaitForEvents(1, &ev), "clWaitForEvents(arap.nodes)", rt_.device().label());
    }
    nodes_host_ = std::move(idx);
    nodes_written_ = rt_.write_async(nodes_, nodes_host_.data(), m);
    if (pos_.size() < 3 * count) pos_ = rt_.alloc<float>(3 * capacity, "arap.positions");
    k_positions_.args(n, params.means, params.pos_coefs, basis1, pos_);
    rt_.launch(k_positions_, Range(round_up(n, wg_)), Range(wg_));
    k_knn_.args(m, n, radius_ * radius_, nodes_, pos_, nbr_);
    rt_.launch(k_knn_, Range(round_up(m, wg_)), Range(wg_));
    m_ = m;
    stale_ = false;
    sort_targets(n);
}

void ArapTerm::sort_targets(uint32_t count) {
    const uint32_t nrec = m_ * (kK + 1);
    if (nrec == 0) return;
    k_keys_.args(m_, nodes_, nbr_, tkeys_, trec_);
    rt_.launch(k_keys_, Range(round_up(nrec, wg_)), Range(wg_));
    // Enough low bits that every Gaussian index is below 2^bits - 1, so ~0 (an empty slot) sorts last.
    int bits = 1;
    while (bits < 32 && ((uint64_t)1 << bits) <= (uint64_t)count) ++bits;
    sort_.sort_pairs(tkeys_, trec_, tkeys_tmp_, trec_tmp_, nrec, bits);
}

void ArapTerm::compute(const GaussianBuffers& params, const Buffer<float>& basis1, const Buffer<float>& basis2,
                       Buffer<float>& v_mu1, Buffer<float>& v_mu2) {
    k_energy_.args(m_, weight_, nodes_, nbr_, params.means, params.pos_coefs, basis1, basis2, rec_, energy_);
    rt_.launch(k_energy_, Range(round_up(m_, wg_)), Range(wg_));
    const uint32_t nrec = m_ * (kK + 1);
    k_scatter_.args(nrec, tkeys_, trec_, rec_, v_mu1, v_mu2);
    rt_.launch(k_scatter_, Range(round_up(std::max<uint32_t>(nrec, 1), wg_)), Range(wg_));
    k_total_.args(m_, 1.0f, energy_, total_);
    rt_.launch(k_total_, Range(red_wg_, 1), Range(red_wg_, 1));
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
    sort_targets((uint32_t)count);
    return true;
}

}  // namespace vgr
