// Owns: the as-rigid-as-possible neighbour term as device work (kernels/train/arap.cl): the sampled nodes
// and their K nearest neighbours at a frame t1 (rebuilt every arap_every steps and after densification),
// the energy between t1 and t2 (weighted; energy()) and its gradient on the positions at t1 and t2.
#pragma once

#include <cstdint>
#include <random>
#include <vector>

#include "host/runtime.hpp"
#include "primitives/device_sort.hpp"
#include "model/model.hpp"
#include "train/config.hpp"
#include "vgr/splat.hpp"

namespace vgr {

class ArapTerm {
public:
    static constexpr int kK = 5;  // neighbours per node (ARAP_K of the kernels)
    ArapTerm(Runtime& rt, const ModelConfig& mc, const TrainConfig& cfg);
    // True when a step `it` rebuilds the neighbours first (every arap_every steps, or after stale()).
    bool due(int it) const { return stale_ || it % every_ == 0; }
    // The neighbour indices refer to arrays that changed (densification): rebuild on the next step.
    void mark_stale() { stale_ = true; }
    // New nodes (min(arap_nodes, count) drawn from rng) and their neighbours by position at t1 (basis1
    // [NB]) among the first `count` Gaussians of params (capacity `capacity`).
    void rebuild(const GaussianBuffers& params, size_t count, size_t capacity, const Buffer<float>& basis1,
                 std::mt19937& rng);
    // energy() <- weight / (M K) sum ||e(t2) - R e(t1)||^2 over the current neighbours; its gradient on each
    // Gaussian's position at t1 and t2 added to v_mu1, v_mu2 [N,3] (the trainer's Adam carries them to
    // means and pos_coefs: adam_traj.cl).
    void compute(const GaussianBuffers& params, const Buffer<float>& basis1, const Buffer<float>& basis2,
                 Buffer<float>& v_mu1, Buffer<float>& v_mu2);
    const Buffer<float>& energy() const { return total_; }  // [1], weight included
    const Buffer<float>& node_energy() const { return energy_; }  // [M] per node, weight included

    // The current nodes and neighbours for a checkpoint (empty when stale).
    bool has_neighbours() const { return !stale_ && m_ > 0; }
    std::vector<uint32_t> nodes() const;
    std::vector<int32_t> neighbours() const;
    // Takes saved nodes and neighbours when they fit `count` Gaussians and arap_nodes; false (nothing
    // changed) otherwise.
    bool restore(const std::vector<uint32_t>& nodes, const std::vector<int32_t>& nbr, size_t count);

private:
    // Sorts the gradient records by the Gaussian they belong to (after the nodes or neighbours change).
    void sort_targets(uint32_t count);

    Runtime& rt_;
    size_t wg_;
    int nodes_max_, every_;
    float radius_, weight_;
    bool stale_ = true;
    uint32_t m_ = 0;
    size_t red_wg_ = 64;
    Kernel k_positions_, k_knn_, k_energy_, k_keys_, k_scatter_, k_total_;
    Buffer<float> energy_, rec_, pos_, total_;  // [M], [M,K+1,6], [N,3], [1]
    Buffer<uint32_t> nodes_;                    // [M]
    Buffer<int32_t> nbr_;                       // [M,K]
    Buffer<uint32_t> tkeys_, trec_, tkeys_tmp_, trec_tmp_;  // [M*(K+1)] records sorted by Gaussian
    DeviceSort sort_;
    std::vector<uint32_t> nodes_host_;  // source of the non-blocking nodes write
    Handle<cl_event> nodes_written_;
};

}  // namespace vgr
