// Owns: `vgr bench sweep` as a library function — the step bench over a range of Gaussian counts at one
// size and a range of sizes at one count, the fitted power law of the step's cost against each (least
// squares in log-log), device memory per Gaussian and per pixel (slopes of a straight-line fit), and the
// PNG plot of both series.
#pragma once

#include <string>
#include <vector>

#include <nlohmann/json.hpp>

#include "bench/step_bench.hpp"

namespace vgr::bench {

struct SweepOptions {
    std::vector<size_t> gaussians = {10000, 30000, 100000, 300000, 1000000};
    int gaussians_width = 256, gaussians_height = 256;  // size of the Gaussian-count series
    std::vector<std::pair<int, int>> sizes = {{128, 128}, {256, 256}, {512, 512}, {1280, 720}, {1920, 1080}};
    size_t sizes_gaussians = 50000;  // Gaussian count of the size series
    StepWorkload base;               // frames, features, repeats, warmup, seed
    std::string plot;                // PNG path ("" = none)
    bool quiet = false;
};

// Exponent b and factor a of y = a x^b fitted in log-log by least squares (needs two distinct x > 0).
std::pair<double, double> power_law(const std::vector<double>& x, const std::vector<double>& y);
// Slope and intercept of y = s x + c by least squares.
std::pair<double, double> straight_line(const std::vector<double>& x, const std::vector<double>& y);

// Keys: gaussians_series [{gaussians, width, height, step_ms, device_bytes}], sizes_series [...],
// exponent_gaussians, exponent_pixels, device_bytes_per_gaussian, device_bytes_per_pixel, plot.
nlohmann::json bench_sweep(const std::string& device, const SweepOptions& o);

// Draws the two series (log-log, points and fitted lines) into a PNG.
void plot_sweep(const nlohmann::json& sweep, const std::string& path);

}  // namespace vgr::bench
