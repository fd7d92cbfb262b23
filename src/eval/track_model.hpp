// Owns: reading dense point tracks out of a fitted model (docs/tracking.md): for a query pixel at its frame,
// the trajectories of the Gaussians composited there (the rasterizer's weights pass), blended with their
// weights over the surface the pixel shows (a depth gate around the depth where half the weight is
// reached; by default the trimmed mean of their motion around its weighted median), give the point at
// every frame; the point is occluded at frame t when it lies behind the depth
// rendered at t at its position (or outside the image). Renders and trajectories on the device.
#pragma once

#include <string>
#include <vector>

#include "eval/tracks.hpp"
#include "host/runtime.hpp"
#include "model/model.hpp"

namespace vgr::eval {

// How the depth a tracked point is compared with is read from the render at frame t:
// Alpha      — the blended depth divided by the accumulated alpha (the depth of what is drawn there);
// Background — the blended depth with the background depth filling the rest (1 - alpha), as rendered;
// Median     — the depth of the Gaussian at which the weight drawn there reaches half of its total (the
//              surface in front, where a semi-transparent one blends with what lies behind it).
enum class OcclusionRule { Alpha, Background, Median };
inline constexpr OcclusionRule kOcclusionRules[] = {OcclusionRule::Alpha, OcclusionRule::Background, OcclusionRule::Median};
const char* occlusion_rule_name(OcclusionRule r);

// How the motions of the Gaussians kept at a query pixel become the point's (docs/tracking.md "The blend"):
// Mean    — their weighted mean (the paper's read-out);
// Median  — their weighted median, per axis;
// Trimmed — the weighted mean of those within TrackOptions::trim of the weighted median (the default): a
//           minority that moves another way does not pull the point between the two motions.
enum class Blend { Mean, Median, Trimmed };
const char* blend_name(Blend b);

struct TrackReadout {
    TrackSet tracks;          // at the model's working size; occluded from the rule chosen in track_model
    std::vector<float> z;     // [N,T] the tracked point's depth
    std::vector<float> d_alpha, d_background, d_median;  // [N,T] depth rendered at its position, by each rule
    std::vector<float> support;                // [N] alpha at the query pixel (how much the read-out saw)
    // [N,T] of the weight drawn at the tracked position at frame t, the share that belongs to the query's own
    // (gated) Gaussians: near 1 where the tracked surface is what is drawn there, near 0 where something
    // else is (an occluder, or the point has left its surface).
    std::vector<float> share;
    // [N,T] the same share for the query's labelled surface (TrackOptions::label_surface): the part of the
    // weight drawn at the tracked position that belongs to Gaussians of the object (or the background) the
    // query pixel showed; 1 where the model has no labels or the query showed no labelled surface.
    std::vector<float> surface_share;
    float depth_span = 0;     // robust spread of the Gaussians' depths (98th - 2nd percentile)
    const std::vector<float>& depth_by(OcclusionRule rule) const;  // d_alpha, d_background or d_median
};

struct TrackOptions {
    OcclusionRule rule = OcclusionRule::Median;  // measured against alpha and background in RESULTS.md
    float margin = 0.2f;  // occluded when z > d + margin * depth_span (docs/tracking.md; measured in RESULTS.md)
    // Depth gate: only the Gaussians within gate x span of the depth where the pixel's weight reaches half
    // are averaged (an edge pixel blends two surfaces moving apart); < 0 averages every Gaussian drawn there.
    float gate = 0.05f;
    // With label channels, only the Gaussians of the object (or the background) that the model's blended
    // labels show at a query pixel are averaged, and the gate's depth is theirs: a semi-transparent object
    // over a background Gaussian of its colour is tracked as the object (docs/tracking.md).
    bool label_surface = true;
    int max_gaussians = 64;  // per query pixel, in compositing order (the weights pass's K)
    // Also occluded where less than this share of what is drawn at the tracked position is the query's own
    // Gaussians (0: off; the depth rule alone).
    float min_share = 0.f;
    // Also occluded where less than this share of what is drawn at the tracked position belongs to the
    // query's labelled surface (surface_share; 0: off). Catches an object point carried onto what the labels
    // call something else: behind an occluder, or off its object.
    float min_surface_share = 0.f;
    // The blended centre of the Gaussians drawn at a query pixel is not the query point itself (it is off by
    // up to their size): with displacement on, the track is the query plus the blended motion from the query
    // frame, x(t) = q + P(t) - P(t_q), which removes that offset; off, x(t) = P(t), the paper's read-out.
    bool displacement = true;
    Blend blend = Blend::Trimmed;  // measured against Mean and Median in RESULTS.md
    float trim = 0.025f;  // Trimmed: the inliers' radius around the median, a fraction of the shorter image side
};

// Tracks every query of `q` (working-size pixels; frames in [0, T)) through every frame of the model.
// With frames_out, also returns the model's colour render of every frame ([T] of [3,H,W]).
TrackReadout track_model(Runtime& rt, const HostModel& m, const TrackSet& q, const TrackOptions& o = {},
                         std::vector<std::vector<float>>* frames_out = nullptr);

// The evidence behind each occlusion flag, for `vgr track --details` (docs/formats.md "Track files"): CSV with
// header `query,t,z,depth,behind,share,surface_share`, one row per query per frame; z the tracked point's depth, depth the
// depth rendered at its position by `rule`, behind = (z - depth) / depth_span (occluded where it exceeds the
// margin), share and surface_share as TrackReadout's. Written atomically.
void write_readout_details_csv(const std::string& path, const TrackReadout& r, OcclusionRule rule);
// Re-decides the occlusion flags of a read-out with another rule or margin (no rendering).
void apply_occlusion(TrackReadout& r, OcclusionRule rule, float margin, float min_share = 0.f,
                     float min_surface_share = 0.f);

}  // namespace vgr::eval
