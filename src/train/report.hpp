// Owns: what a fit reports (docs/formats.md): log.jsonl (one line per logged step, trimmed to the
// checkpoint on resume), the progress line on stderr, loss.png (loss and PSNR curves), the preview
// render_mid.png and summary.json.
#pragma once

#include <filesystem>
#include <fstream>
#include <string>
#include <utility>
#include <vector>

#include <nlohmann/json.hpp>

#include "host/device.hpp"
#include "train/config.hpp"
#include "train/scene.hpp"
#include "train/trainer.hpp"

namespace vgr {

// printf-style formatting of one number.
std::string fmt(const char* f, double v);
// "1m05s", "42s", "?" for a negative or infinite time.
std::string duration(double seconds);

// Writes a JSON file through a temporary file and a rename.
void write_json_atomic(const std::filesystem::path& path, const nlohmann::json& j);

class FitLog {
public:
    // Opens out/log.jsonl: on resume the lines up to step `start` are kept (and their curve points), the
    // rest dropped; otherwise it starts empty.
    FitLog(const std::filesystem::path& out, bool resume, int start);
    // One log line for `step` from the losses [l1, ssim, mse, depth, flow, label, feature, arap, gflow]
    // (fewer than 8 values: nothing).
    void add(int step, const std::vector<float>& v, size_t gaussians, double seconds);
    void close() { log_.close(); }
    // (step, [l1, ssim, mse]) of every line.
    const std::vector<std::pair<int, std::vector<float>>>& curve() const { return curve_; }

private:
    std::ofstream log_;
    std::vector<std::pair<int, std::vector<float>>> curve_;
};

// The progress line (carriage return, no newline) for `step` of `iters` at `rate` steps per second.
void print_progress(int step, int iters, double rate, const std::vector<float>& v, size_t gaussians);
// Loss and PSNR curves as a PNG (OpenCV drawing).
void write_curve(const std::filesystem::path& path, const std::vector<std::pair<int, std::vector<float>>>& log);
// A planar [3,H,W] render in [0, 1] as an 8-bit PNG.
void write_preview(const std::filesystem::path& path, const std::vector<float>& planar, int width, int height);

// summary.json: the fit's result, timings, device, scene and its priors, initialisation, per-frame PSNR and
// the options.
void write_summary(const std::filesystem::path& out, const FitSummary& sum, double train_seconds,
                   const DeviceInfo& device, const std::string& scene_dir, const Scene& scene, const std::string& how,
                   const std::vector<double>& per_frame_psnr, const TrainConfig& cfg);

}  // namespace vgr
