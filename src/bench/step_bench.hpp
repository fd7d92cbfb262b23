// Owns: `vgr bench step` and `vgr bench fps` as library functions — the synthetic workload (a scene in
// memory with every prior a fit uses: frames, depth, one object mask, features, computed-style tracks; a
// random model of the requested size) or a real one (a prepared scene and its fitted model), the timing of whole training steps (wall time without stage syncs,
// then per stage with them, and profiling events per kernel), densification timed apart, and the
// rendering rate. Results are the JSON documented in docs/formats.md ("Benchmark results").
#pragma once

#include <cstdint>
#include <string>

#include <nlohmann/json.hpp>

#include "host/runtime.hpp"
#include "train/config.hpp"
#include "train/scene.hpp"

namespace vgr::bench {

struct StepWorkload {
    int width = 256, height = 256;
    size_t gaussians = 10000;
    int frames = 10;
    int features = 0;      // feature channels of the scene (0: none)
    int objects = 1;       // object masks (label channels)
    bool depth = true;     // a depth prior
    int grid = 8;          // track query points every `grid` pixels
    int query_every = 0;   // tracks from every k-th frame (0: as vgr prep, at most max_query_frames)
    int max_query_frames = 50;
    uint32_t seed = 1;
    int warmup = 3, repeats = 10;
    nlohmann::json config = nlohmann::json::object();  // fit options over the bench's (vgr bench step --config)
    // A real workload instead of the synthetic one (vgr bench step --scene, --model): a scene folder of vgr
    // prep, and a model folder of vgr fit on it (empty: the model a fit of the scene starts from). Size,
    // frames and Gaussians then come from them.
    std::string scene_dir, model_dir;
};

// The query-frame spacing of the workload's tracks.
int query_every(const StepWorkload& w);
// Throws InputError on sizes out of range (the synthetic workload's; a real one is checked when loaded).
void check_workload(const StepWorkload& w);

// The workload's scene: a textured background moving right and a disc moving left in front of it, exact
// tracks of the background grid (hidden where the disc covers them), depth, the disc's mask, smooth features.
Scene synthetic_scene(const StepWorkload& w);

// The training configuration the bench uses: the fit's defaults (flow, Gaussian motion, ARAP on), or with a
// model the options it was fitted with (its model.json), then the workload's `config`
// (TrainConfig::apply_json; InputError on an unknown or bad option). Learning rates stay at their start.
TrainConfig bench_train_config(const StepWorkload& w);

// Times whole training steps on rt (which must have been made with profiling on to get per-kernel times).
// JSON keys: step_ms (median wall time of a step), step_wall_ms {min, median, max}, stages [{stage,
// wall_ms, kernel_ms, kernels [...]}], kernels [{stage, name, launches, median_ms, min_ms, max_ms}],
// densify_ms, setup_ms, host_waits_per_step, device_bytes, device_bytes_per_gaussian, ...
// per_stage: a second run with the queue finished at every stage change, for wall time per stage.
nlohmann::json bench_step(const std::string& device, const StepWorkload& w, bool per_stage = true);

// Rendering frames per second of a random model of w.gaussians at w.width x w.height (one forward per
// frame at successive times, colour only; also with the frame read back to the host). Keys: fps,
// fps_with_readback, frame_ms {..}, kernels [...].
nlohmann::json bench_fps(const std::string& device, const StepWorkload& w);

}  // namespace vgr::bench
