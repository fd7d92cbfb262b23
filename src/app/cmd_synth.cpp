// Owns: `vgr synth NAME -o DIR` — the command-line face of src/eval/synth.hpp (synthetic clips with exact
// ground truth in the VGR layout).
#include <cstdio>

#include "app/cli_util.hpp"
#include "app/commands.hpp"
#include "eval/synth.hpp"

namespace vgr::app {

void add_synth_command(CLI::App& app, Action& action) {
    auto* cmd = app.add_subcommand("synth", "Write a synthetic clip with exact ground truth (frames, masks, depth, "
                                            "tracks) in the VGR layout");
    static eval::SynthOptions o;
    static std::string output, size = "160x120";
    static bool quiet = false;
    cmd->add_option("name", o.name, "Scene: layers, pan or cross")->capture_default_str();
    cmd->add_option("-o,--output", output, "Folder to create (must not exist, or be empty)")->required();
    cmd->add_option("--seed", o.seed, "Seed of the scene's layout, textures and motion")->capture_default_str()->check(non_negative());
    cmd->add_option("--size", size, "Frame size WxH")->capture_default_str();
    cmd->add_option("--frames", o.frames, "Frames of the clip (>= 2)")->capture_default_str();
    cmd->add_option("--substeps", o.substeps, "Render K frames per clip frame: (frames - 1) K + 1 frames, for "
                                              "measuring frame interpolation")
        ->capture_default_str();
    cmd->add_option("--exact-prior", o.exact_prior,
                    "Also write the exact motion prior (bootstapir/, picked up by vgr prep): a query point every N px "
                    "of every frame, followed exactly (an upper bound for what a better prior gives)");
    cmd->add_flag("--force", o.force, "Replace an existing synth folder (once the new one is written)");
    cmd->add_flag("-q,--quiet", quiet, "No summary line");
    cmd->callback([&action] {
        action = [] {
            parse_size(size, "--size", o.width, o.height);
            eval::write_synth(o, output);
            if (!quiet)
                std::fprintf(stderr, "synth: wrote %s (%s, %dx%d, %d frames)\n", output.c_str(), o.name.c_str(),
                             o.width, o.height, (o.frames - 1) * o.substeps + 1);
            return 0;
        };
    });
}

}  // namespace vgr::app
