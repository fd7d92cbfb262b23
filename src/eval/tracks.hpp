// Owns: point tracks as the tracking commands exchange them (`vgr track`, `vgr eval`, `vgr synth`): the
// TrackSet structure and its files — TAP-Vid style .npz and the CSV of queries and of tracks
// (docs/formats.md). Coordinates are pixels of a stated size with pixel centres at integers.
#pragma once

#include <cstdint>
#include <string>
#include <vector>

namespace vgr::eval {

struct TrackSet {
    int frames = 0;             // T
    int width = 0, height = 0;  // the size the coordinates are in (0 when unknown)
    std::vector<float> queries;     // [N,3]: t, x, y (t integer-valued)
    std::vector<float> xy;          // [N,T,2]: x, y (empty for a query-only set)
    std::vector<uint8_t> occluded;  // [N,T]: 1 = occluded or outside the frame
    size_t size() const { return queries.size() / 3; }
    bool has_tracks() const { return !xy.empty(); }
    // N queries, T frames, tracks zeroed and visible.
    void resize(size_t n, int T);
    // The same set in another pixel size: x' = (x + 0.5) * w2 / width - 0.5 (queries and tracks).
    TrackSet scaled(int w2, int h2) const;
};

// TAP-Vid layout: `query_points` [N,3] as t, y, x; `tracks` [N,T,2] as x, y; `occluded` [N,T] bool; ours
// adds `size` [2] = width, height (optional on reading). A file with only `query_points` reads as a query
// set (frames from `frames_hint`). Throws InputError naming the file and the member.
TrackSet read_tracks_npz(const std::string& path, int frames_hint = 0);
void write_tracks_npz(const std::string& path, const TrackSet& s);

// Queries CSV: header `t,x,y`, one row per query. Errors name the 1-based line. The set's size and frames are
// left for the caller to fill and check (check_queries).
TrackSet read_queries_csv(const std::string& path);
void write_queries_csv(const std::string& path, const TrackSet& s);
// Tracks CSV: header `query,t,x,y,occluded`, one row per query per frame.
void write_tracks_csv(const std::string& path, const TrackSet& s);
// Reads a tracks CSV for the given queries (their rows, size and frames are copied): every (query, t) with
// query in [0, N) and t in [0, T) exactly once, in any order (T = queries.frames, or the largest t + 1 when
// that is 0). Errors name the 1-based line.
TrackSet read_tracks_csv(const std::string& path, const TrackSet& queries);
// InputError naming the query row (0-based, as `query` in the tracks CSV) whose frame is outside [0, T) or
// whose point is outside the image [-0.5, W - 0.5) x [-0.5, H - 0.5).
void check_queries(const TrackSet& q, int T, int W, int H, const std::string& source);

}  // namespace vgr::eval
