// Owns: a layered relative depth from the computed motion prior's occlusions, for scenes with neither a
// depth prior nor masks (the common case; docs/training.md "Depth order from occlusions"): the prior's tracks
// tied into surfaces by co-moving neighbours, the surfaces ordered by which one's tracks disappear under
// which, and per-frame depth maps from the visible tracks' depths. Like the masks' layered depth it sets the
// initial depths only.
#pragma once

#include <cstddef>
#include <vector>

#include "train/scene.hpp"

namespace vgr {

struct OcclusionDepthStats {
    size_t tracks = 0;       // tracks of the prior (all query frames)
    size_t links = 0;        // co-moving neighbour pairs
    size_t events = 0;       // track ends read as an occlusion: the track's surface went under another
    size_t pairs = 0;        // (behind, in front) track pairs those gave
    size_t ordered = 0;      // tracks at least half a layer in front of or behind the median track
    size_t kept = 0;         // pairs whose solved depths put the behind track at least half a layer behind
    size_t contradicted = 0; // pairs whose solved depths put it at least half a layer in front
    float nearest = 0, farthest = 0;  // the solved depths' 2nd and 98th percentiles (layers)
};

// Per-track relative depths (larger = farther, one unit per layer; 0 where nothing orders a track), indexed
// as the tracks of s.tracks in map order times s.track_points; empty without tracks.
std::vector<float> occlusion_track_depths(const Scene& s, OcclusionDepthStats* stats = nullptr);

// Sets s.depth to per-frame layered depth maps in [kLayerObject, kLayerBackground] (nearer = smaller; every
// pixel takes the depth of the nearest visible track; a frame with no visible track takes the level of an
// unordered track, relative depth 0) and s.depth_source to
// "occlusions". Returns false, changing nothing, when the scene has a depth prior or masks, has no tracks, or
// when the occlusions order nothing (no pair).
bool layered_depth_from_occlusions(Scene& s, OcclusionDepthStats* stats = nullptr);

}  // namespace vgr
