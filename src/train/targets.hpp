// Owns: the fit's per-frame targets on the device in a compact form — frames as 8 bits per channel, masks as
// 8-bit object ids, features as 16-bit floats at their own (usually lower) size — and their expansion into
// the float planes the losses read, one frame at a time into buffers the step reuses (kernels/train/targets.cl).
// Memory then grows by 3 + 1 + 2 D (fh fw / H W) bytes per frame-pixel instead of 4 (3 + objects + D).
#pragma once

#include <cstdint>
#include <vector>

#include "host/runtime.hpp"
#include "train/scene.hpp"

namespace vgr {

// IEEE half of a float, rounded to nearest even (inf/NaN kept; values past the half range become inf).
uint16_t float_to_half(float f);
float half_to_float(uint16_t h);

class FrameTargets {
public:
    // labels: object planes to expand (0: none); features: whether to upload the scene's features.
    FrameTargets(Runtime& rt, const Scene& s, int labels, bool features);
    // [3,H,W] floats of frame t (expanded into a reused buffer; valid until the next call of the same kind).
    const Buffer<float>& frame(int t);
    const Buffer<float>& labels(int t);    // [labels,H,W] one-hot
    const Buffer<float>& features(int t);  // [D,H,W] sampled to the working size
    // Device bytes of the compact per-frame arrays.
    long long resident_bytes() const { return resident_; }

private:
    Runtime& rt_;
    int W_, H_, objects_ = 0, D_ = 0, fw_ = 0, fh_ = 0;
    size_t wg_;
    Kernel k_rgb_, k_labels_, k_feat_;
    std::vector<Buffer<uint8_t>> rgb8_, ids_;
    std::vector<Buffer<uint16_t>> feat16_;
    Buffer<float> frame_, labels_, features_;
    int frame_t_ = -1, labels_t_ = -1, features_t_ = -1;
    long long resident_ = 0;
};

}  // namespace vgr
