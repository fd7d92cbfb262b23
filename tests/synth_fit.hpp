// Owns: the tests' small fitted synthetic clip — a `vgr synth` clip written into DIR/syn, prepared into
// DIR/scene (optionally from every k-th frame) and fitted into DIR/fit with a short test configuration.
#pragma once

#include <filesystem>
#include <string>

#include "eval/synth.hpp"
#include "prep/prep.hpp"
#include "train/trainer.hpp"

namespace vgr::test {

// A short fit of a small clip: P = L = 2, 3000 Gaussians growing to 6000 from step 100, 128 ARAP nodes.
inline TrainConfig small_fit_config(int iters) {
    TrainConfig c;
    c.iters = iters, c.P = 2, c.L = 2, c.init_gaussians = 3000, c.max_gaussians = 6000, c.densify_from = 100;
    c.densify_every = 50, c.arap_nodes = 128, c.checkpoint_every = 1000;
    return c;
}

// Writes the clip, prepares it (`frames`: prep's A:B:S selection, empty for all) and fits it.
inline void synth_prep_fit(const std::filesystem::path& d, const eval::SynthOptions& so, const TrainConfig& c,
                           const std::string& frames = {}) {
    eval::write_synth(so, (d / "syn").string());
    prep::PrepOptions po;
    po.input = (d / "syn").string();
    po.output = (d / "scene").string();
    po.frames = frames;
    po.quiet = true;
    prep::run_prep(po);
    FitOptions fo;
    fo.scene_dir = (d / "scene").string();
    fo.output_dir = (d / "fit").string();
    fo.quiet = true;
    fo.config = c;
    fit(fo);
}

}  // namespace vgr::test
