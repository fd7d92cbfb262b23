// Owns: propagating a one-frame appearance edit through the clip (docs/editing.md): reading the repainted
// frame and its mask, the edited region (the mask, or where the repainted frame differs from both the model's
// render and the scene's frame, dilated), the Gaussians composited there, and the device re-fit of only their
// colours (kernels/edit/recolor.cl, Adam of src/train/adam.hpp); every other value stays bit for bit.
#pragma once

#include <cstdint>
#include <string>
#include <vector>

#include "host/runtime.hpp"
#include "model/model.hpp"

namespace vgr::serve {

struct AppearanceOptions {
    // A pixel is edited where the repainted frame differs from the render (and from the scene's frame, when
    // known) by more than this in some channel (16 of 255 levels: above 8-bit rounding and mild re-encoding).
    float threshold = 16.f / 255.f;
    int dilate = 2;            // the difference region grows by this many pixels (a (2r+1)^2 square)
    float min_weight = 0.01f;  // a Gaussian is selected when its compositing weight at a region pixel reaches this
    int max_pairs = 256;       // (Gaussian, weight) pairs read per region pixel, front to back
    int steps = 300;           // Adam steps on the selected colours
    float lr0 = 1e-2f, lr1 = 1e-3f;  // Adam's learning rate, log-linear from lr0 to lr1 over the steps
};

// One appearance edit, read and checked.
struct AppearanceInput {
    int frame = 0;
    std::vector<float> edited;       // [3,H,W] the repainted frame in [0,1]
    std::vector<uint8_t> mask;       // [H,W] 1 = edited; empty: the region comes from the difference
    std::vector<float> scene_frame;  // [3,H,W] the scene's frame; empty when the scene is unknown
};

struct AppearanceReport {
    size_t region_pixels = 0;  // pixels of the edited region
    size_t selected = 0;       // Gaussians whose colours were re-fitted
    bool used_scene = false;   // the difference region also compared with the scene's frame
    double region_rmse_before = 0, region_rmse_after = 0;  // render vs repainted frame in the region
    double outside_rmse_after = 0;  // render vs the original render outside the region (the re-fit's leak)
};

// The repainted frame as [3,H,W] (grey replicated, alpha dropped); InputError naming the file and both sizes
// when it is not W x H, or naming the file when it cannot be read.
std::vector<float> read_edit_image(const std::string& path, int width, int height);
// A mask: 1 where any colour channel is non-zero; InputError on another size, a read failure or no pixel set.
std::vector<uint8_t> read_edit_mask(const std::string& path, int width, int height);
// The scene's frame t as [3,H,W], or empty when the scene has no such frame at W x H.
std::vector<float> read_scene_frame(const std::string& scene_dir, int frame, int width, int height);

// 1 where edited differs from render by more than threshold in some channel, and (when scene is not empty)
// from scene too. All [3,H,W].
std::vector<uint8_t> difference_region(const std::vector<float>& edited, const std::vector<float>& render,
                                       const std::vector<float>& scene, int width, int height, float threshold);
// The region grown by r pixels in x and y (a square structuring element).
std::vector<uint8_t> dilate_region(const std::vector<uint8_t>& region, int width, int height, int r);

// Re-fits the colours of the Gaussians drawn in the edited region of in.frame so that the render there
// matches in.edited while the rest of that frame keeps the model's own render; only those colours change.
// InputError when the region is empty or selects no Gaussian.
AppearanceReport edit_appearance(Runtime& rt, HostModel& m, const AppearanceInput& in, const AppearanceOptions& o = {});

// The kernels of kernels/edit/recolor.cl on device buffers (sizes checked).
class RecolorKernels {
public:
    RecolorKernels(Runtime& rt, int width, int height);
    // err [H,W] <- sum over channels of (x - y)^2; x, y [3,H,W].
    void error(const Buffer<float>& x, const Buffer<float>& y, Buffer<float>& err);
    // v_x [3,H,W] <- 2 scale (x - y).
    void error_bwd(const Buffer<float>& x, const Buffer<float>& y, float scale, Buffer<float>& v_x);
    // v [N,width] <- 0 in the rows i with selected[i] == 0.
    void mask_rows(const Buffer<uint8_t>& selected, size_t n, int width, Buffer<float>& v);

private:
    Runtime& rt_;
    size_t hw_, wg_;
    Kernel k_err_, k_err_bwd_, k_mask_;
};

}  // namespace vgr::serve
