// Owns: the classical motion prior — dense optical flow between frames with OpenCV (DIS, Farneback and the
// opencv_contrib optflow methods), forward-backward consistency (occlusion and confidence), and long-range
// tracks chained through the flow on a pixel grid. All coordinates are pixels of the working size,
// pixel centres at integers (docs/conventions.md).
#pragma once

#include <opencv2/core.hpp>
#include <string>
#include <vector>

namespace vgr::prep {

enum class FlowMethod { DisUltrafast, DisFast, DisMedium, Farneback, DeepFlow, DualTVL1, PCAFlow, SparseToDense, Rlof };

// "dis-medium" etc.; throws InputError listing the names on an unknown one.
FlowMethod flow_method_from_name(const std::string& name);
std::string flow_method_name(FlowMethod m);
std::vector<FlowMethod> all_flow_methods();

// The smallest frame side each method takes. OpenCV 4.6 fails below these, measured on random frames: RLOF
// under about 40 px throws std::bad_alloc, or without a memory limit grows until the process is killed (a
// 20x20 clip took a 24 GB machine); PCAFlow corrupts the heap at 48x64 (abort) and throws below; sparse-to-
// dense crashes (SIGSEGV) at 8x8; DIS refuses under 12. compute_flow refuses a smaller frame (InputError),
// and prep a smaller working size before anything is written.
int flow_min_side(FlowMethod m);
// The one refusal of that rule: InputError "OPTION NAME needs frames of at least MxM px (OpenCV's fails below),
// not WxH" + advice, where min(w, h) < flow_min_side(method).
void require_flow_size(FlowMethod method, int w, int h, const std::string& option, const std::string& advice = "");
// Dense flow from a to b (8-bit RGB frames, same size): CV_32FC2, flow(p) = where p of a lands in b, minus p.
cv::Mat compute_flow(const cv::Mat& a_rgb8, const cv::Mat& b_rgb8, FlowMethod method);

// Forward-backward check of fwd (a->b) against bwd (b->a): per pixel of a, err = |fwd(p) + bwd(p + fwd(p))|;
// occluded where err^2 > alpha (|fwd|^2 + |bwd|^2) + beta or p + fwd(p) leaves the image; confidence =
// exp(-err^2 / (2 sigma^2)) where not occluded, 0 where occluded. With motion_boundary, also "occluded"
// (a chained track ends) at motion boundaries, Sundaram et al.'s second criterion: where
// |grad u|^2 + |grad v|^2 > boundary_alpha |fwd|^2 + boundary_beta (central differences of fwd), since
// smoothed flow there carries points of one surface with the other.
struct Consistency {
    cv::Mat confidence;   // CV_32F [H,W] in [0,1]
    cv::Mat occluded;     // CV_8U [H,W], 1 = occluded
    cv::Mat fb_occluded;  // CV_8U [H,W], 1 = occluded by the forward-backward test alone (no motion boundary)
};
struct ConsistencyParams {
    double alpha = 0.01, beta = 0.5, sigma = 1.0;
    bool motion_boundary = false;
    double boundary_alpha = 0.01, boundary_beta = 0.002;
};
Consistency forward_backward(const cv::Mat& fwd, const cv::Mat& bwd, const ConsistencyParams& p = {});

// Bilinear sample of a CV_32FC2 / CV_32F field at (x, y), clamped to the border.
cv::Vec2f sample2(const cv::Mat& f, float x, float y);
float sample1(const cv::Mat& f, float x, float y);

// Tracks from one query frame q: N query points on a grid every `grid` pixels (offset grid/2), followed
// through the consecutive flows in both directions until they are occluded or leave the image.
// data [T, N, 4]: x, y, visible (0/1), confidence (min of the per-step confidences along the chain).
struct QueryTracks {
    int query_frame = 0;
    int frames = 0;
    int points = 0;
    std::vector<float> data;
};
// fwd[t]: flow t->t+1 (T-1 of them), bwd[t]: flow t+1->t, cons_fwd[t] / cons_bwd[t] their checks.
// ids (optional, [T] CV_8U object-id masks): a track also ends where it lands inside another object's
// region — the id at its pixel and at the four pixels beside it all differ from the id at its query point —
// the occlusion (or the occluder's capture of a chained track) that the forward-backward check misses where
// the flow of the background is smoothed into the occluder's.
// lab (optional, [T] CV_32FC3 CIE Lab frames, smoothed): a track also ends where the colour under it jumps
// by more than max_delta_e (CIE76) from one frame to the next, the capture by an occluder that neither the
// forward-backward check nor (without masks) the ids see.
// grey (optional, [T] CV_8U frames): every step is refined by pyramidal Lucas-Kanade started at the flow's
// prediction, kept where it converges, moves the prediction less than 1 px and tracks back within 0.1 px.
QueryTracks chain_tracks(int q, int grid, const std::vector<cv::Mat>& fwd, const std::vector<cv::Mat>& bwd,
                         const std::vector<Consistency>& cons_fwd, const std::vector<Consistency>& cons_bwd,
                         const std::vector<cv::Mat>* ids = nullptr, const std::vector<cv::Mat>* lab = nullptr,
                         float max_delta_e = 0.f, const std::vector<cv::Mat>* grey = nullptr);
// Objects' motion registered (issue 8): for each object id k of ids_a (CV_8U, > 0) with at least min_pixels
// pixels in both frames, the affine part of `flow` (a -> b) inside k's mask — its least-squares fit over the
// mask eroded by 2 px — is replaced by the affine warp that aligns the object's pixels of grey_a with grey_b
// (ECC, Evangelidis and Psarakis 2008, started at the flow's fit), where that warp carries k's mask onto
// ids_b's at least as well as the flow's fit does (IoU). Dense flow smooths a small or weakly textured
// object's motion towards its background's; the whole object's pixels register it. The flow's non-affine
// part (deformation) stays. Returns how many objects were seen and corrected, and each corrected object's
// registered translation.
struct ObjectRegistration {
    int objects = 0, registered = 0;
    // (object id, its registered translation a -> b) where the correction was made and the translation
    // also carries the mask as well as the centroids' shift does (register_objects)
    std::vector<std::pair<int, cv::Point2d>> motion;
};
ObjectRegistration register_objects(cv::Mat& fwd, cv::Mat& bwd, const cv::Mat& grey_a, const cv::Mat& grey_b,
                                    const cv::Mat& ids_a, const cv::Mat& ids_b, int min_pixels = 64);
// Objects' own flow (issue 8; docs/prep.md "Objects' own flow"). Dense flow over the whole frame smooths an
// object's motion into its background's (libby: the dog's pixels take most of the camera's pan). For each
// object id k with at least min_pixels pixels in both frames, the flow a -> b is also computed on the object
// alone: both frames cropped to the union of k's two bounding boxes (plus a margin of 0.3 of its larger side,
// at least 16 px), every pixel outside k's own mask set to a grey far from the object's mean grey (0 or 255).
struct ObjectFlow {
    int id = 0;
    cv::Rect box;   // the crop, in pixels of the frame
    cv::Mat flow;   // CV_32FC2 [box], a -> b
};
// grey_a, grey_b: CV_8U frames (the flow methods' own grey conversion of the RGB frames).
std::vector<ObjectFlow> object_flows(const cv::Mat& grey_a, const cv::Mat& grey_b, const cv::Mat& ids_a,
                                     const cv::Mat& ids_b, FlowMethod method, int min_pixels = 64);
// Puts the objects' own flows (fwd_objects: a -> b, bwd_objects: b -> a, from object_flows) into the dense
// flows on each object's mask (fwd on ids_a == k, bwd on ids_b == k), both directions or neither: where the
// object's flows carry its mask onto the other frame's at least as well as the dense flows do (the share of
// the mask's pixels that land on the other mask, within 0.01), in both directions. Returns how many objects
// took their own flow.
int apply_object_flows(cv::Mat& fwd, cv::Mat& bwd, const std::vector<ObjectFlow>& fwd_objects,
                       const std::vector<ObjectFlow>& bwd_objects, const cv::Mat& ids_a, const cv::Mat& ids_b);
// The smoothed Lab frames chain_tracks' colour check reads (3x3 box filter of the 8-bit RGB frames).
std::vector<cv::Mat> lab_frames(const std::vector<cv::Mat>& rgb8);

}  // namespace vgr::prep

namespace vgr::prep {

// Depth order from occlusions (issue 8; docs/prep.md "Occlusion order"). Where a surface is about to be
// covered, the pixels it loses are behind the surface that covers them. For a pixel p of frame t whose flow
// to t + 1 fails the forward-backward check (default ConsistencyParams, no motion-boundary test) but which was
// seen from t - 1, its motion from t - 1 (the backward flow at p, reversed) says where it would be at t + 1;
// what is seen there at t + 1 came from q = that point + the backward flow there, the covering surface at t.
// Symmetrically for a pixel just uncovered (seen from t + 1 but not from t - 1): its motion to t + 1, taken
// back to t - 1, finds the surface that covered it there, and that surface's forward flow brings it to q.
// A pair is kept when q is in the image, seen (consistent) itself, at least 2 px from p, and moves by at least
// 1 px differently. Per frame: each p once, each q once (the first), no q that is also some pair's p.
struct OrderPair {
    int t;       // frame
    int bx, by;  // the pixel behind
    int fx, fy;  // the pixel in front
};
// fwd[t]: t -> t + 1, bwd[t]: t + 1 -> t (CV_32FC2), T - 1 of each. At most max_per_frame pairs a frame (every
// k-th, in raster order of p). cf[t], cb[t]: forward_backward(fwd[t], bwd[t]) and (bwd[t], fwd[t]) with the
// default thresholds (their fb_occluded maps are read; prep passes the checks it made); without them the
// checks are made here.
std::vector<OrderPair> occlusion_order_pairs(const std::vector<cv::Mat>& fwd, const std::vector<cv::Mat>& bwd,
                                             const std::vector<Consistency>& cf, const std::vector<Consistency>& cb,
                                             int max_per_frame = 4096);
std::vector<OrderPair> occlusion_order_pairs(const std::vector<cv::Mat>& fwd, const std::vector<cv::Mat>& bwd,
                                             int max_per_frame = 4096);

}  // namespace vgr::prep
