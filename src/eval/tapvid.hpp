// Owns: scoring point tracks against ground truth as TAP-Vid does (Doersch et al. 2022): occlusion
// accuracy, position accuracy delta_avg over thresholds 1, 2, 4, 8, 16 px and Average Jaccard, with
// coordinates rescaled to 256x256 first; the two query modes ("first": a track's first visible frame,
// frames after it scored; "strided": every 5th frame where the point is visible, every other frame scored);
// mask adherence for clips without track ground truth; and the classical baseline (OpenCV pyramidal
// Lucas-Kanade with a forward-backward check).
#pragma once

#include <array>
#include <cstdint>
#include <string>
#include <vector>

#include "eval/tracks.hpp"

namespace vgr::eval {

enum class QueryMode { First, Strided };
const char* query_mode_name(QueryMode m);

struct TapVidMetrics {
    double aj = 0, delta_avg = 0, oa = 0;
    std::array<double, 5> jaccard{}, within{};  // per threshold 1, 2, 4, 8, 16 px
    size_t queries = 0, scored = 0;              // query rows; (query, frame) pairs scored
    double median_error = 0;                     // px at the set's own size, over visible scored pairs
};

// Query rows drawn from full ground-truth tracks (one row per track, xy/occluded [N,T] complete): the
// result carries the ground-truth track of each query row (so a track may appear several times in
// strided mode). Tracks never visible give no query.
TrackSet tapvid_queries(const TrackSet& gt, QueryMode mode, int stride = 5);

// Scores `pred` against `gt` (same queries, frames and size; both from tapvid_queries' rows). The query
// frame itself is never scored. Throws InputError when the sets do not match.
TapVidMetrics tapvid_metrics(const TrackSet& gt, const TrackSet& pred, QueryMode mode);

// Of the (query, later frame) pairs where `pred` says visible and the query lies inside object k > 0 of
// masks[t_query], the fraction whose position at that frame lies inside object k of masks[t]. masks: [T]
// of [H,W] ids at pred's size. Returns -1 when no pair counts (no query lies inside an object, or none of
// their later frames is predicted visible).
double mask_adherence(const TrackSet& pred, const std::vector<std::vector<uint8_t>>& masks, int W, int H);

// The classical baseline: each query tracked forward and backward from its frame by pyramidal
// Lucas-Kanade between consecutive frames (frames: [T] of 8-bit grey [H,W]), a point lost (occluded for
// the rest of that direction, held at its last position) when the forward-backward error exceeds
// fb_threshold px or LK fails.
TrackSet lk_track(const std::vector<std::vector<uint8_t>>& grey_frames, int W, int H, const TrackSet& queries,
                  double fb_threshold = 1.0);

}  // namespace vgr::eval
