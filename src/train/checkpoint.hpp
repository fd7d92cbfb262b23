// Owns: the fit's checkpoint (MODEL_DIR/checkpoint, docs/formats.md): the model, the Adam moments, the
// densification statistics, the ARAP nodes and neighbours and state.json (step, RNG, frame order, options),
// written atomically, and read back so that a resumed fit continues exactly as the uninterrupted one.
#pragma once

#include <filesystem>
#include <random>
#include <string>
#include <vector>

#include <nlohmann/json.hpp>

#include "model/model.hpp"
#include "train/config.hpp"
#include "train/fit_state.hpp"

namespace vgr {

// What a resumed fit starts from.
struct Checkpoint {
    nlohmann::json state;  // state.json
    HostModel model;
    int step = 0;
    std::mt19937 rng;
    std::vector<int> order;
    std::string how;  // how the fit was initialised
    double seconds = 0;  // training time before the checkpoint
};

// Reads dir (a checkpoint folder): state.json and the model. Throws InputError on a bad file.
Checkpoint read_checkpoint(const std::filesystem::path& dir);
// Restores the Adam moments, densification statistics and ARAP neighbours of the checkpoint in `dir` into
// st (built from the checkpoint's model). A checkpoint without the statistics or neighbours (written before
// they were saved) starts them afresh.
void restore_checkpoint(Runtime& rt, FitState& st, const std::filesystem::path& dir, const nlohmann::json& state);
// Writes the checkpoint of step `step` into out/checkpoint: built in out/checkpoint.tmp, then renamed.
void write_checkpoint(Runtime& rt, FitState& st, const std::filesystem::path& out, int step, const std::mt19937& rng,
                      const std::vector<int>& order, const TrainConfig& cfg, const std::string& how, double seconds);

}  // namespace vgr
