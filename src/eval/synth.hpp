// Owns: synthetic clips with exact ground truth (`vgr synth`, docs/formats.md "Synthetic scenes"): the
// scenes `layers`, `pan` and `cross` as stacks of planar textured layers with known motion, their
// supersampled rendering (frames, id masks, depth), their ground-truth point tracks and occlusion, and the
// atomic write of a folder in the VGR layout plus gt_tracks.npz and synth.json.
#pragma once

#include <array>
#include <cstdint>
#include <string>
#include <vector>

#include "eval/tracks.hpp"

namespace vgr::eval {

struct SynthOptions {
    std::string name = "layers";  // one of synth_scene_names()
    int width = 160, height = 120;
    int frames = 24;    // T frames of the clip
    int substeps = 1;   // K: render the clip at K times the frame rate ((T - 1) K + 1 frames)
    uint64_t seed = 1;
    // > 0: also write an exact motion prior, bootstapir/{q}_{t}.npy (the BootsTAPIR layout `vgr prep` picks
    // up instead of computing one): a query point every `exact_prior` pixels of every query frame (every
    // frame, or 50 spread evenly over longer clips), followed exactly, occluded as the ground truth is.
    int exact_prior = 0;
    bool force = false;  // replace an existing synth folder (one holding synth.json; nothing else)
};

// The scene names, in the order the CLI lists them.
const std::vector<std::string>& synth_scene_names();

// One scalar (or 2-vector) of a motion as a function of the clip time u in [0, 1] (u = t / (T - 1), t the
// frame index of the clip, fractional between frames): v(u) = start + (end - start) u + wobble sin(2 pi freq u
// + phase).
struct SynthCurve {
    std::array<double, 2> start{}, end{}, wobble{};  // scalars use element 0
    double freq = 0, phase = 0;
    std::array<double, 2> at(double u) const;
};

// A layer-space point p maps to the image position x(u) = c(u) + s(u) R(theta(u)) p (pixels, centres at
// integers), R the counter-clockwise rotation in image coordinates (x right, y down).
struct SynthMotion {
    SynthCurve centre;  // c, pixels
    SynthCurve angle;   // theta, radians (element 0)
    SynthCurve scale;   // s (element 0), > 0
};

// Band-limited colour: colour(p) = clamp(base + sum_j colour_j sin(k_j . p + phase_j), 0, 1).
struct SynthTexture {
    struct Wave {
        std::array<double, 2> k{};       // radians per layer-space unit
        double phase = 0;
        std::array<double, 3> colour{};  // RGB amplitude
    };
    std::array<double, 3> base{};
    std::vector<Wave> waves;
    std::array<double, 3> at(double x, double y) const;
};

struct SynthLayer {
    enum class Kind { Plane, Ellipse, RoundedRect, Polygon };
    Kind kind = Kind::Plane;
    int id = 0;           // mask id: 0 for the background plane, k for object k
    double depth = 1;     // larger = farther; distinct per layer
    std::string role;     // "background", "enters", "leaves", "stays", "crosses"
    // Shape in layer space (centred at the origin): ellipse and rounded rectangle half extents (a, b),
    // rounded rectangle corner radius, polygon vertices (a simple star-shaped polygon, counter-clockwise).
    double a = 0, b = 0, corner = 0;
    std::vector<std::array<double, 2>> vertices;
    SynthMotion motion;
    SynthTexture texture;

    const char* kind_name() const;
    // Whether the layer covers the layer-space point (the plane covers everything).
    bool covers(double x, double y) const;
    // Radius of a disc about the origin holding the shape (0 for the plane).
    double bound_radius() const;
    // Area of the shape in layer-space units (0 for the plane).
    double area() const;
};

// A layer's transform at one instant: x = c + s R p and its inverse.
struct SynthPose {
    double cx = 0, cy = 0, cos_t = 1, sin_t = 0, s = 1;
    std::array<double, 2> to_image(double px, double py) const;
    std::array<double, 2> to_layer(double x, double y) const;
};

struct SynthScene {
    SynthOptions options;
    double fps = 10;                 // of the clip; the written frames run at fps * substeps
    std::vector<SynthLayer> layers;  // layers[0] the background plane, layers[k] object k (mask id k)
    int attempts = 1;                // draws until the scene passed the validity checks

    int output_frames() const { return (options.frames - 1) * options.substeps + 1; }
    // Clip time u in [0, 1] of written frame i (frame i / K of the clip).
    double u_of(int i) const;
    SynthPose pose(size_t layer, double u) const;
    // Index into layers of the front-most layer covering image position (x, y) at clip time u.
    size_t front(double x, double y, double u) const;
};

struct SynthFrame {
    int width = 0, height = 0;
    std::vector<uint8_t> rgb;    // [H,W,3]
    std::vector<uint8_t> mask;   // [H,W]: id of the front-most layer at the pixel centre
    std::vector<float> depth;    // [H,W]: its depth
};

// Draws the scene from the seed; throws InputError on bad options (unknown name, size, frames, substeps).
SynthScene make_synth_scene(const SynthOptions& o);
// Renders written frame i (4x4 samples per pixel for the colour; mask and depth at the pixel centre).
SynthFrame render_synth_frame(const SynthScene& s, int i);

// Ground-truth tracks over the written frames, the track's layer per track in `layer_of` (index into
// layers). Points on a jittered grid in layer space, about 300 in all, split in proportion to the layers'
// visible area, at least 30 per object; occluded where a nearer layer covers the exact position or the
// position is outside [-0.5, W - 0.5) x [-0.5, H - 0.5); tracks never visible are dropped; queries are
// each track's first visible frame and its position there.
TrackSet synth_tracks(const SynthScene& s, std::vector<int>* layer_of = nullptr);

// The exact prior of SynthOptions::exact_prior: per query frame q, [T][N][4] rows (x, y, occlusion logit,
// distance logit) of the N grid points of frame q (x, y = grid / 2 + k grid, pixel centres at integers),
// each point followed on the layer in front of it at frame q; logits -10 where visible, +10 where occluded
// or outside the frame.
struct ExactPriorTracks {
    int query_frame = 0, points = 0;
    std::vector<float> rows;  // [T][points][4]
    std::vector<int> layer;   // [points]: the layer each point is on (index into SynthScene::layers)
};
std::vector<ExactPriorTracks> synth_exact_prior(const SynthScene& s, int grid);

// Writes the clip into `out` (must not exist, or be empty): images/, masks/, marigold/depth_npy/,
// gt_tracks.npz, synth.json; through `.NAME.tmp-PID` beside it, renamed when complete. Throws InputError.
void write_synth(const SynthOptions& o, const std::string& out);

}  // namespace vgr::eval
