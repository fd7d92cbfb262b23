// Owns: the host side of the Adam step (bias corrections, checks, launches of kernels/optim/adam_rows.cl and
// adam_traj.cl) and the exponential learning-rate schedule.
#include "train/adam.hpp"

#include <algorithm>
#include <cmath>

namespace vgr {
namespace {

bool choose_rows(AdamLayout layout, const DeviceInfo& d) {
    if (layout != AdamLayout::Auto) return layout == AdamLayout::Rows;
    if (const int c = env_choice("VGR_ADAM", "value", "rows"); c >= 0) return c == 1;
    // rusticl keeps the per-value form, as it keeps the GPU-style rasterizer: CI runs that form too.
    return d.type == "cpu" && d.implementation() != "rusticl";
}

// The rates with the bias corrections c1 = 1 - beta1^t, c2 = 1 - beta2^t folded in, made here in double once
// a launch: step = lr / c1 and inv_sc2 = 1 / sqrt(c2) (kernels/optim/adam_update.h).
struct FoldedRates {
    float step_a, step_b, inv_sc2;
};
FoldedRates fold_rates(float lr_a, float lr_b, const AdamParams& p, int t) {
    const double c1 = 1.0 - std::pow((double)p.beta1, t), c2 = 1.0 - std::pow((double)p.beta2, t);
    return {(float)((double)lr_a / c1), (float)((double)lr_b / c1), (float)(1.0 / std::sqrt(c2))};
}

}  // namespace

Adam::Adam(Runtime& rt, AdamParams params) : rt_(rt), params_(params) {
    if (!(params.beta1 >= 0 && params.beta1 < 1) || !(params.beta2 >= 0 && params.beta2 < 1) || !(params.eps >= 0))
        throw InputError("Adam: beta1, beta2 must lie in [0, 1) and eps be >= 0");
    rows_ = choose_rows(params_.layout, rt.device());
    k_ = rows_ ? rt.kernel("optim/adam_rows.cl", "adam_rows_blocks", "-DBLK=" + std::to_string(kBlock) + "u")
               : rt.kernel("optim/adam_rows.cl", "adam_rows");
    wg_ = std::min<size_t>({64, k_.max_work_group(), rt.device().max_work_group_size});
    wg_ = std::max<size_t>(wg_, 1);
    flags_ = rt.alloc<float>(3 * kFlagSlots, "adam.flags");
    clear_flags();
}

void Adam::clear_flags() { rt_.fill(flags_, 0.f); }

void Adam::step(Buffer<float>& p, const Buffer<float>& g, Buffer<float>& m, Buffer<float>& v, size_t n, float lr,
                int t, int slot) {
    step_rows(p, g, m, v, n, 1, 1, lr, lr, t, slot);
}

void Adam::step_rows(Buffer<float>& p, const Buffer<float>& g, Buffer<float>& m, Buffer<float>& v, size_t n,
                     int width, int split, float lr_a, float lr_b, int t, int slot) {
    if (slot >= kFlagSlots) throw LaunchError("Adam: flag slot " + std::to_string(slot) + " out of range");
    if (width < 1) throw InputError("Adam: row width must be >= 1");
    if (t < 1) throw InputError("Adam: step " + std::to_string(t) + " (steps count from 1)");
    if (n > 0xFFFFFFFFull) throw InputError("Adam: " + std::to_string(n) + " values exceed 2^32");
    for (const auto* b : {&p, &m, &v})
        if (b->size() < n)
            throw LaunchError("Adam: buffer '" + b->name() + "' holds " + std::to_string(b->size()) + " values, " +
                              std::to_string(n) + " needed");
    if (g.size() < n)
        throw LaunchError("Adam: buffer '" + g.name() + "' holds " + std::to_string(g.size()) + " values, " +
                          std::to_string(n) + " needed");
    if (n == 0) return;
    const FoldedRates f = fold_rates(lr_a, lr_b, params_, t);
    k_.args((uint32_t)n, width, split, f.step_a, f.step_b, params_.beta1, params_.beta2, params_.eps, f.inv_sc2, p, g, m, v,
            slot < 0 ? -1 : slot, (float)t, flags_);
    if (rows_) rt_.launch(k_, Range((n + kBlock - 1) / kBlock), Range(1));
    else rt_.launch(k_, Range(round_up(n, wg_)), Range(wg_));
}

std::pair<Kernel*, Kernel*> Adam::traj_kernels(const TrajGrad& g) {
    const std::string opts = "-DNB=" + std::to_string(g.nb) + "u -DCOMPS=" + std::to_string(g.comps) +
                             "u -DUSE_B=" + (g.gb ? "1" : "0") + " -DUSE_S=" + (g.gs ? "1" : "0") +
                             " -DRB=" + std::to_string(kRowsPerItem) + "u -DSEL=" + (params_.selective ? "1" : "0");
    auto it = k_traj_.find(opts);
    if (it == k_traj_.end()) {
        Kernel a = rt_.kernel("optim/adam_traj.cl", rows_ ? "adam_traj_rows" : "adam_traj", opts);
        Kernel e = rt_.kernel("optim/adam_traj.cl", "traj_grad_expand", opts);
        it = k_traj_.emplace(opts, std::make_pair(std::move(a), std::move(e))).first;
    }
    return {&it->second.first, &it->second.second};
}

size_t Adam::check_traj(const TrajGrad& g, size_t rows) const {
    if (!g.ga || !g.wa || (g.gb && !g.wb)) throw LaunchError("Adam: a compact gradient needs ga and wa (and wb with gb)");
    if (g.nb < 1 || g.comps < 1) throw InputError("Adam: a compact gradient needs nb, comps >= 1");
    const size_t n = rows * (size_t)g.nb * (size_t)g.comps;
    if (n > 0xFFFFFFFFull) throw InputError("Adam: " + std::to_string(n) + " values exceed 2^32");
    auto need = [](const Buffer<float>& b, size_t want) {
        if (b.size() < want)
            throw LaunchError("Adam: buffer '" + b.name() + "' holds " + std::to_string(b.size()) + " values, " +
                              std::to_string(want) + " needed");
    };
    need(*g.ga, rows * (size_t)g.comps);
    need(*g.wa, (size_t)g.nb);
    if (g.gb) {
        need(*g.gb, rows * (size_t)g.comps);
        need(*g.wb, (size_t)g.nb);
    }
    if (g.gs) need(*g.gs, n);
    return n;
}

void Adam::step_traj(Buffer<float>& p, const TrajGrad& g, Buffer<float>& m, Buffer<float>& v, size_t rows, int split,
                     float lr_a, float lr_b, int t, int slot) {
    if (slot >= kFlagSlots) throw LaunchError("Adam: flag slot " + std::to_string(slot) + " out of range");
    if (t < 1) throw InputError("Adam: step " + std::to_string(t) + " (steps count from 1)");
    const size_t n = check_traj(g, rows);
    for (const auto* b : {&p, &m, &v})
        if (b->size() < n)
            throw LaunchError("Adam: buffer '" + b->name() + "' holds " + std::to_string(b->size()) + " values, " +
                              std::to_string(n) + " needed");
    if (n == 0) return;
    const FoldedRates f = fold_rates(lr_a, lr_b, params_, t);
    // Unused inputs get a valid buffer that is never read.
    Kernel& k = *traj_kernels(g).first;
    if (rows_) {
        k.args((uint32_t)rows, split, f.step_a, f.step_b, params_.beta1, params_.beta2, params_.eps, f.inv_sc2, p, *g.ga,
               g.gb ? *g.gb : *g.ga, *g.wa, g.wb ? *g.wb : *g.wa, g.gs ? *g.gs : *g.ga, m, v, slot < 0 ? -1 : slot,
               (float)t, flags_);
        rt_.launch(k, Range((rows + kRowsPerItem - 1) / kRowsPerItem), Range(1));
        return;
    }
    k.args((uint32_t)n, split, f.step_a, f.step_b, params_.beta1, params_.beta2, params_.eps, f.inv_sc2, p, *g.ga,
           g.gb ? *g.gb : *g.ga, *g.wa, g.wb ? *g.wb : *g.wa, g.gs ? *g.gs : *g.ga, m, v, slot < 0 ? -1 : slot,
           (float)t, flags_);
    const size_t wg = std::max<size_t>(1, std::min(wg_, k.max_work_group()));
    rt_.launch(k, Range(round_up(n, wg)), Range(wg));
}

void Adam::expand(const TrajGrad& g, size_t rows, Buffer<float>& out) {
    const size_t n = check_traj(g, rows);
    if (out.size() < n)
        throw LaunchError("Adam: buffer '" + out.name() + "' holds " + std::to_string(out.size()) + " values, " +
                          std::to_string(n) + " needed");
    if (n == 0) return;
    Kernel& k = *traj_kernels(g).second;
    k.args((uint32_t)n, *g.ga, g.gb ? *g.gb : *g.ga, *g.wa, g.wb ? *g.wb : *g.wa, g.gs ? *g.gs : *g.ga, out);
    const size_t wg = std::max<size_t>(1, std::min(wg_, k.max_work_group()));
    rt_.launch(k, Range(round_up(n, wg)), Range(wg));
}

void adam_step(Runtime& rt, Buffer<float>& p, const Buffer<float>& g, Buffer<float>& m, Buffer<float>& v, size_t n,
               float lr, int step, AdamParams params) {
    Adam(rt, params).step(p, g, m, v, n, lr, step);
}

double exponential_lr(double lr0, double lr1, long step, long max_steps) {
    if (step < 0 || (lr0 == 0.0 && lr1 == 0.0)) return 0.0;
    if (!(lr0 > 0) || !(lr1 > 0))
        throw InputError("exponential_lr: learning rates must both be > 0 (or both 0), got " + std::to_string(lr0) +
                         " and " + std::to_string(lr1));
    if (max_steps <= 0) return lr1;
    const double t = std::clamp((double)step / (double)max_steps, 0.0, 1.0);
    return std::exp(std::log(lr0) * (1.0 - t) + std::log(lr1) * t);
}

}  // namespace vgr
