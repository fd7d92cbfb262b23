// Owns: FitState, everything of one fit that lives on the device — the parameters, their gradients and
// Adam moments, the uploaded targets, the render engine and every loss term — and one training step
// (render, losses and their gradients, densification statistics, Adam), split into the pieces tests call:
// the weighted loss of a step and its gradient at given frames, without changing the fit's state.
#pragma once

#include <map>
#include <memory>
#include <optional>
#include <random>
#include <utility>
#include <vector>

#include "host/runtime.hpp"
#include "model/model.hpp"
#include "train/adam.hpp"
#include "train/arap_term.hpp"
#include "train/attribute_loss.hpp"
#include "train/config.hpp"
#include "train/densify.hpp"
#include "train/depth_loss.hpp"
#include "train/flow_loss.hpp"
#include "train/gauss_flow_loss.hpp"
#include "train/gauss_mask_loss.hpp"
#include "train/order_loss.hpp"
#include "train/image_loss.hpp"
#include "train/loss_sums.hpp"
#include "train/smooth_term.hpp"
#include "train/targets.hpp"
#include "train/scene.hpp"
#include "vgr/splat.hpp"

namespace vgr {

// A step's second frame for first frame t1 of T (TrainConfig::pair_near): uniform over the clip, or on a share
// near_share of the calls within near_range frames of t1 (never t1 itself when T > 1). With near_share 0 it
// draws exactly as the uniform pairing always did (one rng() call), so fits without it keep their bits.
int pair_frame(int t1, int T, float near_share, int near_range, std::mt19937& rng);

// The weighted loss terms of one step (each term times its weight; ARAP's weight is inside its energy).
// A term that does not run on the step (switched off, no query points at t1, too few Gaussians) is 0.
struct StepLoss {
    double render = 0, depth = 0, flow = 0, gflow = 0, gmask = 0, label = 0, feature = 0, arap = 0, smooth = 0, order = 0;
    double total() const { return render + depth + flow + gflow + gmask + label + feature + arap + smooth + order; }
};

class FitState {
public:
    FitState(Runtime& rt, const Scene& s, const TrainConfig& cfg, const HostModel& init);

    // Replaces the parameters (Adam moments and densification statistics start at zero).
    void set_model(const HostModel& m);

    // One training step (it counts from 0): t1 from the shuffled frame order (reshuffled every T steps), t2
    // drawn, the ARAP neighbours rebuilt when due, the step's gradient (gradient()), the densification
    // statistics, Adam.
    void step(int it, std::mt19937& rng, std::vector<int>& order);

    // The pieces of a step, for tests. The weighted loss terms of the step at frames t1, t2 with the current
    // parameters and ARAP neighbours (no state changes: no neighbour rebuild, statistics or Adam; the
    // gradient buffers hold nothing useful afterwards).
    StepLoss loss(int t1, int t2);
    // The gradient of that step's weighted total loss into gradients(), as step() computes it (the same code),
    // without the statistics and Adam.
    void gradient(int t1, int t2);
    // The ARAP nodes and neighbours drawn from rng at t1, as a step does when they are due.
    void rebuild_arap(int t1, std::mt19937& rng);
    // Every group's gradient of the last gradient() in full (a step never stores the trajectory coefficients'
    // gradients: Adam forms them, traj_grad()).
    const GaussianBuffers& gradients() const { return full_grads_; }

    // Enqueues the copy of this step's loss terms and one non-blocking read.
    void request_losses();
    // [l1, ssim, mse, depth, flow, label, feature, arap, gflow, smooth, gmask, order] of the last request (before the weights).
    std::vector<float> losses();
    // The numerical guard, as of the last losses(): a non-finite loss term of that request, or the first
    // parameter group whose gradient or updated value was not finite on any step so far (Adam's flags, read
    // with the losses); "" when everything is finite. numeric_problem_now() reads the flags (blocking: for
    // the check before a checkpoint is written).
    std::string numeric_problem() const;
    std::string numeric_problem_now();
    // Tests of the guard: the first value of a parameter group becomes NaN.
    void poison(Group g);

    void densify(int it);
    void reset_opacity(int it);
    int densify_until() const { return densifier_.until(); }

    // PSNR and SSIM of every frame rendered from the current model.
    std::pair<double, double> evaluate(std::vector<double>* per_frame_psnr = nullptr);
    // Render of frame t (colour [3,H,W]) for previews.
    std::vector<float> render(int t);

    GaussianBuffers& params() { return params_; }
    AdamMoments& moments(Group g) { return moments_[(size_t)g]; }
    Densifier& densifier() { return densifier_; }
    ArapTerm* arap() { return arap_ ? &*arap_ : nullptr; }
    size_t count() const { return count_; }
    const ModelConfig& model_config() const { return mc_; }
    const SplatEngine& engine() const { return *engine_; }
    // Training renders so far whose intersections overflowed the engine's buffers (their entries past the
    // capacity were dropped; the capacity grows after each).
    int render_overflows() const { return engine_->overflows(); }

private:
    // Which terms ran in the last pass().
    struct Ran {
        bool flow = false, gflow = false, gmask = false, arap = false, smooth = false, order = false;
    };
    void write_bases(int t1, int t2);
    // The forward render, every loss and (with backward) the gradient of the step at t1, t2 into grads_.
    Ran pass(int t1, int t2, bool backward);
    // The gradient of a group a step leaves in compact form (means, pos_coefs, rot_coefs), with the smoothness
    // term's gradient when it ran; none for the other groups (grads_ holds them).
    std::optional<TrajGrad> traj_grad(Group g, bool smooth) const;
    bool arap_runs() const { return arap_ && count_ > (size_t)ArapTerm::kK + 1; }
    void optimise(int t);
    void allocate_step_arrays(size_t cap);
    void rebuild_views();

    Runtime& rt_;
    const Scene& s_;
    TrainConfig cfg_;
    ModelConfig mc_;
    Adam adam_;
    ImageLoss image_loss_;
    DepthLoss depth_loss_;
    AttributeLoss attr_loss_;
    std::optional<FlowLoss> flow_;
    std::optional<GaussFlowLoss> gflow_;
    std::optional<GaussMaskLoss> gmask_;
    std::optional<OrderLoss> order_;
    std::optional<ArapTerm> arap_;
    std::optional<SmoothTerm> smooth_;
    Densifier densifier_;
    LossSums sums_;
    std::unique_ptr<SplatEngine> engine_;
    SplatCamera cam_;
    size_t hw_ = 0, wg_ = 64, count_ = 0, cap_ = 0;
    bool use_depth_ = false;
    bool depth_metric_ = false;  // the metric depth term on the masks' layers (w_mask_depth): depth_n_ lifted
    float depth_w_ = 0.f;        // the depth term's weight (w_depth, or w_mask_depth)
    int F_ = 0, A_ = 0, C_ = 0;  // extra channels: position at t2 (flow), attributes, both
    Kernel k_build_, k_extras_bwd_, k_pos2_;
    // Targets, uploaded once.
    std::unique_ptr<FrameTargets> targets_;  // frames, labels, features in compact form
    std::vector<Buffer<float>> depth_n_;  // [T] of [H,W]: the normalised prior, or lifted (depth_metric_)
    std::map<int, Buffer<float>> tracks_;
    Buffer<float> basis_table_;               // [T, NB] the basis at every frame
    Buffer<float> basis1_, basis2_, zeros_;  // [NB] at t1 and t2; [2] the value of a term that is off
    GaussianBuffers params_, grads_, render_in_, render_grad_;
    Buffer<float> v_mu2_, ones_;   // [N,3] the gradient on the position at t2; [1] = 1
    Buffer<float> pos2_;           // [N,3] the positions at t2 (position channels, Gaussian motion term)
    // The label loss's pixel weights per frame ([T] of [labels,2]: on the object, elsewhere; label_balance)
    // and the features' (all ones, [features,2]).
    std::vector<Buffer<float>> label_w_;
    Buffer<float> feature_w_;
    GaussianBuffers full_grads_;   // gradients(), allocated by the first gradient()
    std::vector<AdamMoments> moments_;  // one per parameter group, in Group order
    Buffer<float> extras_, v_extras_, grad2d_;
    RenderGrads up_;
    std::vector<float> losses_, flags_;  // of the last losses()
};

}  // namespace vgr
