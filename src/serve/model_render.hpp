// Owns: rendering a fitted model for the serving commands (`vgr render`, and what edit and export show):
// the viewing camera (a rigid move of the fixed orthographic camera about the scene centre, for novel views
// and stereo), a camera path over time, and ModelRenderer — the model resident on the device, one engine at
// the output size, and host maps of colour, depth, alpha, attributes or flow at any (fractional) time.
#pragma once

#include <string>
#include <vector>

#include "model/model.hpp"
#include "vgr/splat.hpp"

namespace vgr::serve {

// A move of the camera: rotations in degrees (yaw about the vertical axis, pitch about the horizontal one,
// roll about the viewing axis), then a translation in model units (NDC x, y; depth z).
struct View {
    double yaw = 0, pitch = 0, roll = 0;
    double tx = 0, ty = 0, tz = 0;
    bool identity() const { return yaw == 0 && pitch == 0 && roll == 0 && tx == 0 && ty == 0 && tz == 0; }
};

// "yaw,pitch,roll,tx,ty,tz" (all six numbers); InputError naming `option` otherwise.
View parse_view(const std::string& text, const std::string& option);

// A camera path: views at key times (frame numbers), interpolated linearly in between and held outside.
struct ViewPath {
    std::vector<double> times;  // increasing
    std::vector<View> views;
    View at(double t) const;
};
// Reads a CSV with the header `t,yaw,pitch,roll,tx,ty,tz`; errors name the file and the line.
ViewPath read_view_path(const std::string& path);

// The depth the camera turns about: the median depth of the Gaussians over the clip (a sample).
double scene_centre_depth(const HostModel& m);
// Depths of the Gaussians over the clip at the p-th and (1-p)-th quantiles (a sample): a fixed range for
// colour-mapping depth consistently across frames.
void depth_range(const HostModel& m, double p, double& near, double& far);

// The camera of `v`: p = R (mu - c) + c + t with c = (0, 0, centre_z) and R = Rz(roll) Rx(pitch) Ry(yaw); the
// model's background colour and depth.
SplatCamera view_camera(const ModelConfig& c, const View& v, double centre_z);

// What a render holds besides colour, depth and alpha.
enum class Channels { None, Attributes, Flow };

// Host maps of one render, planar as the engine's (docs/conventions.md): color [3,H,W], depth [H,W],
// alpha [H,W], extras [C,H,W] (the attributes, labels first, or the flow (du, dv) in pixels).
struct RenderMaps {
    int width = 0, height = 0, channels = 0;
    std::vector<float> color, depth, alpha, extras;
};

class ModelRenderer {
public:
    // Uploads the model; renders at width x height (0: the model's working size).
    ModelRenderer(Runtime& rt, const HostModel& m, Channels channels, int width = 0, int height = 0);
    // Renders at frame time t (fractional allowed) through camera `cam`. With Channels::Flow, the extras
    // are the displacement of what each pixel shows from time flow_from to time flow_to (pixels at the
    // output size, in the view; normalised by alpha where alpha > 0.05, zero elsewhere).
    void render(double t, const SplatCamera& cam, RenderMaps& out, double flow_from = 0, double flow_to = 0);
    const SplatEngine& engine() const { return engine_; }
    int width() const { return W_; }
    int height() const { return H_; }

private:
    Runtime& rt_;
    const HostModel& m_;
    Channels ch_;
    int W_, H_;
    GaussianBuffers g_;
    Buffer<float> flow_extras_, basis1_, basis2_, none_;
    Kernel k_disp_;
    SplatEngine engine_;
};

}  // namespace vgr::serve
