// Owns: the fit's checkpoint (MODEL_DIR/checkpoint, docs/formats.md "Fit folder" and docs/training.md
// "Checkpoints and resuming"): the model, the Adam moments, the densification statistics, the ARAP nodes and
// neighbours and state.json (the manifest: step, RNG, frame order, options, the scene's identity, every
// file's CRC-32), written so that a crash at any moment leaves one whole checkpoint that --resume finds, and
// read back — every checksum verified, the scene and the options compared with the resuming command's — so
// that a resumed fit continues exactly as the uninterrupted one.
#pragma once

#include <filesystem>
#include <random>
#include <string>
#include <vector>

#include <nlohmann/json.hpp>

#include "model/model.hpp"
#include "train/config.hpp"
#include "train/fit_state.hpp"
#include "train/scene.hpp"

namespace vgr {

// The checkpoint format version write_checkpoint writes and read_checkpoint_state accepts (state.json
// `version`). 1: before format, scene identity and checksums (not resumed).
constexpr int kCheckpointVersion = 2;

// What a resumed fit starts from.
struct Checkpoint {
    std::filesystem::path dir;
    nlohmann::json state;  // state.json
    HostModel model;
    int step = 0;
    std::mt19937 rng;
    std::vector<int> order;
    std::string how;  // how the fit was initialised
    double seconds = 0;  // training time before the checkpoint
};

// The checkpoint --resume continues from in the fit folder `out`: checkpoint/ when it is whole (its
// state.json, written last, is there), else checkpoint.old/ (the previous one, kept while a save replaces
// it), with `note` saying so. InputError when neither is whole.
std::filesystem::path find_checkpoint(const std::filesystem::path& out, std::string* note = nullptr);
// state.json of checkpoint folder `dir`, its format, version and fields checked (InputError naming the file).
nlohmann::json read_checkpoint_state(const std::filesystem::path& dir);
// The options a checkpoint was made with (state.json `config`).
TrainConfig checkpoint_config(const nlohmann::json& state, const std::filesystem::path& dir);

// The scene's identity a checkpoint records: width, height, frames and the CRC-32 of SCENE/scene.json.
nlohmann::json scene_identity(const std::string& scene_dir, const Scene& s);
// InputError "--resume: the checkpoint was made with KEY=A, this command asks for KEY=B" for the first
// option that differs (except those TrainConfig::may_change_on_resume), and likewise for the scene.
void check_resume_config(const TrainConfig& checkpoint, const TrainConfig& cfg);
void check_resume_scene(const nlohmann::json& state, const nlohmann::json& identity, const std::string& scene_dir);

// Reads checkpoint folder `dir`: state.json and the model (checksums verified). InputError on a bad file.
Checkpoint read_checkpoint(const std::filesystem::path& dir);
// Restores the Adam moments, densification statistics and ARAP neighbours of the checkpoint `c` into st
// (built from the checkpoint's model), verifying each file's checksum.
void restore_checkpoint(Runtime& rt, FitState& st, const Checkpoint& c);

// Writes the checkpoint of step `step` into out/checkpoint: built in out/checkpoint.tmp (state.json last,
// every file flushed to the disk), then the current checkpoint is renamed checkpoint.old, checkpoint.tmp
// renamed checkpoint, and checkpoint.old removed. Test hooks (environment, used by tests only):
// VGR_TEST_CHECKPOINT_PAUSE_MS=MS sleeps MS ms at every stage of every save; VGR_TEST_CHECKPOINT_KILL=
// STAGE@STEP sends the process SIGKILL when the save of step STEP reaches STAGE — `model` (the model is in
// checkpoint.tmp), `arrays` (every array is), `manifest` (state.json is), `rotated` (checkpoint is renamed
// checkpoint.old) or `renamed` (checkpoint.tmp is renamed checkpoint; checkpoint.old not yet removed).
void write_checkpoint(Runtime& rt, FitState& st, const std::filesystem::path& out, int step, const std::mt19937& rng,
                      const std::vector<int>& order, const TrainConfig& cfg, const std::string& how, double seconds,
                      const nlohmann::json& scene);

}  // namespace vgr
