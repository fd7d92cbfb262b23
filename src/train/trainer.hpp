// Owns: the public face of the fit — fit() with its options and summary, and the output-folder check. It
// includes what callers need beside them: the configuration (train/config.hpp) and the initialisation
// (train/init.hpp). The step itself is train/fit_state.hpp.
#pragma once

#include <functional>
#include <string>

#include <nlohmann/json.hpp>

#include "model/model.hpp"
#include "train/config.hpp"
#include "train/init.hpp"
#include "train/scene.hpp"

namespace vgr {

struct FitOptions {
    std::string scene_dir, output_dir, device;
    TrainConfig config;
    bool resume = false;
    bool force = false;  // replace an earlier fit's folder at -o (emptied once everything is checked)
    bool quiet = false;
    // Asked after every step but the last (with the number of steps done); true stops the fit there as a
    // SIGINT does (host/interrupt.hpp, once its handlers are installed): a checkpoint is written and fit()
    // throws Interrupted. Empty: only a signal stops it.
    std::function<bool(int step)> stop;
};

struct FitSummary {
    double psnr = 0, ssim = 0, seconds = 0;
    int iterations = 0;
    size_t gaussians = 0;
    std::string device;
    int render_overflows = 0;  // training renders whose intersections passed the buffers (entries dropped)
};

// Runs the whole fit: writes log.jsonl, loss.png, checkpoints, the model and summary.json into the output
// folder (docs/formats.md). Throws InputError on bad input — every option, the output folder, the checkpoint
// (on resume: found, whole, made with the same options and scene), the device and the scene are checked
// before the output folder is created or anything computed — and Interrupted when stopped (FitOptions::stop
// or a signal) after writing a checkpoint.
FitSummary fit(const FitOptions& opts);

// True when a fresh fit may write into `dir`: it does not exist, is empty, or holds nothing but the scene
// folder being fitted (`vgr fit VIDEO -o DIR` prepares DIR/scene first).
bool output_folder_free(const std::string& dir, const std::string& scene_dir);
// Whether a fit may write into `dir` (see output_folder_free); InputError when it may not: --force with
// --resume, a non-empty folder without --force, or with --force a folder that is no fit's output (nothing else
// is ever deleted). True when `dir` is an earlier fit's folder that --force replaces.
bool check_fit_output(const std::string& dir, const std::string& scene_dir, bool resume, bool force);

}  // namespace vgr
