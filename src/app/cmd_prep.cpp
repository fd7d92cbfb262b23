// Owns: `vgr prep INPUT -o SCENE_DIR` — the command-line face of src/prep/prep.hpp.
#include "app/commands.hpp"
#include "host/errors.hpp"
#include "host/interrupt.hpp"
#include "prep/prep.hpp"

namespace vgr::app {

void add_prep_command(CLI::App& app, Action& action) {
    auto* cmd = app.add_subcommand("prep", "Turn a video or frame folder (and any priors) into a scene folder");
    static prep::PrepOptions o;
    static std::string device;
    cmd->add_option("input", o.input, "Video file, folder of frames, or folder in the public VGR layout")->required();
    cmd->add_option("-o,--output", o.output, "Scene folder to create (must not exist, or be empty)")->required();
    cmd->add_flag("--force", o.force, "Replace an existing scene folder (once the new one is written)");
    cmd->add_option("--frames", o.frames, "Frame range A:B or A:B:S (B inclusive; A: = to the end)");
    cmd->add_option("--size", o.size, "Working size WxH (default: the source size)");
    cmd->add_option("--scale", o.scale, "Working size as a factor of the source size");
    cmd->add_option("--depth", o.depth_dir, "Depth prior folder (.npy float32, .exr, 16-bit .png)");
    cmd->add_flag("--depth-is-disparity", o.depth_is_disparity, "The depth prior grows towards the camera");
    cmd->add_option("--masks", o.masks_dir, "Mask folder (single-channel PNG: binary, or one id per object)");
    cmd->add_option("--features", o.features_dir, "Feature folder (.npy [H,W,D])");
    cmd->add_option("--tracks", o.tracks_dir, "Point tracks in the BootsTAPIR layout ({q}_{t}.npy, [N,4])");
    cmd->add_option("--flow", o.flow_method, "Flow method for the computed prior (deepflow, dis-medium, dis-fast, "
                                              "dis-ultrafast, farneback, tvl1, pcaflow, sparse-to-dense, rlof)")
        ->capture_default_str();
    cmd->add_option("--grid", o.grid, "Computed tracks: one query point every GRID pixels")->capture_default_str();
    cmd->add_option("--query-every", o.query_every,
                    "Computed tracks: query points in every k-th frame (default: every frame up to --max-query-frames, "
                    "then spaced evenly)")
        ->check(CLI::Range(1, 100000));
    cmd->add_option("--max-query-frames", o.max_query_frames,
                    "Computed tracks without --query-every: at most this many query frames")
        ->capture_default_str()
        ->check(CLI::Range(1, 100000));
    cmd->add_flag("--no-tracks", [](int64_t) { o.compute_tracks = false; }, "Do not compute a motion prior");
    cmd->add_flag("--no-mask-occlusion", [](int64_t) { o.mask_occlusion = false; },
                  "Computed tracks do not end where they land inside another object's mask");
    cmd->add_flag("--motion-boundary,!--no-motion-boundary", o.motion_boundary,
                  "Computed tracks end at motion boundaries (flow gradient above 0.01 |flow|^2 + 0.002; on by "
                  "default, --no-motion-boundary switches it off)");
    cmd->add_flag("--lk-refine,!--no-lk-refine", o.lk_refine,
                  "Refine every chained step of the computed tracks by Lucas-Kanade from the flow's prediction (on by "
                  "default, --no-lk-refine switches it off)");
    cmd->add_flag("--object-flow,!--no-object-flow", o.object_flow,
                  "With masks: compute each object's flow on the object alone and use it on its mask where it "
                  "carries the mask better (on by default, --no-object-flow switches it off)");
    cmd->add_flag("--occlusion-order,!--no-occlusion-order", o.occlusion_order,
                  "With computed tracks: also write depth-order pairs from the flows' occlusions, which vgr fit's "
                  "occlusion-order term uses (off by default)");
    cmd->add_flag("--register-objects,!--no-register-objects", o.register_objects,
                  "With masks: register each object's motion between frames and correct the flow's (on by default, "
                  "--no-register-objects switches it off)");
    cmd->add_option("--max-colour-jump", o.max_colour_jump,
                    "Computed tracks end where the colour under them jumps by more than this CIE delta E between "
                    "frames (0: off)")
        ->capture_default_str()
        ->check(CLI::Range(0.0, 1000.0));
    cmd->add_flag("-q,--quiet", o.quiet, "No progress lines");
    add_device_option(cmd, device);  // prep's steps run on the CPU today; accepted for a uniform CLI
    cmd->callback([&action, cmd] {
        action = [cmd] {
            // --scale 0 would read as "no scale" (the source size): refused like any other factor <= 0.
            if (cmd->get_option("--scale")->count() > 0 && !(o.scale > 0)) throw InputError("--scale must be a positive number");
            install_interrupt_handlers();  // SIGINT / SIGTERM: the staging folder is removed, exit 130 / 143
            prep::run_prep(o);
            return 0;
        };
    });
}

}  // namespace vgr::app
