// Owns: the public API of the differentiable splatting engine — render a set of moving 3D Gaussians at a
// (fractional) time under the fixed orthographic camera, and back-propagate gradients of any loss on the
// rendered maps to every Gaussian parameter. Conventions and layouts: docs/conventions.md.
#pragma once

#include <algorithm>
#include <array>
#include <cstdint>
#include <string>
#include <vector>

#include "host/runtime.hpp"
#include "primitives/device_sort.hpp"

namespace vgr {

// Rasterizer variants (docs/splatting.md has the measurements behind the default):
// Pixel — one work-item per pixel, 16x16 work-groups with local memory (GPUs);
// Tile  — one work-item per tile, rows as 8- or 16-lane float vectors, no barriers (CPU devices).
// Auto  — Tile on CPU devices, Pixel elsewhere; $VGR_RASTER=pixel|tile overrides it.
enum class RasterVariant { Auto, Pixel, Tile };

// How the backward sums each Gaussian's gradient over the tiles it touches:
// Records — one record per (Gaussian, tile) entry, summed in a fixed order: deterministic, no atomics;
// Atomic  — atomic adds into one accumulator per Gaussian (native float atomics, else compare-and-swap);
// Auto    — Atomic where the device has native float atomic add, Records elsewhere;
//           $VGR_GRAD_REDUCE=records|atomic overrides it.
enum class GradReduce { Auto, Records, Atomic };

// Where the Records reduction sums each Gaussian's records (the same sums, bit for bit):
// Inline — inside project_backward, a work-item per Gaussian (GPUs);
// Apart  — a kernel of its own first, a work-item per block of Gaussians reading their records as one stream
//          (CPU devices, where the per-Gaussian loop became gathers; kernels/splat/sum_records.cl);
// Auto   — Apart on CPU devices, Inline elsewhere; $VGR_RECORD_SUM=inline|apart overrides it.
enum class RecordSum { Auto, Inline, Apart };

constexpr int kMaxAttached = 8;

// Sizes fixed for an engine: image size, trajectory basis, extra channels.
struct SplatConfig {
    int width = 0;
    int height = 0;
    int P = 8;  // polynomial degree of the trajectories
    int L = 8;  // Fourier terms
    int C = 0;  // extra channels (labels, features, positions at a second time)
    RasterVariant raster = RasterVariant::Auto;
    GradReduce grad_reduce = GradReduce::Auto;
    // The depth map blended with opacity detached, like the extra channels: its gradient reaches each
    // Gaussian's depth (z) only, not its weights (opacity, position, shape). The trainer's setting: a depth
    // loss that moved weights fought the render loss (docs/training.md).
    bool depth_detached = false;
    // Extra channels [attached_first, attached_first + attached_count) blended with opacity attached: their
    // gradient also reaches each Gaussian's weights (opacity, position, shape), as colour's does; the other
    // extra channels' reaches only the channel values. The trainer attaches the label channels
    // (TrainConfig::labels_attached). At most kMaxAttached.
    int attached_first = 0;
    int attached_count = 0;
    // The backward writes the trajectory coefficients' gradients. Off: it leaves grads.pos_coefs and
    // grads.rot_coefs alone (they may be empty) and grads.means, grads.quats hold the gradients on the
    // position and rotation at the render's time, from which the caller forms them (the trainer does it
    // inside Adam, kernels/optim/adam_traj.cl: the [N, NB, 7] gradient is never stored).
    bool coef_grads = true;
    // Buffers the backward's gradient records are split into by extra-channel groups (1..4; records only):
    // 0 picks the fewest whose largest buffer fits the device's largest allocation (1 unless [M, 10 + C]
    // floats pass it, which many GPUs reach with feature channels). The gradients are the same for any split.
    int record_groups = 0;
    // SIMD lanes of the tile rasterizer's row segments (kernels/splat/lanes.h): 8 or 16; 0 picks the
    // device's preferred float vector width (16 with AVX-512, else 8). The results are the same for both.
    int tile_lanes = 0;
    RecordSum record_sum = RecordSum::Auto;
    // Fourier terms of the rotation's trajectory (0..L; -1: L): rot_coefs are [N, nb_rot(), 4], their basis
    // the first nb_rot() values of the position's (the same polynomial terms, the first Lr Fourier pairs).
    int Lr = -1;  // (last, so that the positional initialisers above stay valid)
    int nb() const { return P + 2 * L; }
    int nb_rot() const { return P + 2 * (Lr < 0 ? L : std::min(Lr, L)); }
};

// False where a device is known to compute a variant wrongly (docs/devices.md).
bool raster_variant_supported(const DeviceInfo& d, RasterVariant v, int channels);

// The NB = P + 2L trajectory basis values at normalised time tau (docs/conventions.md), in double.
std::vector<double> trajectory_basis(int P, int L, double tau);

// The orthographic camera: view transform (identity for the fitting camera) and backgrounds.
struct SplatCamera {
    std::array<float, 9> Rv = {1, 0, 0, 0, 1, 0, 0, 0, 1};  // row-major
    std::array<float, 3> tv = {0, 0, 0};
    std::array<float, 3> bg = {0, 0, 0};
    float bg_depth = 1.0f;
};

// One set of per-Gaussian arrays: the parameters, or their gradients (same shapes). Buffers may hold more
// Gaussians than `count` (capacity for densification); only the first `count` are used.
struct GaussianBuffers {
    size_t count = 0;
    Buffer<float> means;           // [N,3]
    Buffer<float> quats;           // [N,4]
    Buffer<float> log_scales;      // [N,3]
    Buffer<float> opacity_logits;  // [N]
    Buffer<float> colors;          // [N,3]
    Buffer<float> pos_coefs;       // [N,NB,3]
    Buffer<float> rot_coefs;       // [N,NB,4]
    Buffer<float> extras;          // [N,C]

    // Allocates zeroed arrays for `capacity` Gaussians.
    static GaussianBuffers allocate(Runtime& rt, const SplatConfig& cfg, size_t capacity, const std::string& tag);
    // The same arrays (shared, no copy) with another extras buffer and count: an engine argument set.
    GaussianBuffers view(const Buffer<float>& other_extras, size_t n) const;
};

// Upstream gradients on the rendered maps.
struct RenderGrads {
    Buffer<float> color;   // [3,H,W]
    Buffer<float> depth;   // [H,W]
    Buffer<float> alpha;   // [H,W]
    Buffer<float> extras;  // [C,H,W]
    static RenderGrads allocate(Runtime& rt, const SplatConfig& cfg);
};

class SplatEngine {
public:
    SplatEngine(Runtime& rt, const SplatConfig& cfg);

    // Renders params at normalised time tau. Outputs stay on the device (color(), depth(), ...); the
    // state the backward needs is kept until the next forward.
    void forward(const GaussianBuffers& params, const SplatCamera& cam, float tau);
    // The same with the trajectory basis at tau already on the device ([P + 2L] floats, as
    // trajectory_basis(P, L, tau) gives): copied on the device, so the render makes no blocking host write.
    void forward(const GaussianBuffers& params, const SplatCamera& cam, float tau, const Buffer<float>& basis);
    // Gradients of the loss whose map gradients are `up` w.r.t. every parameter of the last forward.
    // With accumulate, adds to `grads` instead of overwriting. grad2d_norm [N] receives the densification
    // statistic (added when accumulating).
    void backward(const GaussianBuffers& params, const RenderGrads& up, GaussianBuffers& grads,
                  Buffer<float>& grad2d_norm, bool accumulate = false);

    const Buffer<float>& color() const { return color_; }    // [3,H,W]
    const Buffer<float>& depth() const { return depth_; }    // [H,W]
    const Buffer<float>& alpha() const { return alpha_; }    // [H,W]
    const Buffer<float>& extras() const { return extras_; }  // [C,H,W]
    // Each Gaussian's position at the last forward's tau [N,3] (model space, before the view).
    const Buffer<float>& positions() const { return mu_tau_; }
    const Buffer<uint32_t>& n_contrib() const { return ncontrib_; }  // [H,W]

    const SplatConfig& config() const { return cfg_; }
    int tiles_x() const { return tiles_x_; }
    int tiles_y() const { return tiles_y_; }
    // Tile/Gaussian intersections of the last forward (may wait for that render's count).
    size_t intersections();
    // Renders whose intersections overflowed the buffers' capacity (entries dropped; capacity grown after).
    int overflows() const { return overflows_; }
    // The next forward reads the intersection count back exactly (e.g. after an edit of the Gaussians).
    void sync_next() { sync_next_ = true; }
    int backward_batch() const { return bwd_batch_; }
    // Buffers the gradient records are split into now (SplatConfig::record_groups).
    int record_groups() const { return groups_; }
    // The rasterizer variant in use (never Auto).
    RasterVariant raster_variant() const { return raster_; }
    GradReduce grad_reduce() const { return reduce_; }
    // Where the records are summed (never Auto; Inline with the Atomic reduction).
    RecordSum record_sum() const { return record_sum_; }
    // The weights pass (kernels/splat/weights.cl): for each of nq points [Q,2] (pixels; the pixel each rounds to),
    // up to K (Gaussian index, compositing weight) pairs of the last forward in compositing order, ids ~0 past
    // the end; counts [Q] the pairs written. Same weights as the forward's, so sum w colour + T bg = colour.
    void point_weights(const Buffer<float>& points, size_t nq, int K, Buffer<uint32_t>& ids, Buffer<float>& weights,
                       Buffer<uint32_t>& counts);
    // Every tile's Gaussian list in compositing order (reads back; for tests and debugging).
    std::vector<std::vector<uint32_t>> tile_lists();
    // Device bytes the engine holds now (scratch and outputs, not the parameters).
    long long scratch_bytes() const;

private:
    // The forward with basis_ holding the basis at tau.
    void render(const GaussianBuffers& params, const SplatCamera& cam, float tau);
    void ensure_gaussians(size_t n);
    void launch_raster(const Kernel& k);
    void collect_pending_count();
    void ensure_intersections(size_t m);
    // The fewest record groups (1..4) whose buffers hold `cap` intersections within the largest allocation
    // (the configured number when set); 0 when none does.
    int groups_for(size_t cap) const;
    // (Re)builds the two kernels that read or write records for `groups` groups.
    void build_record_kernels(int groups);
    std::string raster_opts_, project_bwd_opts_;

    Runtime& rt_;
    SplatConfig cfg_;
    int tiles_x_ = 0, tiles_y_ = 0;
    int bwd_batch_ = 8;
    int groups_ = 1, group_channels_ = 0;  // record groups and extra channels per group
    RasterVariant raster_ = RasterVariant::Pixel;
    GradReduce reduce_ = GradReduce::Records;
    RecordSum record_sum_ = RecordSum::Inline;
    size_t small_wg_ = 64;   // work-group of the per-Gaussian kernels
    static constexpr size_t kProjectLanes = 8;  // Gaussians per work-item of project_forward_lanes
    size_t project_lanes_ = 1;                  // 1: project_forward (one Gaussian a work-item)
    Kernel k_project_, k_project_bwd_, k_sum_records_, k_gather_counts_, k_emit_, k_ranges_, k_fwd_, k_bwd_, k_weights_, k_pack_splats_, k_gather_entries_;
    DeviceSort sort_;

    // Last forward.
    size_t n_ = 0, m_ = 0, m_used_ = 0, last_n_ = SIZE_MAX;
    bool m_known_ = true, sync_next_ = true;
    int overflows_ = 0;
    uint32_t pending_total_ = 0;
    Handle<cl_event> pending_event_;
    float tau_ = 0;
    SplatCamera cam_;

    // Per Gaussian.
    size_t cap_n_ = 0;
    Buffer<float> uv_, pdepth_, conic_, opacity_, extent_;
    Buffer<float> mu_tau_, q_tau_;  // [N,3], [N,4] position and rotation at the last forward's tau
    Buffer<int32_t> rect_;
    Buffer<uint32_t> ntiles_, tile_mask_, depth_key_, depth_order_, key_tmp_, val_tmp_, counts_, offsets_, gauss_offset_;
    Buffer<float> record_sums_;    // [N, 10 + C] (RecordSum::Apart)
    // Per intersection.
    size_t cap_m_ = 0;
    Buffer<uint32_t> isect_tile_, isect_k_, isect_gid_, isect_tile_tmp_, isect_k_tmp_;
    Buffer<float> entries_;        // [M, 16] the tile rasterizers' entry rows (kernels/splat/entry.h)
    Buffer<float> splat_rows_;     // [N, 16] the same per Gaussian (pack_splats)
    Buffer<float> records_;        // [M, 10 + CG] (group 0), or the accumulators [N, 10 + C]
    Buffer<float> records_g_[3];   // [M, CG] groups 1..3 (record_groups > 1)
    // Scan/sort scratch and outputs.
    Buffer<uint32_t> ranges_;
    Buffer<float> basis_;
    Buffer<float> color_, depth_, alpha_, extras_, T_;
    Buffer<uint32_t> ncontrib_;
};

}  // namespace vgr
