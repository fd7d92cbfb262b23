// Owns: `vgr prep` — turning a video, a frame folder or a folder in the public VGR code's layout, plus any
// priors the user brings (depth, masks, features, BootsTAPIR tracks), into a scene folder (docs/formats.md):
// frames at the working size, priors in documented formats, a computed flow/track prior when no tracks
// are given, and scene.json. Everything is written into a temporary sibling folder and renamed at the end.
#pragma once

#include <string>

namespace vgr::prep {

struct PrepOptions {
    std::string input;
    std::string output;
    std::string frames;       // "A:B" or "A:B:S" (B inclusive, empty = to the end); empty = all
    std::string size;         // "WxH"
    double scale = 0;         // or a factor; neither: the source size
    std::string depth_dir, masks_dir, features_dir, tracks_dir;
    bool depth_is_disparity = false;  // the depth prior grows towards the camera (e.g. Depth Anything)
    std::string flow_method = "deepflow";  // docs/prep.md: most accurate of the measured methods
    int grid = 8;             // computed tracks: a query point every `grid` pixels
    int query_every = 0;      // computed tracks: from every k-th frame (0: every frame, spaced out so that
                              // at most max_query_frames are kept: the prior grows linearly with the clip)
    int max_query_frames = 50;
    bool compute_tracks = true;
    // Computed tracks end where they land inside another object's mask (chain_tracks, docs/prep.md).
    bool mask_occlusion = true;
    // Computed tracks end at motion boundaries (Sundaram et al.'s flow-gradient criterion; docs/prep.md).
    bool motion_boundary = true;
    // Every chained step of a computed track is refined by Lucas-Kanade from the flow's prediction
    // (chain_tracks; docs/prep.md).
    bool lk_refine = true;
    // With masks, each object's flow is also computed on the object alone and used on its mask where it
    // carries the mask better (object_flows, docs/prep.md "Objects' own flow"), before the registration.
    bool object_flow = true;
    // With masks, each object's motion in the flow is registered between frames (register_objects,
    // docs/prep.md) before the tracks are chained.
    bool register_objects = true;
    // With computed tracks, depth-order pairs from the flows' occlusions are written too
    // (occlusion_order_pairs, docs/prep.md "Occlusion order"; order/pairs.npy). Off: measured, no gain.
    bool occlusion_order = false;
    // Computed tracks end where the colour under them jumps by more than this CIE76 delta E between frames
    // (0: off; chain_tracks, docs/prep.md).
    float max_colour_jump = 0.f;
    bool force = false;  // replace an existing scene folder (one holding scene.json; nothing else)
    bool quiet = false;
};

// Runs prep; throws InputError (one line naming the file and the problem) on bad input, leaving nothing.
void run_prep(const PrepOptions& opts);

// True when `path` is a folder holding a scene.json (a prepared scene).
bool is_scene_dir(const std::string& path);

}  // namespace vgr::prep
