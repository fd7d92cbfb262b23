// Owns: the host side of the splatting engine — launch order, buffer capacities and device-dependent
// choices (chunk counts, backward batch size) for kernels/splat/* and kernels/primitives/*.
// Forward: project -> depth sort -> tile counts scan -> emit -> tile sort -> ranges -> rasterize.
// Backward: rasterize_backward (per-entry records) -> project_backward (per-Gaussian sums and chain rule).
#include "vgr/splat.hpp"

#include <algorithm>
#include <cmath>
#include <cstdlib>

#include "../../kernels/common/splat_constants.h"
#include "../../kernels/splat/entry.h"

namespace vgr {
namespace {

constexpr size_t kEntryFloats = VGR_ENTRY_FLOATS;  // one tile-rasterizer entry row (kernels/splat/entry.h)
constexpr size_t kSumRows = 32;  // Gaussians per work-item of sum_records (RecordSum::Apart)

// The capacity of a buffer of `row`-byte rows lowered to what the device's largest allocation `limit` holds
// (0: no limit known): the headroom over `need` rows goes first, and when even `need` rows do not fit,
// LaunchError with `refusal(MiB needed)`.
template <typename Refusal>
size_t fit_allocation(size_t cap, size_t need, unsigned long long row, unsigned long long limit, Refusal refusal) {
    if (limit == 0 || (unsigned long long)cap * row <= limit) return cap;
    if ((unsigned long long)need * row > limit) throw LaunchError(refusal(std::to_string((need * row) >> 20)));
    return (size_t)(limit / row);
}

cl_float16 view_arg(const SplatCamera& c) {
    cl_float16 v{};
    for (int i = 0; i < 9; ++i) v.s[i] = c.Rv[i];
    for (int i = 0; i < 3; ++i) v.s[9 + i] = c.tv[i];
    return v;
}

cl_float4 bg_arg(const SplatCamera& c) {
    cl_float4 b{};
    b.s[0] = c.bg[0];
    b.s[1] = c.bg[1];
    b.s[2] = c.bg[2];
    b.s[3] = c.bg_depth;
    return b;
}

int bits_for(size_t values) {
    int b = 0;
    while ((size_t(1) << b) < values) ++b;
    return std::max(b, 1);
}

// Largest power-of-two batch (<= 32) whose local memory fits the device (rasterize_bwd.cl's arrays).
int choose_backward_batch(const DeviceInfo& d, int channels) {
    if (const char* env = std::getenv("VGR_BWD_BATCH"); env && *env) {
        int b = std::atoi(env);
        if (b >= 1 && b <= 256 && (b & (b - 1)) == 0) return b;
    }
    for (int b = 32; b > 1; b /= 2) {
        const unsigned long long need = (unsigned long long)b * VGR_TILE_PIXELS * 8 + VGR_TILE_PIXELS * 16 +
                                        (unsigned long long)b * (10 + channels) * 4 + b * 48 + 64;
        if (need + 1024 <= d.local_mem_bytes) return b;
    }
    return 1;
}

RasterVariant choose_variant(const SplatConfig& cfg, const DeviceInfo& d) {
    if (cfg.raster != RasterVariant::Auto) return cfg.raster;
    if (const int c = env_choice("VGR_RASTER", "pixel", "tile"); c >= 0)
        return c == 0 ? RasterVariant::Pixel : RasterVariant::Tile;
    // rusticl (Mesa 22.3.6, llvmpipe) computes wrong tile-variant results with 32 extra channels (right
    // with 16 or fewer; docs/devices.md), so it keeps the GPU-style variant, which also keeps that one
    // exercised on every CI run.
    if (d.implementation() == "rusticl") return RasterVariant::Pixel;
    return d.type == "cpu" ? RasterVariant::Tile : RasterVariant::Pixel;
}

GradReduce choose_reduce(const SplatConfig& cfg, const DeviceInfo& d) {
    if (cfg.grad_reduce != GradReduce::Auto) return cfg.grad_reduce;
    if (const int c = env_choice("VGR_GRAD_REDUCE", "records", "atomic"); c >= 0)
        return c == 0 ? GradReduce::Records : GradReduce::Atomic;
    return d.float_atomic_add ? GradReduce::Atomic : GradReduce::Records;
}

RecordSum choose_record_sum(const SplatConfig& cfg, const DeviceInfo& d, GradReduce reduce) {
    if (reduce != GradReduce::Records) return RecordSum::Inline;
    if (cfg.record_sum != RecordSum::Auto) return cfg.record_sum;
    if (const int c = env_choice("VGR_RECORD_SUM", "inline", "apart"); c >= 0)
        return c == 0 ? RecordSum::Inline : RecordSum::Apart;
    return d.type == "cpu" ? RecordSum::Apart : RecordSum::Inline;
}

}  // namespace

bool raster_variant_supported(const DeviceInfo& d, RasterVariant v, int channels) {
    if (v == RasterVariant::Tile && d.implementation() == "rusticl" && channels > 16) return false;
    return true;
}

std::vector<double> trajectory_basis(int P, int L, double tau) {
    const double pi = 3.14159265358979323846;
    std::vector<double> b((size_t)(P + 2 * L));
    for (int j = 0; j < P; ++j) b[j] = std::pow(tau, j + 1);
    for (int l = 1; l <= L; ++l) {
        b[P + 2 * (l - 1)] = std::cos(l * pi * tau);
        b[P + 2 * (l - 1) + 1] = std::sin(l * pi * tau);
    }
    return b;
}

GaussianBuffers GaussianBuffers::allocate(Runtime& rt, const SplatConfig& cfg, size_t cap, const std::string& tag) {
    GaussianBuffers g;
    g.count = cap;
    auto mk = [&](size_t per, const char* name) {
        auto b = rt.alloc<float>(cap * per, tag + "." + name);
        rt.fill(b, 0.0f);
        return b;
    };
    g.means = mk(3, "means");
    g.quats = mk(4, "quats");
    g.log_scales = mk(3, "log_scales");
    g.opacity_logits = mk(1, "opacity_logits");
    g.colors = mk(3, "colors");
    g.pos_coefs = mk((size_t)cfg.nb() * 3, "pos_coefs");
    g.rot_coefs = mk((size_t)cfg.nb_rot() * 4, "rot_coefs");
    g.extras = mk((size_t)cfg.C, "extras");
    return g;
}

GaussianBuffers GaussianBuffers::view(const Buffer<float>& other_extras, size_t n) const {
    GaussianBuffers v;
    v.count = n;
    v.means = means.share();
    v.quats = quats.share();
    v.log_scales = log_scales.share();
    v.opacity_logits = opacity_logits.share();
    v.colors = colors.share();
    v.pos_coefs = pos_coefs.share();
    v.rot_coefs = rot_coefs.share();
    v.extras = other_extras.share();
    return v;
}

RenderGrads RenderGrads::allocate(Runtime& rt, const SplatConfig& cfg) {
    const size_t hw = (size_t)cfg.width * cfg.height;
    RenderGrads r;
    r.color = rt.alloc<float>(3 * hw, "v_color");
    r.depth = rt.alloc<float>(hw, "v_depth");
    r.alpha = rt.alloc<float>(hw, "v_alpha");
    r.extras = rt.alloc<float>((size_t)cfg.C * hw, "v_extras");
    rt.fill(r.color, 0.0f);
    rt.fill(r.depth, 0.0f);
    rt.fill(r.alpha, 0.0f);
    rt.fill(r.extras, 0.0f);
    return r;
}

SplatEngine::SplatEngine(Runtime& rt, const SplatConfig& cfg) : rt_(rt), cfg_(cfg), sort_(rt) {
    if (cfg.width <= 0 || cfg.height <= 0 || cfg.width > 16384 || cfg.height > 16384)
        throw InputError("image size " + std::to_string(cfg.width) + "x" + std::to_string(cfg.height) +
                         " is outside 1..16384");
    if (cfg.P < 0 || cfg.L < 0 || cfg.nb() > 64) throw InputError("trajectory degrees P, L must be >= 0 with P + 2L <= 64");
    if (cfg.Lr < -1 || cfg.Lr > cfg.L)
        throw InputError("the rotation's Fourier terms must lie in 0..L (" + std::to_string(cfg.L) + "), got " +
                         std::to_string(cfg.Lr));
    if (cfg.C < 0 || cfg.C > 256) throw InputError("extra channels C must be in 0..256");
    if (cfg.tile_lanes != 0 && cfg.tile_lanes != 8 && cfg.tile_lanes != 16)
        throw InputError("tile rasterizer lanes must be 8 or 16 (0: the device's choice)");
    tiles_x_ = (cfg.width + VGR_TILE_SIZE - 1) / VGR_TILE_SIZE;
    tiles_y_ = (cfg.height + VGR_TILE_SIZE - 1) / VGR_TILE_SIZE;
    const auto& dev = rt.device();
    bwd_batch_ = choose_backward_batch(dev, cfg.C);
    small_wg_ = std::min<size_t>(64, dev.max_work_group_size);

    raster_ = choose_variant(cfg, dev);
    reduce_ = choose_reduce(cfg, dev);
    record_sum_ = choose_record_sum(cfg, dev, reduce_);
    if (!raster_variant_supported(dev, raster_, cfg.C))
        throw InputError(std::string("the ") + (raster_ == RasterVariant::Tile ? "tile" : "pixel") +
                         " rasterizer is not supported on " + dev.label() + " with " + std::to_string(cfg.C) +
                         " extra channels (docs/devices.md)");
    const std::string traj = "-DTRAJ_P=" + std::to_string(cfg.P) + " -DTRAJ_L=" + std::to_string(cfg.L) +
                             (cfg.nb_rot() < cfg.nb() ? " -DTRAJ_NB_ROT=" + std::to_string(cfg.nb_rot()) : "");
    const std::string ch = " -DCHANNELS=" + std::to_string(cfg.C);
    const std::string red = std::string(" -DGRAD_ATOMIC=") + (reduce_ == GradReduce::Atomic ? "1" : "0") +
                            (cfg.depth_detached ? " -DDEPTH_DETACHED=1" : "");
    // CPU devices (the tile variant) project eight Gaussians a work-item in SIMD lanes (splat/project_lanes.cl).
    project_lanes_ = raster_ == RasterVariant::Tile ? kProjectLanes : 1;
    k_project_ = project_lanes_ > 1 ? rt.kernel("splat/project_lanes.cl", "project_forward_lanes", traj)
                                    : rt.kernel("splat/project.cl", "project_forward", traj);
    project_bwd_opts_ = traj + ch + red + (cfg.coef_grads ? "" : " -DCOEF_GRADS=0") +
                        (record_sum_ == RecordSum::Apart ? " -DRECORDS_SUMMED=1" : "");
    k_gather_counts_ = rt.kernel("splat/intersect.cl", "gather_tile_counts");
    k_emit_ = rt.kernel("splat/intersect.cl", "emit_intersections");
    k_ranges_ = rt.kernel("splat/intersect.cl", "tile_ranges");
    if (raster_ == RasterVariant::Tile) {
        k_pack_splats_ = rt.kernel("splat/intersect.cl", "pack_splats", ch);
        k_gather_entries_ = rt.kernel("splat/intersect.cl", "gather_entries");
        // Row segments of 16 lanes where the device's SIMD is that wide (AVX-512), else 8 (splat/lanes.h).
        const int lw = cfg.tile_lanes > 0 ? cfg.tile_lanes : dev.preferred_float_width >= 16 ? 16 : 8;
        const std::string lanes = " -DLW=" + std::to_string(lw);
        k_fwd_ = rt.kernel("splat/rasterize_fwd_tile.cl", "rasterize_forward_tile", ch + lanes);
        raster_opts_ = ch + red + lanes;
    } else {
        k_fwd_ = rt.kernel("splat/rasterize_fwd.cl", "rasterize_forward", ch);
        raster_opts_ = ch + red + " -DBWD_BATCH=" + std::to_string(bwd_batch_);
    }
    if (cfg.record_groups < 0 || cfg.record_groups > 4) throw InputError("record groups must be in 0..4");
    if (cfg.attached_count < 0 || cfg.attached_count > kMaxAttached || cfg.attached_first < 0 ||
        cfg.attached_first + cfg.attached_count > cfg.C)
        throw InputError("attached extra channels [" + std::to_string(cfg.attached_first) + ", " +
                         std::to_string(cfg.attached_first + cfg.attached_count) + ") must lie in the " +
                         std::to_string(cfg.C) + " extra channels, at most " + std::to_string(kMaxAttached));
    if (cfg.record_groups > 1 && cfg.C < cfg.record_groups)
        throw InputError("record groups: " + std::to_string(cfg.record_groups) + " groups need as many extra channels");
    build_record_kernels(reduce_ == GradReduce::Records && cfg.record_groups > 0 ? cfg.record_groups : 1);

    const size_t hw = (size_t)cfg.width * cfg.height;
    color_ = rt.alloc<float>(3 * hw, "render.color");
    depth_ = rt.alloc<float>(hw, "render.depth");
    alpha_ = rt.alloc<float>(hw, "render.alpha");
    extras_ = rt.alloc<float>((size_t)cfg.C * hw, "render.extras");
    T_ = rt.alloc<float>(hw, "render.T");
    ncontrib_ = rt.alloc<uint32_t>(hw, "render.n_contrib");
    ranges_ = rt.alloc<uint32_t>((size_t)tiles_x_ * tiles_y_ * 2, "tile_ranges");
    basis_ = rt.alloc<float>((size_t)std::max(cfg.nb(), 1), "trajectory_basis");
}

void SplatEngine::launch_raster(const Kernel& k) {
    if (raster_ == RasterVariant::Tile)
        rt_.launch(k, Range((size_t)tiles_x_, (size_t)tiles_y_), Range(1, 1));
    else
        rt_.launch(k, Range((size_t)tiles_x_ * VGR_TILE_SIZE, (size_t)tiles_y_ * VGR_TILE_SIZE),
                   Range(VGR_TILE_SIZE, VGR_TILE_SIZE));
}

void SplatEngine::ensure_gaussians(size_t n) {
    if (n <= cap_n_) return;
    size_t cap = std::max<size_t>(n, cap_n_ + cap_n_ / 2);
    {  // The engine's widest per-Gaussian buffer must fit one allocation.
        size_t row = 4 * (size_t)std::max(4, VGR_REC_EXTRAS + cfg_.C);  // the accumulators or record sums
        if (raster_ == RasterVariant::Tile) row = std::max(row, 4 * kEntryFloats);
        const unsigned long long limit = rt_.device().max_alloc_bytes;
        cap = fit_allocation(cap, n, row, limit, [&](const std::string& mib) {
            return "the render's " + std::to_string(n) + " Gaussians need " + std::to_string(row) + "-byte rows per Gaussian (" +
                   mib + " MiB), past the largest allocation of " + rt_.device().label() + " (" +
                   std::to_string(limit >> 20) + " MiB): use fewer Gaussians (--max-gaussians)";
        });
    }
    uv_ = rt_.alloc<float>(cap * 2, "proj.uv");
    pdepth_ = rt_.alloc<float>(cap, "proj.depth");
    conic_ = rt_.alloc<float>(cap * 3, "proj.conic");
    opacity_ = rt_.alloc<float>(cap, "proj.opacity");
    extent_ = rt_.alloc<float>(cap * 2, "proj.extent");
    if (raster_ == RasterVariant::Tile) {
        splat_rows_ = Buffer<float>();
        splat_rows_ = rt_.alloc<float>(cap * kEntryFloats, "proj.rows");
    }
    mu_tau_ = rt_.alloc<float>(cap * 3, "proj.mu");
    q_tau_ = rt_.alloc<float>(cap * 4, "proj.q");
    rect_ = rt_.alloc<int32_t>(cap * 4, "proj.rect");
    ntiles_ = rt_.alloc<uint32_t>(cap, "proj.ntiles");
    tile_mask_ = rt_.alloc<uint32_t>(cap, "proj.tile_mask");
    depth_key_ = rt_.alloc<uint32_t>(cap, "proj.depth_key");
    depth_order_ = rt_.alloc<uint32_t>(cap, "proj.depth_order");
    key_tmp_ = rt_.alloc<uint32_t>(cap, "sort.key_tmp");
    val_tmp_ = rt_.alloc<uint32_t>(cap, "sort.val_tmp");
    counts_ = rt_.alloc<uint32_t>(cap, "isect.counts");
    if (reduce_ == GradReduce::Atomic)
        records_ = rt_.alloc<float>(cap * (size_t)(VGR_REC_EXTRAS + cfg_.C), "grad.accumulators");
    if (record_sum_ == RecordSum::Apart)
        record_sums_ = rt_.alloc<float>(cap * (size_t)(VGR_REC_EXTRAS + cfg_.C), "grad.record_sums");
    offsets_ = rt_.alloc<uint32_t>(cap, "isect.offsets");
    gauss_offset_ = rt_.alloc<uint32_t>(cap, "isect.gauss_offset");
    cap_n_ = cap;
}

void SplatEngine::build_record_kernels(int groups) {
    groups_ = groups;
    group_channels_ = groups > 1 ? (cfg_.C + groups - 1) / groups : cfg_.C;
    std::string rec = groups > 1 ? " -DREC_GROUPS=" + std::to_string(groups) + " -DREC_CG=" + std::to_string(group_channels_)
                                 : std::string();
    if (cfg_.attached_count > 0)
        rec += " -DATT0=" + std::to_string(cfg_.attached_first) + " -DNATT=" + std::to_string(cfg_.attached_count);
    if (raster_ == RasterVariant::Tile) k_bwd_ = rt_.kernel("splat/rasterize_bwd_tile.cl", "rasterize_backward_tile", raster_opts_ + rec);
    else k_bwd_ = rt_.kernel("splat/rasterize_bwd.cl", "rasterize_backward", raster_opts_ + rec);
    k_project_bwd_ = project_lanes_ > 1
                         ? rt_.kernel("splat/project_bwd_lanes.cl", "project_backward_lanes", project_bwd_opts_ + rec)
                         : rt_.kernel("splat/project_bwd.cl", "project_backward", project_bwd_opts_ + rec);
    if (record_sum_ == RecordSum::Apart)
        k_sum_records_ = rt_.kernel("splat/sum_records.cl", "sum_records",
                                    " -DCHANNELS=" + std::to_string(cfg_.C) + " -DROWS=" + std::to_string(kSumRows) + rec);
}

int SplatEngine::groups_for(size_t cap) const {
    const unsigned long long limit = rt_.device().max_alloc_bytes;
    auto fits = [&](int g) {
        const size_t cg = g > 1 ? (size_t)(cfg_.C + g - 1) / g : (size_t)cfg_.C;
        return limit == 0 || (unsigned long long)cap * 4 * (VGR_REC_EXTRAS + cg) <= limit;
    };
    if (cfg_.record_groups > 0) return fits(cfg_.record_groups) ? cfg_.record_groups : 0;
    for (int g = 1; g <= std::min(4, std::max(cfg_.C, 1)); ++g)
        if (fits(g)) return g;
    return 0;
}

void SplatEngine::ensure_intersections(size_t m) {
    if (m <= cap_m_) return;
    size_t cap = std::max<size_t>(std::max<size_t>(m, 1024), cap_m_ + cap_m_ / 2);
    // The largest buffers of a render: the backward's gradient records, 10 + C floats per intersection,
    // split by channel groups into up to 4 buffers when one would pass the device's largest allocation.
    // Checked before anything is allocated, with what to change (the headroom is dropped first).
    int groups = 1;
    if (reduce_ == GradReduce::Records) {
        groups = groups_for(cap);
        if (groups == 0 && groups_for(m) > 0) {  // without the headroom
            groups = groups_for(m);
            const size_t cg = groups > 1 ? (size_t)(cfg_.C + groups - 1) / groups : (size_t)cfg_.C;
            cap = (size_t)(rt_.device().max_alloc_bytes / (4 * (VGR_REC_EXTRAS + cg)));
        }
        if (groups == 0) {
            const size_t row = 4 * (size_t)(VGR_REC_EXTRAS + cfg_.C);
            throw LaunchError("the render needs " + std::to_string(m) + " Gaussian-tile intersections, whose gradient records (" +
                              std::to_string((m * row) >> 20) + " MiB, " + std::to_string(VGR_REC_EXTRAS + cfg_.C) +
                              " floats each, in at most " + std::to_string(cfg_.record_groups > 0 ? cfg_.record_groups : 4) +
                              " buffers) exceed the largest allocation of " + rt_.device().label() + " (" +
                              std::to_string(rt_.device().max_alloc_bytes >> 20) + " MiB): use a smaller size, fewer Gaussians "
                              "(--max-gaussians) or fewer attribute channels (--no-features)");
        }
    }
    if (raster_ == RasterVariant::Tile) {  // the tile rasterizers' entry rows, 64 bytes each
        const unsigned long long limit = rt_.device().max_alloc_bytes;
        cap = fit_allocation(cap, m, 4ull * kEntryFloats, limit, [&](const std::string& mib) {
            return "the render needs " + std::to_string(m) + " Gaussian-tile intersections, whose entry rows (" + mib +
                   " MiB) exceed the largest allocation of " + rt_.device().label() + " (" + std::to_string(limit >> 20) +
                   " MiB): use a smaller size or fewer Gaussians (--max-gaussians)";
        });
    }
    if (cap > 0xFFFFFFFFull)
        throw LaunchError("the render needs " + std::to_string(m) + " intersections, past the 32-bit indices of the "
                          "engine: use a smaller size or fewer Gaussians");
    isect_tile_ = rt_.alloc<uint32_t>(cap, "isect.tile");
    isect_k_ = rt_.alloc<uint32_t>(cap, "isect.k");
    isect_gid_ = rt_.alloc<uint32_t>(cap, "isect.gid");
    isect_tile_tmp_ = rt_.alloc<uint32_t>(cap, "isect.tile_tmp");
    isect_k_tmp_ = rt_.alloc<uint32_t>(cap, "isect.k_tmp");
    if (raster_ == RasterVariant::Tile) {
        entries_ = Buffer<float>();
        entries_ = rt_.alloc<float>(cap * kEntryFloats, "isect.entries");
    }
    if (reduce_ == GradReduce::Records) {
        if (groups != groups_) build_record_kernels(groups);
        records_ = Buffer<float>();
        for (auto& b : records_g_) b = Buffer<float>();
        records_ = rt_.alloc<float>(cap * (size_t)(VGR_REC_EXTRAS + std::min(cfg_.C, group_channels_)), "isect.records");
        for (int q = 1; q < groups_; ++q)
            records_g_[q - 1] = rt_.alloc<float>(cap * (size_t)group_channels_, "isect.records." + std::to_string(q));
    }
    cap_m_ = cap;
}

void SplatEngine::forward(const GaussianBuffers& g, const SplatCamera& cam, float tau) {
    if (cfg_.nb() > 0) {
        const auto b = trajectory_basis(cfg_.P, cfg_.L, tau);
        rt_.write(basis_, std::vector<float>(b.begin(), b.end()));
    }
    render(g, cam, tau);
}

void SplatEngine::forward(const GaussianBuffers& g, const SplatCamera& cam, float tau, const Buffer<float>& basis) {
    if (cfg_.nb() > 0) rt_.copy(basis, basis_, (size_t)cfg_.nb());
    render(g, cam, tau);
}

void SplatEngine::render(const GaussianBuffers& g, const SplatCamera& cam, float tau) {
    const size_t n = g.count;
    const size_t nb = (size_t)cfg_.nb();
    auto need = [&](const Buffer<float>& b, size_t per) {
        if (b.size() < n * per)
            throw LaunchError("splat forward: parameter '" + b.name() + "' holds " + std::to_string(b.size()) +
                              " values, " + std::to_string(n * per) + " needed for " + std::to_string(n) + " Gaussians");
    };
    need(g.means, 3);
    need(g.quats, 4);
    need(g.log_scales, 3);
    need(g.opacity_logits, 1);
    need(g.colors, 3);
    need(g.pos_coefs, nb * 3);
    need(g.rot_coefs, (size_t)cfg_.nb_rot() * 4);
    need(g.extras, (size_t)cfg_.C);
    ensure_gaussians(std::max<size_t>(n, 1));
    n_ = n;
    tau_ = tau;
    cam_ = cam;
    const uint32_t nn = (uint32_t)n;
    const cl_float16 view = view_arg(cam);
    const cl_float4 bg = bg_arg(cam);
    k_project_.args(nn, cfg_.width, cfg_.height, view, g.means, g.quats, g.log_scales, g.opacity_logits,
                    g.pos_coefs, g.rot_coefs, basis_, uv_, pdepth_, conic_, opacity_, rect_, extent_, ntiles_, tile_mask_, depth_key_, depth_order_,
                    mu_tau_, q_tau_);
    const size_t project_items = (std::max<size_t>(n, 1) + project_lanes_ - 1) / project_lanes_;
    rt_.launch(k_project_, Range(round_up(project_items, small_wg_)), Range(small_wg_));
    sort_.sort_pairs(depth_key_, depth_order_, key_tmp_, val_tmp_, n, 32);

    k_gather_counts_.args(nn, depth_order_, ntiles_, counts_);
    rt_.launch(k_gather_counts_, Range(round_up(std::max<size_t>(n, 1), small_wg_)), Range(small_wg_));
    // Intersection count: exact (one 4-byte read) when the Gaussian count changed or nothing is known yet;
    // otherwise the buffers keep their capacity and the count comes back with a non-blocking read that the
    // next render checks (growing the capacity when it overflowed). No per-render synchronisation then.
    const size_t tiles = (size_t)tiles_x_ * tiles_y_;
    collect_pending_count();
    size_t M = 0;
    if (n == 0) {
        m_ = 0;
        m_known_ = true;
    } else if (sync_next_ || n != last_n_ || cap_m_ == 0) {
        m_ = sort_.scan(counts_, offsets_, n, true);
        m_known_ = true;
        // Headroom: later renders (other frames, moving Gaussians) may need more entries than this one.
        ensure_intersections(m_ + m_ / 2);
        M = m_;
    } else {
        sort_.scan(counts_, offsets_, n, false);
        cl_event ev = nullptr;
        check_cl(clEnqueueReadBuffer(rt_.queue(), sort_.total().mem(), CL_FALSE, 0, sizeof(uint32_t), &pending_total_,
                                     0, nullptr, &ev),
                 "clEnqueueReadBuffer(intersection count)", rt_.device().label());
        pending_event_ = Handle<cl_event>(ev);
        m_known_ = false;
        M = cap_m_;
        rt_.fill(isect_tile_, (uint32_t)tiles, M);  // unused entries sort last and belong to no tile
    }
    last_n_ = n;
    sync_next_ = false;
    m_used_ = M;

    k_emit_.args(nn, tiles_x_, (uint32_t)cap_m_, depth_order_, offsets_, rect_, tile_mask_, uv_, conic_, opacity_, isect_tile_, isect_k_, isect_gid_,
                 gauss_offset_);
    rt_.launch(k_emit_, Range(round_up(std::max<size_t>(n, 1), small_wg_)), Range(small_wg_));
    sort_.sort_pairs(isect_tile_, isect_k_, isect_tile_tmp_, isect_k_tmp_, M, bits_for(tiles + 1));

    rt_.fill(ranges_, 0u);
    k_ranges_.args((uint32_t)M, (uint32_t)tiles, isect_tile_, ranges_);
    rt_.launch(k_ranges_, Range(round_up(std::max<size_t>(M, 1), small_wg_)), Range(small_wg_));

    if (raster_ == RasterVariant::Tile) {
        k_pack_splats_.args(nn, uv_, extent_, conic_, opacity_, g.colors, pdepth_, g.extras, splat_rows_);
        rt_.launch(k_pack_splats_, Range(round_up(std::max<size_t>(n, 1), small_wg_)), Range(small_wg_));
        k_gather_entries_.args((uint32_t)M, (uint32_t)tiles, isect_tile_, isect_k_, isect_gid_, splat_rows_, entries_);
        rt_.launch(k_gather_entries_, Range(round_up(std::max<size_t>(M, 1), small_wg_)), Range(small_wg_));
        k_fwd_.args(cfg_.width, cfg_.height, tiles_x_, bg, ranges_, entries_, g.extras, color_, depth_, alpha_, extras_, T_,
                    ncontrib_);
    } else
        k_fwd_.args(cfg_.width, cfg_.height, tiles_x_, bg, ranges_, isect_k_, isect_gid_, uv_, pdepth_, conic_,
                    opacity_, g.colors, g.extras, color_, depth_, alpha_, extras_, T_, ncontrib_);
    launch_raster(k_fwd_);
}

void SplatEngine::point_weights(const Buffer<float>& points, size_t nq, int K, Buffer<uint32_t>& ids,
                                Buffer<float>& weights, Buffer<uint32_t>& counts) {
    if (K < 1) throw LaunchError("point_weights: K must be >= 1");
    auto need = [&](const std::string& name, size_t have, size_t want) {
        if (have < want)
            throw LaunchError("point_weights: '" + name + "' holds " + std::to_string(have) + " values, " +
                              std::to_string(want) + " needed");
    };
    need(points.name(), points.size(), 2 * nq);
    need(ids.name(), ids.size(), nq * (size_t)K);
    need(weights.name(), weights.size(), nq * (size_t)K);
    need(counts.name(), counts.size(), nq);
    if (nq == 0) return;
    if (!k_weights_.get()) k_weights_ = rt_.kernel("splat/weights.cl", "point_weights");
    k_weights_.args((uint32_t)nq, cfg_.width, cfg_.height, tiles_x_, K, points, ranges_, isect_k_, isect_gid_, uv_, conic_,
                    opacity_, ids, weights, counts);
    rt_.launch(k_weights_, Range(round_up(nq, small_wg_)), Range(small_wg_));
}

void SplatEngine::backward(const GaussianBuffers& g, const RenderGrads& up, GaussianBuffers& grads,
                           Buffer<float>& grad2d_norm, bool accumulate) {
    const size_t n = n_, nb = (size_t)cfg_.nb(), hw = (size_t)cfg_.width * cfg_.height;
    if (g.count != n) throw LaunchError("splat backward: parameters changed size since the forward");
    auto need = [&](const std::string& name, size_t have, size_t want) {
        if (have < want)
            throw LaunchError("splat backward: '" + name + "' holds " + std::to_string(have) + " values, " +
                              std::to_string(want) + " needed");
    };
    need(up.color.name(), up.color.size(), 3 * hw);
    need(up.depth.name(), up.depth.size(), hw);
    need(up.alpha.name(), up.alpha.size(), hw);
    need(up.extras.name(), up.extras.size(), (size_t)cfg_.C * hw);
    need(grads.means.name(), grads.means.size(), 3 * n);
    need(grads.quats.name(), grads.quats.size(), 4 * n);
    need(grads.log_scales.name(), grads.log_scales.size(), 3 * n);
    need(grads.opacity_logits.name(), grads.opacity_logits.size(), n);
    need(grads.colors.name(), grads.colors.size(), 3 * n);
    if (cfg_.coef_grads) {
        need(grads.pos_coefs.name(), grads.pos_coefs.size(), nb * 3 * n);
        need(grads.rot_coefs.name(), grads.rot_coefs.size(), (size_t)cfg_.nb_rot() * 4 * n);
    }
    need(grads.extras.name(), grads.extras.size(), (size_t)cfg_.C * n);
    need(grad2d_norm.name(), grad2d_norm.size(), n);
    const cl_float16 view = view_arg(cam_);

    if (reduce_ == GradReduce::Atomic) rt_.fill(records_, 0.0f, n * (size_t)(VGR_REC_EXTRAS + cfg_.C));
    // The buffers of record groups 1..3 (group 0's where a group is not in use: never touched then).
    auto rec = [&](int q) -> const Buffer<float>& { return q + 1 < groups_ ? records_g_[q] : records_; };
    if (raster_ == RasterVariant::Tile)
        k_bwd_.args(cfg_.width, cfg_.height, tiles_x_, ranges_, isect_k_, entries_, g.extras, color_, depth_, T_, ncontrib_, extras_, up.color, up.depth, up.alpha,
                    up.extras, records_, rec(0), rec(1), rec(2));
    else
        k_bwd_.args(cfg_.width, cfg_.height, tiles_x_, ranges_, isect_k_, isect_gid_, uv_, pdepth_, conic_,
                    opacity_, g.colors, g.extras, color_, depth_, T_, ncontrib_, extras_, up.color, up.depth, up.alpha,
                    up.extras, records_, rec(0), rec(1), rec(2));
    launch_raster(k_bwd_);
    if (record_sum_ == RecordSum::Apart) {
        k_sum_records_.args((uint32_t)n, (uint32_t)cap_m_, ntiles_, gauss_offset_, records_, rec(0), rec(1), rec(2), record_sums_);
        rt_.launch(k_sum_records_, Range((std::max<size_t>(n, 1) + kSumRows - 1) / kSumRows), Range(1));
    }
    const Buffer<float>& sums = record_sum_ == RecordSum::Apart ? record_sums_ : records_;
    k_project_bwd_.args((uint32_t)n, cfg_.width, cfg_.height, (uint32_t)cap_m_, view, (int)(accumulate ? 1 : 0), q_tau_,
                        g.log_scales, g.opacity_logits, basis_, ntiles_, gauss_offset_, sums,
                        rec(0), rec(1), rec(2), grads.means, grads.quats, grads.log_scales, grads.opacity_logits, grads.colors,
                        cfg_.coef_grads ? grads.pos_coefs : grads.means, cfg_.coef_grads ? grads.rot_coefs : grads.quats,
                        grads.extras, grad2d_norm);
    const size_t items = (std::max<size_t>(n, 1) + project_lanes_ - 1) / project_lanes_;
    rt_.launch(k_project_bwd_, Range(round_up(items, small_wg_)), Range(small_wg_));
}

void SplatEngine::collect_pending_count() {
    if (!pending_event_) return;
    cl_event ev = pending_event_.get();
    check_cl(clWaitForEvents(1, &ev), "clWaitForEvents(intersection count)", rt_.device().label());
    pending_event_ = Handle<cl_event>();
    if (!m_known_) {
        m_ = pending_total_;
        m_known_ = true;
    }
    if (pending_total_ > cap_m_) ++overflows_;  // that render dropped the entries past the capacity
    // Grow before the count comes near the capacity, so that overflows stay rare: a render only overflows
    // when its count jumps by more than a quarter over the last one seen.
    if (pending_total_ > cap_m_ - cap_m_ / 5) ensure_intersections(pending_total_ + pending_total_ / 2);
}

size_t SplatEngine::intersections() {
    if (!m_known_) collect_pending_count();
    return m_;
}

std::vector<std::vector<uint32_t>> SplatEngine::tile_lists() {
    const size_t tiles = (size_t)tiles_x_ * tiles_y_;
    std::vector<std::vector<uint32_t>> out(tiles);
    if (m_used_ == 0) return out;
    const auto ranges = rt_.read(ranges_);
    const auto ks = rt_.read(isect_k_, m_used_);
    const auto gid = rt_.read(isect_gid_, m_used_);
    for (size_t t = 0; t < tiles; ++t)
        for (uint32_t p = ranges[2 * t]; p < ranges[2 * t + 1]; ++p) out[t].push_back(gid[ks[p]]);
    return out;
}

long long SplatEngine::scratch_bytes() const {
    long long b = 0;
    auto add = [&](const auto& buf) { b += (long long)buf.bytes(); };
    add(uv_), add(pdepth_), add(conic_), add(opacity_), add(extent_), add(mu_tau_), add(q_tau_), add(rect_), add(ntiles_), add(depth_key_), add(depth_order_);
    add(key_tmp_), add(val_tmp_), add(counts_), add(offsets_), add(gauss_offset_);
    add(tile_mask_), add(isect_tile_), add(isect_k_), add(isect_gid_), add(entries_), add(splat_rows_), add(isect_tile_tmp_), add(isect_k_tmp_), add(records_), add(record_sums_);
    for (const auto& r : records_g_) add(r);
    add(ranges_);
    add(color_), add(depth_), add(alpha_), add(extras_), add(T_), add(ncontrib_);
    return b;
}

}  // namespace vgr
