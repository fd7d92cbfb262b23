// Owns: turning the raw maps of a render into viewable 8-bit RGB frames — colour, depth through a fixed
// colour map, alpha as grey, labels as an overlay, features projected to three channels by PCA, flow in the
// Middlebury colour wheel — and composing two eyes into side-by-side or red-cyan anaglyph stereo.
#pragma once

#include <array>
#include <cstdint>
#include <vector>

#include "model/model.hpp"
#include "serve/model_render.hpp"

namespace vgr::serve {

// 8-bit RGB interleaved [H,W,3].
struct Rgb8 {
    int width = 0, height = 0;
    std::vector<uint8_t> data;
};

Rgb8 color_frame(const RenderMaps& m);
// Depth d mapped through the turbo colour map, near (d <= near) red to far (d >= far) blue.
Rgb8 depth_frame(const RenderMaps& m, double near, double far);
Rgb8 alpha_frame(const RenderMaps& m);
// The colour dimmed, and every pixel whose strongest label channel exceeds 0.5 tinted with that object's
// colour (label_color). Labels are extras channels [0, labels).
Rgb8 label_frame(const RenderMaps& m, int labels);
// The colour of object id k >= 1 in overlays (distinct hues, the same in every frame and command).
std::array<uint8_t, 3> label_color(int k);
// Object id k's mask (label channel k-1 > 0.5) as 0/255 [H,W].
std::vector<uint8_t> label_mask(const RenderMaps& m, int k);

// The first three principal components of the Gaussians' feature vectors (channels [first, first + F) of
// their attributes): the mean, three unit directions and the spread along each, fixed for a clip.
struct FeatureBasis {
    int first = 0, channels = 0;
    std::vector<float> mean;       // [F]
    std::vector<float> axes;       // [3,F]
    float spread[3] = {1, 1, 1};   // standard deviation of the Gaussians along each axis
};
FeatureBasis feature_basis(const HostModel& m);
// Each pixel's feature vector (normalised by alpha) projected on the basis: 0.5 + p / (4 spread), clamped;
// black where nothing is drawn.
Rgb8 feature_frame(const RenderMaps& m, const FeatureBasis& b);

// The Middlebury colour wheel: hue by direction, saturation by |flow| / max_flow (clamped).
Rgb8 flow_frame(const RenderMaps& m, double max_flow);
std::array<uint8_t, 3> flow_color(double du, double dv, double max_flow);

// Side by side (left | right, twice as wide) or a colour red-cyan anaglyph (red from the left eye, green and
// blue from the right).
enum class Stereo { None, SideBySide, Anaglyph };
Rgb8 compose_stereo(const Rgb8& left, const Rgb8& right, Stereo mode);

}  // namespace vgr::serve
