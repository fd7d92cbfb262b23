// Owns: `vgr eval` as a library call — image quality (PSNR, SSIM per frame), tracking against ground truth
// (TAP-Vid metrics in both query modes, for the model and the Lucas-Kanade baseline, with both occlusion
// rules), rendered-label IoU against the masks, and mask adherence of tracks on clips without track ground
// truth. The result is the JSON document of docs/formats.md ("vgr eval").
#pragma once

#include <string>

#include <nlohmann/json.hpp>

#include "eval/track_model.hpp"
#include "host/runtime.hpp"
#include "model/model.hpp"
#include "train/scene.hpp"

namespace vgr::eval {

struct EvalOptions {
    std::string gt_tracks;   // TAP-Vid .npz; empty: none (or the scene source's gt_tracks.npz when found)
    bool baseline_lk = false;
    bool baseline_prior = false;  // the scene's own motion prior (its tracks), read at the queries
    TrackOptions track;      // the read-out's occlusion rule and margin
    bool quiet = false;
};

// scene may be null (then only what needs no scene is reported). Throws InputError on mismatched inputs.
nlohmann::json evaluate_model(Runtime& rt, const HostModel& m, const Scene* scene, const EvalOptions& o);

// Tracks from a scene's motion prior at arbitrary queries: the prior's points (the tracks of the prior's
// query frame nearest the query's) visible at the query's frame near the query (up to 4 within twice their
// spacing), their displacements from that frame averaged with inverse-distance weights; occluded where most
// of that weight is, or outside the image.
TrackSet prior_track(const Scene& s, const TrackSet& queries);

// The ground-truth tracks file of a scene prepared from a `vgr synth` folder (its source's gt_tracks.npz),
// or empty.
std::string scene_gt_tracks(const std::string& scene_dir);

}  // namespace vgr::eval
