// Owns: `vgr fit SCENE -o MODEL_DIR` — the command-line face of src/train/trainer.hpp. SCENE is a scene
// folder from `vgr prep`, or a video / frame folder, which is prepared into MODEL_DIR/scene first.
#include <filesystem>
#include <unistd.h>

#include "app/cli_util.hpp"
#include "app/commands.hpp"
#include "host/device.hpp"
#include "host/errors.hpp"
#include "host/interrupt.hpp"
#include "prep/prep.hpp"
#include "train/checkpoint.hpp"
#include "train/trainer.hpp"

namespace vgr::app {

void add_fit_command(CLI::App& app, Action& action) {
    auto* cmd = app.add_subcommand("fit", "Fit a Video Gaussian Representation to a scene (or a video)");
    static FitOptions o;
    static std::string input, config_file, size, frames;
    static bool quick = false;
    static bool no_depth = false, no_flow = false, no_arap = false, no_labels = false, no_features = false, no_gflow = false, no_gmask = false, no_mask_depth = false, no_order = false, no_occlusion_depth = false;
    static TrainConfig& c = o.config;
    static CLI::App* cmd_ptr = cmd;
    cmd->add_option("scene", input, "Scene folder from vgr prep, or a video / frame folder")->required();
    cmd->add_option("-o,--output", o.output_dir, "Model folder to write (must not exist, or be empty)")->required();
    add_device_option(cmd, o.device);
    cmd->add_option("--config", config_file, "JSON file of fit options (names as in docs/training.md)");
    cmd->add_flag("--quick", quick,
                  "A quicker fit: 2000 steps, at most 70000 Gaussians (about half the time, 1.5-3 dB lower; "
                  "--config, --iters and --max-gaussians still override)");
    cmd->add_option("--iters", c.iters, "Training steps")->capture_default_str();
    cmd->add_option("--seed", c.seed, "Random seed")->capture_default_str()->check(non_negative());
    cmd->add_option("--P", c.P, "Polynomial degree of the trajectories")->capture_default_str();
    cmd->add_option("--L", c.L, "Fourier terms of the trajectories (-1: by the clip's length, 8 to 16)")->capture_default_str();
    cmd->add_option("--L-rot", c.L_rot, "Fourier terms of the rotation's trajectory, at most L (-1: L; 0: polynomial only)")->capture_default_str();
    cmd->add_option("--init-gaussians", c.init_gaussians, "Gaussians to start from")->capture_default_str()->check(non_negative());
    cmd->add_option("--max-gaussians", c.max_gaussians, "Densification cap")->capture_default_str()->check(non_negative());
    cmd->add_option("--w-render", c.w_render, "Render loss weight")->capture_default_str();
    cmd->add_option("--w-depth", c.w_depth, "Depth loss weight")->capture_default_str();
    cmd->add_option("--w-flow", c.w_flow, "Flow / track loss weight")->capture_default_str();
    cmd->add_option("--w-arap", c.w_arap, "ARAP neighbour term weight")->capture_default_str();
    cmd->add_option("--w-gflow", c.w_gflow, "Per-Gaussian motion term weight")->capture_default_str();
    cmd->add_option("--w-gmask", c.w_gmask, "Per-Gaussian mask term weight (labelled Gaussians kept on their masks)")->capture_default_str();
    cmd->add_option("--w-smooth", c.w_smooth, "Smooth-trajectory term weight (squared acceleration over the clip)")->capture_default_str();
    cmd->add_option("--w-order", c.w_order, "Occlusion-order term weight (depth order from the prior's occlusions)")->capture_default_str();
    cmd->add_option("--w-mask-depth", c.w_mask_depth, "Metric depth term on the masks' layered depth (no depth prior; 0 = off)")->capture_default_str();
    cmd->add_option("--w-label", c.w_label, "Label (mask) loss weight")->capture_default_str();
    cmd->add_option("--w-feature", c.w_feature, "Feature loss weight")->capture_default_str();
    cmd->add_flag("--no-depth", no_depth, "Switch the depth loss off");
    cmd->add_flag("--no-flow", no_flow, "Switch the flow / track loss off");
    cmd->add_flag("--no-arap", no_arap, "Switch the ARAP neighbour term off");
    cmd->add_flag("--no-gflow", no_gflow, "Switch the per-Gaussian motion term off");
    cmd->add_flag("--no-gmask", no_gmask, "Switch the per-Gaussian mask term off");
    cmd->add_flag("--no-order", no_order, "Switch the occlusion-order term off");
    cmd->add_flag("--no-mask-depth", no_mask_depth, "Without a depth prior, do not derive a layered one from the masks");
    cmd->add_flag("--no-occlusion-depth", no_occlusion_depth,
                  "Without a depth prior and masks, do not derive a layered one from the motion prior's occlusions");
    cmd->add_flag("--no-labels", no_labels, "Switch the label loss off");
    cmd->add_flag("--no-features", no_features, "Switch the feature loss off");
    static bool deterministic = false;
    cmd->add_flag("--deterministic", deterministic,
                  "Bit-identical fits on a device: gradients summed in a fixed order even where float atomics exist");
    cmd->add_flag("--resume", o.resume,
                  "Continue from MODEL_DIR's last checkpoint (options not given are the checkpoint's; those given "
                  "must match it, except the checkpoint and log cadence)");
    cmd->add_flag("--force", o.force,
                  "Replace an earlier fit's folder at MODEL_DIR (emptied once every option, the scene and the device "
                  "are checked; never a folder that holds no fit)");
    cmd->add_option("--checkpoint-every", c.checkpoint_every, "Steps between checkpoints")->capture_default_str();
    cmd->add_option("--checkpoint-minutes", c.checkpoint_minutes,
                    "Minutes of wall time between checkpoints, besides --checkpoint-every (0: by steps only)")
        ->capture_default_str();
    cmd->add_option("--size", size, "When SCENE is a video or folder: working size WxH for the prep step");
    cmd->add_option("--frames", frames, "When SCENE is a video or folder: frame range A:B[:S] for the prep step");
    cmd->add_flag("-q,--quiet", o.quiet, "No progress output");
    cmd->callback([&action] {
        action = [] {
            namespace fs = std::filesystem;
            install_interrupt_handlers();  // SIGINT / SIGTERM: a checkpoint at the end of the step, exit 130 / 143
            // Every option, the checkpoint and the device are checked before anything is computed or written.
            // The options: the defaults, or on --resume the checkpoint's; then --quick; then --config; then those
            // typed.
            const fs::path out = fs::absolute(o.output_dir);
            TrainConfig base;
            if (o.resume && o.force) (void)check_fit_output(out.string(), "", true, true);  // refuses the pair
            if (quick && o.resume)
                throw InputError("--quick sets a new fit's schedule; a resumed fit keeps the one it started with "
                                 "(drop --quick)");
            if (o.resume) {
                const fs::path dir = find_checkpoint(out);
                base = checkpoint_config(read_checkpoint_state(dir), dir);
            }
            if (quick) base.apply_quick();
            if (!config_file.empty()) base.apply_json(read_json_file(config_file, "--config"), config_file);
            auto* me = cmd_ptr;
            auto keep = [&](const char* opt, auto field) {
                if (me->get_option(opt)->count() > 0) base.*field = c.*field;
            };
            keep("--iters", &TrainConfig::iters);
            keep("--seed", &TrainConfig::seed);
            keep("--P", &TrainConfig::P);
            keep("--L", &TrainConfig::L);
            keep("--L-rot", &TrainConfig::L_rot);
            keep("--init-gaussians", &TrainConfig::init_gaussians);
            keep("--max-gaussians", &TrainConfig::max_gaussians);
            keep("--w-render", &TrainConfig::w_render);
            keep("--w-depth", &TrainConfig::w_depth);
            keep("--w-flow", &TrainConfig::w_flow);
            keep("--w-arap", &TrainConfig::w_arap);
            keep("--w-gflow", &TrainConfig::w_gflow);
            keep("--w-gmask", &TrainConfig::w_gmask);
            keep("--w-smooth", &TrainConfig::w_smooth);
            keep("--w-order", &TrainConfig::w_order);
            keep("--w-mask-depth", &TrainConfig::w_mask_depth);
            keep("--w-label", &TrainConfig::w_label);
            keep("--w-feature", &TrainConfig::w_feature);
            keep("--checkpoint-every", &TrainConfig::checkpoint_every);
            keep("--checkpoint-minutes", &TrainConfig::checkpoint_minutes);
            if (no_depth) base.use_depth = false;
            if (no_flow) base.use_flow = false;
            if (no_arap) base.use_arap = false;
            if (no_gflow) base.use_gflow = false;
            if (no_gmask) base.use_gmask = false;
            if (no_order) base.use_order = false;
            if (no_mask_depth) base.depth_from_masks = false;
            if (no_occlusion_depth) base.depth_from_occlusions = false;
            if (no_labels) base.use_labels = false;
            if (no_features) base.use_features = false;
            if (deterministic) base.deterministic = true;
            c = base;
            try {
                c.validate();
            } catch (const InputError& e) {  // the start above --quick's cap: name the cap the user did not type
                if (!quick || c.max_gaussians != TrainConfig::kQuickMaxGaussians || c.init_gaussians <= c.max_gaussians)
                    throw;
                throw InputError(std::string(e.what()) + " (--quick sets max_gaussians to " +
                                 std::to_string(TrainConfig::kQuickMaxGaussians) + "; --max-gaussians raises it)");
            }
            (void)select_device(o.device);  // DeviceSelectionError listing the devices there are
            if (prep::is_scene_dir(input)) {
                o.scene_dir = input;
            } else {
                // A video or a frame folder: prepare it into MODEL_DIR/scene first.
                // (fit() accepts an output folder holding only this prepared scene; a scene left by an earlier
                // attempt is reused.)
                std::error_code ec;
                o.scene_dir = (out / "scene").string();
                const bool replace = check_fit_output(out.string(), o.scene_dir, o.resume, o.force);
                if (!prep::is_scene_dir(o.scene_dir) || replace) {  // --force prepares the video afresh
                    prep::PrepOptions p;
                    p.input = input;
                    p.output = (fs::temp_directory_path() / ("vgr-scene-" + std::to_string(::getpid()))).string();
                    p.size = size;
                    p.frames = frames;
                    p.quiet = o.quiet;
                    prep::run_prep(p);
                    fs::create_directories(out, ec);
                    if (replace) fs::remove_all(o.scene_dir, ec);
                    fs::rename(p.output, o.scene_dir, ec);
                    if (ec) {  // another file system: copy
                        fs::copy(p.output, o.scene_dir, fs::copy_options::recursive, ec);
                        fs::remove_all(p.output, ec);
                    }
                }
            }
            const auto s = fit(o);
            std::printf("psnr %.3f ssim %.4f gaussians %zu seconds %.1f\n", s.psnr, s.ssim, s.gaussians, s.seconds);
            return 0;
        };
    });
}

}  // namespace vgr::app
