// Owns: `vgr eval MODEL --json OUT.json` — the command-line face of src/eval/evaluate.hpp.
#include <cstdio>
#include <filesystem>
#include <sstream>

#include "app/cli_util.hpp"
#include "app/commands.hpp"
#include "eval/evaluate.hpp"
#include "host/errors.hpp"
#include "model/model.hpp"
#include "train/scene.hpp"

namespace vgr::app {

// cmd_track.cpp
eval::OcclusionRule parse_occlusion_rule(const std::string& s);
void add_readout_options(CLI::App* cmd, eval::TrackOptions& o, std::string& occlusion, std::string& blend);
void check_readout_options(const std::string& occlusion, const std::string& blend, eval::TrackOptions& o);

void add_eval_command(CLI::App& app, Action& action) {
    auto* cmd = app.add_subcommand("eval", "Image quality, tracking (TAP-Vid metrics), labels and mask adherence of a fitted model");
    static std::string model, scene, gt, json, baseline, device, occlusion, blend;
    static eval::TrackOptions to;
    static bool quiet = false;
    cmd->add_option("model", model, "Fit folder (MODEL_DIR) or its model/ folder")->required();
    cmd->add_option("--scene", scene, "Scene folder the model was fitted to (default: MODEL_DIR/scene or summary.json's)");
    cmd->add_option("--gt-tracks", gt, "Ground-truth tracks, TAP-Vid .npz (default: the scene source's gt_tracks.npz)");
    cmd->add_option("--baseline", baseline, "Also score baselines on the same queries: lk (OpenCV Lucas-Kanade), prior (the scene's own motion prior), or lk,prior");
    cmd->add_option("--json", json, "Write the results here (docs/formats.md)")->required();
    add_readout_options(cmd, to, occlusion, blend);
    cmd->add_flag("-q,--quiet", quiet, "No progress output");
    add_device_option(cmd, device);
    cmd->callback([&action] {
        action = [] {
            eval::EvalOptions o;
            o.gt_tracks = gt;
            o.quiet = quiet;
            o.track = to;
            check_readout_options(occlusion, blend, o.track);
            {
                std::stringstream ss(baseline);
                std::string b;
                while (std::getline(ss, b, ',')) {
                    if (b == "lk") o.baseline_lk = true;
                    else if (b == "prior") o.baseline_prior = true;
                    else if (!b.empty()) throw InputError("--baseline '" + b + "': the baselines are lk and prior (comma-separated)");
                }
            }
            if (!gt.empty() && !std::filesystem::is_regular_file(gt)) throw InputError("--gt-tracks " + gt + " does not exist");
            const std::string mdir = model_folder(model);
            const HostModel m = load_model(mdir);
            const std::string sdir = fitted_scene_folder(model, scene);
            Scene s;
            if (!sdir.empty()) s = load_scene(sdir);
            else if (!quiet) std::fprintf(stderr, "eval: no scene found (give --scene): image metrics skipped\n");
            Runtime rt(device);
            auto j = eval::evaluate_model(rt, m, sdir.empty() ? nullptr : &s, o);
            j["model"] = std::filesystem::absolute(mdir).string();
            if (!sdir.empty()) j["scene"] = std::filesystem::absolute(sdir).string();
            write_file_atomic(json, j.dump(2) + "\n");
            return 0;
        };
    });
}

}  // namespace vgr::app
