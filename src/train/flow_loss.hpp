// Owns: the pixel flow / track loss as device work (kernels/loss/flow.cl): for the query points of frame t1,
// the rendered position-at-t2 channels (divided by alpha) against where the track is at t2, the worst 2%
// dropped, and its gradient on the position channels. Results stay in device buffers (stats()).
#pragma once

#include <map>

#include "host/runtime.hpp"
#include "primitives/device_sort.hpp"

namespace vgr {

class FlowLoss {
public:
    // points: query points per track file ([T,points,4]); pixels with alpha below min_alpha hold no residual.
    FlowLoss(Runtime& rt, int width, int height, int frames, size_t points, float min_alpha);
    // tracks [T,N,4] of query frame t1; extras [C,H,W] and alpha [H,W] rendered at t1 (extras planes 0, 1:
    // the position at t2). stats() <- [loss before the weight, kept points, threshold, valid points];
    // v_extras planes 0, 1 += weight * dL/d(extras).
    void compute(int t1, int t2, const Buffer<float>& tracks, const Buffer<float>& extras, const Buffer<float>& alpha,
                 float weight, Buffer<float>& v_extras);
    const Buffer<float>& stats() const { return stats_; }  // [4]
    const Buffer<float>& residuals() const { return resid_; }  // [N] of the last compute (-1: not valid)

private:
    // The query points of frame t1 sorted by their pixel (built on the device at the first use of t1).
    struct PixelGroups {
        Buffer<uint32_t> keys, points;  // [N] sorted pixels (~0 last), the points in that order
    };
    const PixelGroups& pixel_groups(int t1, const Buffer<float>& tracks);

    Runtime& rt_;
    int W_, H_, T_;
    size_t npts_, wg_, groups_;
    float min_alpha_;
    DeviceSort sort_;
    Kernel k_res_, k_thr_, k_part_, k_finish_, k_keys_, k_grad_;
    Buffer<float> resid_, stats_, partials_;                  // [N], [4], [2,G]
    Buffer<uint32_t> keys_, index_, keys_tmp_, index_tmp_;    // [N] sort of the residuals
    std::map<int, PixelGroups> groups_by_frame_;
};

}  // namespace vgr
