// Owns: reading a prepared scene folder (docs/formats.md) into host arrays for the trainer: frames as planar
// [3,H,W] floats, depth [H,W], masks as one-hot label planes, features [D,H,W], tracks per query frame.
#pragma once

#include <map>
#include <string>
#include <vector>

namespace vgr {

struct Scene {
    std::string dir;
    int width = 0, height = 0, frames = 0;
    double fps = 0;
    std::vector<std::vector<float>> images;    // [T] of [3,H,W] in [0,1]
    std::vector<std::vector<float>> depth;     // [T] of [H,W] (empty without a depth prior)
    int objects = 0;                           // label planes (masks' max id); 0 without masks
    std::vector<std::vector<float>> labels;    // [T] of [objects,H,W] one-hot (id k -> plane k-1)
    int feature_channels = 0;
    std::vector<std::vector<float>> features;  // [T] of [D,H,W]
    int track_points = 0;
    std::map<int, std::vector<float>> tracks;  // query frame -> [T,N,4]
    bool has_depth() const { return !depth.empty(); }
    bool has_tracks() const { return !tracks.empty(); }
};

// Throws InputError naming the file on anything missing or inconsistent.
Scene load_scene(const std::string& dir);

}  // namespace vgr
