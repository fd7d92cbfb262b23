// Owns: measuring the optical-flow methods and the chained tracks against known motion — real frames
// warped by synthetic flow fields whose ground truth is exact (`vgr bench flow`).
#pragma once

#include <string>
#include <vector>

#include <opencv2/core.hpp>

#include "prep/flow.hpp"

namespace vgr::prep {

struct FlowScore {
    std::string method, motion;
    double epe = 0;        // mean end-point error (pixels) over pixels whose true target is inside the image
    double outliers = 0;   // fraction with error > 3 px
    double ms = 0;         // wall time of one flow
};

struct TrackScore {
    std::string method;
    int frames = 0;
    double epe_last = 0;     // mean error at the last frame, visible tracks only
    double epe_mid = 0;      // at the middle frame
    double visible_last = 0; // fraction of query points still visible at the last frame
};

// The synthetic motions (name, per-pixel ground truth) for an image of size W x H.
std::vector<std::pair<std::string, cv::Mat>> synthetic_motions(int W, int H, unsigned seed);
// I1(p) = I0(p + G(p)): flow from I1 to I0 is exactly G.
cv::Mat warp_backward(const cv::Mat& rgb8, const cv::Mat& G);

std::vector<FlowScore> evaluate_flow(const cv::Mat& rgb8, const std::vector<FlowMethod>& methods, unsigned seed);
TrackScore evaluate_tracks(const cv::Mat& rgb8, FlowMethod method, int frames, int grid, unsigned seed);

}  // namespace vgr::prep
