// Owns: the trainer's optimiser step (Adam on a device parameter array, kernels/optim/adam_rows.cl) and the
// learning-rate schedule exponential_lr (3DGS's expon_lr without the delay).
#pragma once

#include <map>
#include <utility>

#include "host/runtime.hpp"

namespace vgr {

// How the update is laid out on the device (kernels/optim/adam_traj.cl, adam_rows.cl): one work-item per
// value (GPUs), or per block of rows or values with a loop inside (CPU devices, where the per-value form
// gathers and its guard's branches stop the vectoriser). Auto: $VGR_ADAM ("value" or "rows"), else rows on
// CPU devices but rusticl's, value elsewhere. Both give the same values.
enum class AdamLayout { Auto, Value, Rows };

struct AdamParams {
    float beta1 = 0.9f;
    float beta2 = 0.999f;
    float eps = 1e-15f;  // METHOD.md
    AdamLayout layout = AdamLayout::Auto;
    // step_traj: a row whose compact gradient is zero in every component (no gs) keeps its values and
    // moments (kernels/optim/adam_traj.cl, SEL).
    bool selective = false;
};

// Adam's first and second moments of one parameter array (the shape of the parameters).
struct AdamMoments {
    Buffer<float> m, v;
};

// A gradient in the compact form a training step leaves for the trajectory groups
// (kernels/optim/adam_traj.cl): element (r, j, d) of [rows, nb, comps] is
// wa[j] ga[r, d] + wb[j] gb[r, d] (with gb) + gs[r, j, d] (with gs). The coefficients of positions: ga, gb the
// gradients on the position at t1 and t2, wa, wb the bases there; the means: nb = 1 and weights 1.
struct TrajGrad {
    const Buffer<float>* ga = nullptr;  // [rows, comps]
    const Buffer<float>* gb = nullptr;  // [rows, comps] or none
    const Buffer<float>* wa = nullptr;  // [nb]
    const Buffer<float>* wb = nullptr;  // [nb] (with gb)
    const Buffer<float>* gs = nullptr;  // [rows, nb, comps] or none
    int nb = 1, comps = 3;
};

// Holds the kernel; step() is what the trainer calls for each parameter group every step.
class Adam {
public:
    explicit Adam(Runtime& rt, AdamParams params = {});
    // p[0..n) -= lr * mhat / (sqrt(vhat) + eps) after m, v [n] take g [n]; step t >= 1 (bias corrections
    // 1 - beta^t in double on the host). In place, nothing read back.
    // The same with two learning rates: in rows of `width` values, columns [0, split) take lr_a, the rest
    // lr_b (trajectory coefficients: polynomial terms, then Fourier terms).
    // With slot in [0, kFlagSlots): the numerical guard's flags()[3 slot + k] take the first step t at which a
    // value before the update (k = 0), a gradient (1) or an updated value (2) was not finite.
    void step_rows(Buffer<float>& p, const Buffer<float>& g, Buffer<float>& m, Buffer<float>& v, size_t n, int width,
                   int split, float lr_a, float lr_b, int t, int slot = -1);
    void step(Buffer<float>& p, const Buffer<float>& g, Buffer<float>& m, Buffer<float>& v, size_t n, float lr,
              int t, int slot = -1);
    // The same for p [rows, nb, comps] with the gradient in compact form, formed inside the update (never
    // stored); basis index j < split takes lr_a, the rest lr_b.
    void step_traj(Buffer<float>& p, const TrajGrad& g, Buffer<float>& m, Buffer<float>& v, size_t rows, int split,
                   float lr_a, float lr_b, int t, int slot = -1);
    // out [rows, nb, comps] <- that gradient in full, as step_traj forms it (tests, FitState::gradients()).
    void expand(const TrajGrad& g, size_t rows, Buffer<float>& out);
    const AdamParams& params() const { return params_; }
    // The layout chosen for this device (never Auto).
    AdamLayout layout() const { return rows_ ? AdamLayout::Rows : AdamLayout::Value; }
    static constexpr int kFlagSlots = 16;
    // [3 kFlagSlots]: per slot, the first step since clear_flags() with a non-finite value before the update,
    // gradient, value after it (0: none).
    const Buffer<float>& flags() const { return flags_; }
    void clear_flags();

private:
    Runtime& rt_;
    AdamParams params_;
    // Checks g's buffers against rows and returns the number of floats, rows nb comps.
    size_t check_traj(const TrajGrad& g, size_t rows) const;
    // adam_traj and traj_grad_expand built for g's shape and inputs.
    std::pair<Kernel*, Kernel*> traj_kernels(const TrajGrad& g);
    Kernel k_;
    std::map<std::string, std::pair<Kernel, Kernel>> k_traj_;  // by build options
    size_t wg_;
    bool rows_ = false;                         // adam_traj_rows instead of adam_traj (AdamLayout::Rows)
    static constexpr size_t kRowsPerItem = 32;  // RB of adam_traj_rows
    static constexpr size_t kBlock = 256;       // BLK of adam_rows_blocks
    Buffer<float> flags_;
};

// One Adam step without keeping an Adam object (fetches the kernel from the runtime's program cache).
void adam_step(Runtime& rt, Buffer<float>& p, const Buffer<float>& g, Buffer<float>& m, Buffer<float>& v, size_t n,
               float lr, int step, AdamParams params = {});

// Log-linear interpolation from lr0 (step 0) to lr1 (step >= max_steps): exp((1-t) ln lr0 + t ln lr1),
// t = clamp(step / max_steps, 0, 1). 0 for step < 0 or lr0 = lr1 = 0; lr1 when max_steps <= 0.
// Throws InputError when only one of lr0, lr1 is <= 0.
double exponential_lr(double lr0, double lr1, long step, long max_steps);

}  // namespace vgr
