// Owns: the trainer's configuration — every fit option and its default (docs/training.md), its JSON form
// (--config, the checkpoint, summary.json) and its validation.
#pragma once

#include <cstddef>
#include <cstdint>
#include <string>
#include <vector>

#include <nlohmann/json.hpp>

namespace vgr {

// The Fourier terms of a clip of `frames` frames when none are asked for: clamp((frames - 1) / 3, 8, 16), so
// that the highest term's period, 2 (frames - 1) / L frames, is at least 6 frames past 25 frames.
int auto_fourier_terms(int frames);
constexpr int kAutoFourierMin = 8, kAutoFourierMax = 16;  // its range
constexpr int kAutoFourierDivisor = 3;                    // frames - 1 per term

struct TrainConfig {
    int iters = 3000;
    uint32_t seed = 1;
    // Trajectory basis: P polynomial and L Fourier terms; L < 0 (the default) picks L by the clip's length
    // (fourier_terms, auto_fourier_terms; docs/training.md "Fourier terms").
    int P = 8, L = -1;
    // Fourier terms of the rotation's trajectory, at most L (-1: L). 0 (the default): the rotation moves
    // by its P polynomial terms only, a fifth of the coefficients L = 16 gives it, at the same tracking
    // (docs/training.md "The rotation's trajectory").
    int L_rot = 0;
    // Loss weights (the paper's) and switches.
    float w_render = 5.f, w_depth = 1.f, w_flow = 2.f, w_arap = 0.1f, w_label = 1.f, w_feature = 1.f;
    bool use_depth = true, use_flow = true, use_arap = true, use_labels = true, use_features = true;
    // Without a depth prior, masks give a layered one (objects in front of the background; scene.hpp).
    bool depth_from_masks = true;
    // Without a depth prior and without masks, a layered one from the motion prior's occlusions
    // (occlusion_depth.hpp): surfaces whose tracks disappear under another's go behind it. Initial depths only.
    bool depth_from_occlusions = true;
    // In that layered depth, background pixels that hide part of an object in front of it (mask_occluders,
    // scene.hpp: a trunk the masks call background crossing the object); the initialisation gives the
    // background tracks that pass over them that depth and leaves an object's targets hidden behind them.
    bool depth_occluders = true;
    // The depth loss on that layered depth too. Off: the layers set the initial depths only. The loss
    // normalises a map by its median and mean absolute deviation (losses.md); with most pixels on one
    // layer that deviation is small, and the loss pushed the objects ever nearer (libby's dog from 0.5 to
    // medians of 0.2-0.4 over a fit), level with the occluders in front of them (docs/RESULTS.md).
    bool mask_depth_loss = false;
    // The metric depth term on that layered depth (DepthLoss::compute_metric): the rendered depth held at the
    // layers' lifted values (objects 0.5, background 2, occluders 0.1) with this weight, no normalisation;
    // 0 = off. Not with mask_depth_loss (one depth term on the layers).
    float w_mask_depth = 0.f;
    // The depth loss moves each Gaussian's depth only, not its opacity, position or shape (the rendered depth
    // blended with opacity detached, SplatConfig::depth_detached; docs/training.md has the measurement).
    bool depth_detached = true;
    // The label channels blended with opacity attached (SplatConfig::attached_*): the label loss also moves
    // the Gaussians' opacity, position and shape, so an object's pixels come to be drawn by Gaussians
    // labelled as it rather than by semi-transparent ones over the background (docs/training.md). Up to
    // kMaxAttached (8) objects; with more the labels stay detached (the fit says so).
    bool labels_attached = true;
    // Bit-identical fits on a device (--deterministic): the render's gradients summed through per-entry
    // records in a fixed order even where float atomics exist (every other reduction of a step is ordered
    // anyway). Costs the atomic path's speed on GPUs (docs/training.md).
    bool deterministic = false;
    // ARAP neighbour term: sampled nodes, K = 5 neighbours (fixed in the kernel), rebuilt every N steps,
    // neighbours beyond the radius (NDC units) dropped except the first 3.
    int arap_nodes = 512, arap_every = 100;
    float arap_radius = 0.1f;
    // Flow / track term: the rendered position channels are divided by the pixel's alpha (they blend with
    // weights summing to alpha); pixels with less alpha than this hold no flow residual.
    float flow_min_alpha = 0.05f;
    // Per-Gaussian motion term (kernels/loss/gauss_flow.cl): every Gaussian on the visible surface at t1
    // follows the prior's displacement interpolated at its pixel. margin: fraction of the lifted depth range
    // (1.5) a Gaussian may lie behind the rendered depth and still count (no depth test without a depth
    // prior); max_spread: px of disagreement between neighbouring tracks beyond which a cell is a motion
    // boundary and holds no target.
    float w_gflow = 2.f;
    bool use_gflow = true;
    float gflow_margin = 0.05f, gflow_max_spread = 2.f;
    // Per-Gaussian mask term (kernels/loss/gauss_mask.cl): a Gaussian labelled as an object stays inside that
    // object's mask in every frame where the mask shows it; range: px scale of the saturating penalty (a
    // Gaussian far outside, occluded or mislabelled, is pulled less).
    float w_gmask = 8.f;
    // Label loss's class balance (attribute_loss.hpp, label_pixel_weights): 0 weighs every pixel alike, 1
    // gives an object's pixels as much weight in total as the rest of the frame's; 0.5 measured best of 0,
    // 0.5, 1 (docs/RESULTS.md).
    float label_balance = 0.5f;
    bool use_gmask = true;
    float gmask_range = 32.f;
    // Occlusion order (kernels/loss/order.cl): where the flows' occlusions say which of two pixels is behind
    // (vgr prep's order/pairs.npy), the rendered depth in front must be nearer by margin x the lifted depth
    // range (1.5); the term moves depths only, as the depth loss does (docs/training.md "Occlusion order").
    float w_order = 1.f;
    bool use_order = true;
    float order_margin = 0.02f;
    // Frame pairing: t2 is uniform over the clip (the public code's), except on a share pair_near of the
    // steps, where it is drawn within pair_near_range frames of t1 (uniform over t1 +- 1 .. range, reflected
    // at the clip's ends): computed tracks that live a few frames (a fast or often hidden object's) then reach
    // the flow terms on more than a few steps of the fit (docs/training.md "Frame pairing"). 0: off.
    float pair_near = 0.f;
    int pair_near_range = 2;
    // Smooth trajectories (kernels/loss/smooth.cl): weight of each Gaussian's squared acceleration integrated
    // over the clip (mean over Gaussians). Off by default: at 1e-3 it cost 0.03-0.045 AJ (first) on the
    // synthetic clips for +0.1 to +1 dB between frames (docs/training.md).
    float w_smooth = 0.f;
    // Selective Adam for the trajectory groups (coefficients and means): a Gaussian whose position and
    // rotation gradients are zero at both of a step's times (out of view, behind, reached by no term) keeps
    // its values and moments that step (kernels/optim/adam_traj.cl SEL; docs/training.md).
    bool adam_selective = false;
    // Initialisation: a lifted track holds its depth over jumps > 0.2 (an occluder the prior missed). Off by
    // default: +2 dB between frames on clips with moving objects, but at short fits the moving objects are
    // drawn worse and removing one no longer reveals the background it hid (docs/training.md).
    bool init_depth_hold = false;
    // Initialisation: a lifted track goes on at its first / last visible velocity outside its visible span
    // (held in place when off). Off by default: +0.04 AJ on the synthetic scenes (whose objects move at
    // constant velocity), but libby's mask adherence fell from 0.444 to 0.340 (docs/training.md).
    bool init_extrapolate = false;
    // Initialisation: outside its visible frames a lifted track is carried on, a frame at a time, by the
    // median motion of the prior's other tracks near it that moved with it over the frames before
    // (co-moving neighbours), never off its object's mask where the scene has masks; held where none is
    // seen. On by default since it keeps to the masks: with the mask carry the best tracking and PSNR
    // measured on the synthetic and DAVIS clips (docs/training.md).
    bool init_neighbours = true;
    // Initialisation: outside its visible frames a lifted track on an object (mask id > 0 at its query point)
    // moves with the centroid of its object's mask, and stays where the mask was last seen once it is gone;
    // background tracks as above. On by default: tracking and PSNR up on every clip measured, synthetic and
    // DAVIS (docs/training.md). Scenes without masks are not affected.
    bool init_mask_carry = true;
    // With init_mask_carry: the carried track also turns (and, away from the border, scales) with its
    // object's mask where the mask's principal axes show the turn (docs/training.md).
    bool init_mask_turn = true;
    // With init_mask_carry: an object's target that lands on the background (mask id 0) in a frame where
    // its object is seen moves to the nearest pixel of its object's mask (docs/training.md).
    bool init_mask_snap = true;
    // With init_mask_snap, where the depth prior is the masks' layered one: an object's target more than 3 px
    // off its mask and inside the mask's convex hull (an occluder the masks call background may hide it there)
    // keeps its position and goes behind the background instead of onto the mask. Off by default: kite-surf
    // adherence 0.866 -> 0.880, but libby 0.757 -> 0.745 with a third of its pairs read hidden (docs/training.md).
    bool init_mask_hide = false;
    // Initialisation: a seed on an object (its mask id at its query point) starts with that object's label
    // channel at 1 (the others 0); otherwise every label starts at 0 (docs/training.md).
    bool init_labels = true;
    // Learning rates (METHOD.md, public config): start -> end with exponential decay where two are given.
    float lr_pos0 = 6e-5f, lr_pos1 = 1.6e-6f;
    float lr_color = 2.5e-3f, lr_scale = 5e-3f, lr_rot = 1e-3f, lr_opacity = 5e-2f, lr_attr = 1e-3f;
    float lr_poly0 = 1e-3f, lr_poly1 = 1e-5f, lr_fourier0 = 6e-5f, lr_fourier1 = 1.6e-6f;
    // Densification.
    int densify_from = 500, densify_every = 100, densify_until = -1;  // -1: iters * 3 / 4
    int opacity_reset_every = 3000;
    int opacity_grace = 500;  // steps after a reset without opacity pruning
    float grad_threshold = 2e-4f, min_opacity = 0.05f, percent_dense = 0.01f, max_scale = 0.5f;
    size_t max_gaussians = 100000;  // docs/training.md: keeps a 427x240 fit under 10 minutes on 2 cores
    // Initialisation.
    size_t init_gaussians = 20000;
    float init_opacity = 0.1f;
    // Output cadence. A checkpoint every checkpoint_every steps and, besides, when checkpoint_minutes of
    // wall time have passed since the last one (0: by steps only).
    int log_every = 10, checkpoint_every = 1000, progress_every = 25;
    float checkpoint_minutes = 5.f;
    float background[3] = {0, 0, 0};

    nlohmann::json to_json() const;
    // Sets fields from a JSON object of the same names; InputError on an unknown key or a bad value.
    void apply_json(const nlohmann::json& j, const std::string& source);
    void validate() const;
    // L, or auto_fourier_terms(frames) when L < 0.
    int fourier_terms(int frames) const { return L >= 0 ? L : auto_fourier_terms(frames); }

    // `vgr fit --quick`: a shorter schedule and a lower densification cap (docs/training.md "Options and
    // defaults", RESULTS.md "A quicker fit": about half the default fit's time, 1.5-3 dB lower, tracking a
    // little lower). Only these two change.
    static constexpr int kQuickIters = 2000;
    static constexpr size_t kQuickMaxGaussians = 70000;
    void apply_quick() {
        iters = kQuickIters;
        max_gaussians = kQuickMaxGaussians;
    }

    // Every option's name (the JSON keys), in a fixed order.
    static std::vector<std::string> keys();
    // The value of option `key` as text: the shortest decimal that reads back to the same float, so that two
    // configurations agree on a key exactly when the texts are equal ("0.0002", "true", "[0, 0, 0]").
    std::string value_text(const std::string& key) const;
    // True for the options a resumed fit may change: those that do not change what is computed (the output
    // cadence: log_every, progress_every, checkpoint_every, checkpoint_minutes).
    static bool may_change_on_resume(const std::string& key);
};

}  // namespace vgr
