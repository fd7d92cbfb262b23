// Owns: `vgr render MODEL -o OUT` — the command-line face of src/serve/render_clip.hpp.
#include <algorithm>
#include <cstdio>

#include "app/commands.hpp"
#include "serve/render_clip.hpp"

namespace vgr::app {

void add_render_command(CLI::App& app, Action& action) {
    auto* cmd = app.add_subcommand("render", "Render a fitted model: colour, depth, labels, features, flow; interpolation, novel views, stereo");
    static serve::RenderOptions o;
    cmd->add_option("model", o.model, "Fit folder (MODEL_DIR) or its model/ folder")->required();
    cmd->add_option("-o,--output", o.output, "A video (.mp4, .mov, .m4v, .avi, .mkv) or a folder of frames")->required();
    cmd->add_option("--what", o.what, "rgb, depth, alpha, label, feature or flow")->capture_default_str();
    cmd->add_option("--format", o.format, "Frames of a folder: png (viewable), exr, npy or flo (raw values; flo for flow)")
        ->capture_default_str();
    cmd->add_option("--times", o.times, "Output times A:B:STEP in frames, fractional allowed (0:9:0.25 = 4x the frames); default every frame");
    cmd->add_option("--fps", o.fps, "Frames per second of a video (default: the scene's rate divided by the time step)");
    cmd->add_option("--view", o.view, "Move the camera: yaw,pitch,roll (degrees, about the scene centre),tx,ty,tz (model units)");
    cmd->add_option("--view-path", o.view_path, "A camera path: CSV t,yaw,pitch,roll,tx,ty,tz, interpolated over time");
    cmd->add_option("--stereo", o.stereo, "Stereoscopic output: sbs (side by side) or anaglyph (red-cyan)");
    cmd->add_option("--baseline", o.baseline, "Yaw between the eyes of --stereo, degrees")->capture_default_str();
    cmd->add_option("--size", o.size, "Render at WxH instead of the model's working size");
    cmd->add_option("--flow-max", o.flow_max, "Flow of full colour in pixels (default: the 99th percentile of the first frame)");
    cmd->add_flag("--force", o.force, "Replace an existing output");
    cmd->add_flag("-q,--quiet", o.quiet, "No progress output");
    add_device_option(cmd, o.device);
    cmd->callback([&action] {
        action = [] {
            const auto s = serve::render_clip(o);
            if (!o.quiet)
                std::fprintf(stderr, "render: %d frames at %dx%d on %s: %.1f frames/s rendering, %.1f frames/s with writing; wrote %s\n",
                             s.frames, s.width, s.height, s.device.c_str(), s.frames / std::max(s.render_seconds, 1e-9),
                             s.frames / std::max(s.total_seconds, 1e-9), o.output.c_str());
            return 0;
        };
    });
}

}  // namespace vgr::app
