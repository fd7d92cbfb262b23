// Owns: reading a prepared scene folder (docs/formats.md) into host arrays for the trainer: frames as planar
// [3,H,W] floats, depth [H,W], masks as object ids [H,W], features [D,fh,fw] at their own size (no larger
// than the frames), tracks per query frame.
#pragma once

#include <cstdint>
#include <array>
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
    int objects = 0;                             // label planes (masks' max id); 0 without masks
    std::vector<std::vector<uint8_t>> label_ids; // [T] of [H,W]: 0 background, k object k (label plane k-1)
    int feature_channels = 0;
    int feature_width = 0, feature_height = 0;   // the feature maps' own size (at most the working size)
    std::vector<std::vector<float>> features;    // [T] of [D,fh,fw]
    int track_points = 0;
    std::map<int, std::vector<float>> tracks;  // query frame -> [T,N,4]
    // The objects' motion registered by prep (scene.json priors.tracks.object_registration.motion):
    // [objects][T - 1] of dx, dy, registered (1, else 0) for frame pair t -> t + 1; empty when not given.
    std::vector<std::vector<std::array<float, 3>>> object_motion;
    // Depth-order pairs from the flows' occlusions (priors.order, order/pairs.npy): [P,5] of t, x, y of the
    // pixel behind, x, y of the pixel in front; empty when not given.
    std::vector<float> order_pairs;
    std::string depth_source = "prior";        // "prior", "masks" (layered_depth_from_masks) or "occlusions"
    bool has_depth() const { return !depth.empty(); }
    bool has_tracks() const { return !tracks.empty(); }
};

// The limits of a scene folder that both vgr prep (writing) and load_scene (reading) keep: the scene.json
// format version, the largest working side, the attribute channels (mask objects + feature channels: the
// renderer's extra channels) and how far from the image a track position may lie.
constexpr int kSceneVersion = 1;
constexpr int kMaxSceneSide = 16384;
constexpr int kMaxSceneChannels = 256;
constexpr float kMaxTrackPixels = 1e6f;

// Throws InputError naming the file on anything missing or inconsistent: the manifest's fields (types,
// ranges, the format version), every file's shape, and the priors' values (finite; tracks' visibility 0/1,
// confidence in [0, 1], positions within 1e6 px, query frames inside the clip).
Scene load_scene(const std::string& dir);

// The levels of the masks' layered depth (larger = farther, as depth priors are): occluders, objects,
// background. Lifted to z (init.cpp) they are 0.1, 0.5 and 2: an object behind an occluder lies 0.4
// behind it, past the read-out's occlusion margin (0.2 of the depths' span, 1.5: docs/tracking.md).
constexpr float kLayerOccluder = 11.f / 30.f, kLayerObject = 0.5f, kLayerBackground = 1.0f;

// A layered relative depth from the masks, for scenes without a depth prior: every object in front of the
// background (kLayerObject, kLayerBackground). Objects are not ordered among themselves. With `occluders`,
// background pixels that cover an object (mask_occluders) are put in front of it (kLayerOccluder). Returns
// false (and changes nothing) when the scene has a depth prior or no masks.
bool layered_depth_from_masks(Scene& s, bool occluders);

// The background pixels of each frame that hide part of an object, [T] of [H,W] (1: occluder): pixels the
// masks call background that the object's mask, moved with the object (its registered motion, else its
// centroid's), covers in at least kOccluderVotes of the kOccluderWindow frames before and as many of those
// after, at least one pixel from the frame's own mask (its edge moves with the masks' noise), in pieces of
// at least kOccluderMinArea pixels. A pole or trunk crossing the object cuts its mask for a few frames while
// the object is seen whole on both sides; a concavity of the object's outline is not filled from both.
constexpr int kOccluderWindow = 6, kOccluderVotes = 4, kOccluderMinArea = 6;
std::vector<std::vector<uint8_t>> mask_occluders(const Scene& s);

// Whether pixel p of frame t is an occluder of the masks' layered depth (layered_depth_from_masks with
// occluders): false for any other depth prior.
inline bool is_mask_occluder(const Scene& s, int t, size_t p) {
    return s.depth_source == "masks" && s.has_depth() && s.depth[(size_t)t][p] < 0.5f * (kLayerOccluder + kLayerObject);
}

}  // namespace vgr
