// Owns: the OpenCV optical-flow calls, the forward-backward check, track chaining, the objects' own flow and
// the objects' motion registration of flow.hpp.
#include "prep/flow.hpp"

#include <algorithm>
#include <cmath>
#include <opencv2/imgproc.hpp>
#include <opencv2/optflow.hpp>
#include <opencv2/optflow/rlofflow.hpp>
#include <opencv2/video/tracking.hpp>

#include "host/errors.hpp"

namespace vgr::prep {

namespace {
const std::vector<std::pair<FlowMethod, std::string>>& names() {
    static const std::vector<std::pair<FlowMethod, std::string>> n = {
        {FlowMethod::DisUltrafast, "dis-ultrafast"}, {FlowMethod::DisFast, "dis-fast"},
        {FlowMethod::DisMedium, "dis-medium"},       {FlowMethod::Farneback, "farneback"},
        {FlowMethod::DeepFlow, "deepflow"},          {FlowMethod::DualTVL1, "tvl1"},
        {FlowMethod::PCAFlow, "pcaflow"},            {FlowMethod::SparseToDense, "sparse-to-dense"},
        {FlowMethod::Rlof, "rlof"}};
    return n;
}
}  // namespace

FlowMethod flow_method_from_name(const std::string& name) {
    std::string all;
    for (const auto& [m, n] : names()) {
        if (n == name) return m;
        all += (all.empty() ? "" : ", ") + n;
    }
    throw InputError("unknown flow method '" + name + "' (use one of: " + all + ")");
}

std::string flow_method_name(FlowMethod m) {
    for (const auto& [mm, n] : names())
        if (mm == m) return n;
    return "?";
}

std::vector<FlowMethod> all_flow_methods() {
    std::vector<FlowMethod> v;
    for (const auto& [m, n] : names()) v.push_back(m);
    return v;
}

int flow_min_side(FlowMethod m) {
    switch (m) {
        case FlowMethod::Rlof: return 48;
        case FlowMethod::PCAFlow: return 64;
        case FlowMethod::SparseToDense: return 16;
        case FlowMethod::DisUltrafast:
        case FlowMethod::DisFast:
        case FlowMethod::DisMedium: return 12;
        default: return 1;
    }
}

void require_flow_size(FlowMethod method, int w, int h, const std::string& option, const std::string& advice) {
    if (const int m = flow_min_side(method); std::min(w, h) < m)
        throw InputError(option + " " + flow_method_name(method) + " needs frames of at least " + std::to_string(m) + "x" +
                         std::to_string(m) + " px (OpenCV's fails below), not " + std::to_string(w) + "x" +
                         std::to_string(h) + advice);
}

cv::Mat compute_flow(const cv::Mat& a, const cv::Mat& b, FlowMethod method) {
    CV_Assert(a.type() == CV_8UC3 && b.type() == CV_8UC3 && a.size() == b.size());
    require_flow_size(method, a.cols, a.rows, "--flow");
    cv::Mat ga, gb, flow;
    cv::cvtColor(a, ga, cv::COLOR_RGB2GRAY);
    cv::cvtColor(b, gb, cv::COLOR_RGB2GRAY);
    switch (method) {
        case FlowMethod::DisUltrafast:
        case FlowMethod::DisFast:
        case FlowMethod::DisMedium: {
            const int preset = method == FlowMethod::DisUltrafast ? cv::DISOpticalFlow::PRESET_ULTRAFAST
                               : method == FlowMethod::DisFast    ? cv::DISOpticalFlow::PRESET_FAST
                                                                  : cv::DISOpticalFlow::PRESET_MEDIUM;
            auto dis = cv::DISOpticalFlow::create(preset);
            dis->calc(ga, gb, flow);
            break;
        }
        case FlowMethod::Farneback:
            cv::calcOpticalFlowFarneback(ga, gb, flow, 0.5, 5, 15, 5, 7, 1.5, 0);
            break;
        case FlowMethod::DeepFlow: cv::optflow::createOptFlow_DeepFlow()->calc(ga, gb, flow); break;
        case FlowMethod::DualTVL1: {
            // Up to 10 pyramid levels at OpenCV's 0.8 step, the coarsest at least 16 px on its short side
            // (OpenCV's default 5 reach 0.41 of the size: a 12 px translation was 2.3 px off, 29% of pixels
            // past 3 px; with 10, 0.008 px; docs/prep.md).
            int scales = 1;
            while (scales < 10 && std::min(ga.cols, ga.rows) * std::pow(0.8, scales) >= 16.0) ++scales;
            auto tv = cv::optflow::DualTVL1OpticalFlow::create();
            tv->setScalesNumber(scales);
            tv->calc(ga, gb, flow);
            break;
        }
        case FlowMethod::PCAFlow:
        case FlowMethod::SparseToDense:
            // Both start from sparse features; OpenCV 4.6 asserts when a frame has none to follow (a flat or
            // black frame). Such a pair holds no motion to measure: its flow is zero, as the dense methods give.
            try {
                if (method == FlowMethod::PCAFlow) cv::optflow::createOptFlow_PCAFlow()->calc(ga, gb, flow);
                else cv::optflow::calcOpticalFlowSparseToDense(ga, gb, flow);
            } catch (const cv::Exception&) {
                std::vector<cv::Point2f> corners;
                cv::goodFeaturesToTrack(ga, corners, 1, 0.01, 1);
                if (!corners.empty()) throw;
                flow = cv::Mat(ga.size(), CV_32FC2, cv::Scalar(0.f, 0.f));
            }
            break;
        case FlowMethod::Rlof: {
            cv::Mat ba, bb;
            cv::cvtColor(a, ba, cv::COLOR_RGB2BGR);
            cv::cvtColor(b, bb, cv::COLOR_RGB2BGR);
            cv::optflow::calcOpticalFlowDenseRLOF(ba, bb, flow);
            break;
        }
    }
    if (flow.type() != CV_32FC2) flow.convertTo(flow, CV_32FC2);
    return flow;
}

cv::Vec2f sample2(const cv::Mat& f, float x, float y) {
    x = std::min(std::max(x, 0.f), (float)(f.cols - 1));
    y = std::min(std::max(y, 0.f), (float)(f.rows - 1));
    const int x0 = std::min((int)x, f.cols - 2 < 0 ? 0 : f.cols - 2), y0 = std::min((int)y, f.rows - 2 < 0 ? 0 : f.rows - 2);
    const int x1 = std::min(x0 + 1, f.cols - 1), y1 = std::min(y0 + 1, f.rows - 1);
    const float ax = x - x0, ay = y - y0;
    const auto& p00 = f.at<cv::Vec2f>(y0, x0);
    const auto& p01 = f.at<cv::Vec2f>(y0, x1);
    const auto& p10 = f.at<cv::Vec2f>(y1, x0);
    const auto& p11 = f.at<cv::Vec2f>(y1, x1);
    return (p00 * (1 - ax) + p01 * ax) * (1 - ay) + (p10 * (1 - ax) + p11 * ax) * ay;
}

float sample1(const cv::Mat& f, float x, float y) {
    x = std::min(std::max(x, 0.f), (float)(f.cols - 1));
    y = std::min(std::max(y, 0.f), (float)(f.rows - 1));
    const int x0 = std::min((int)x, std::max(f.cols - 2, 0)), y0 = std::min((int)y, std::max(f.rows - 2, 0));
    const int x1 = std::min(x0 + 1, f.cols - 1), y1 = std::min(y0 + 1, f.rows - 1);
    const float ax = x - x0, ay = y - y0;
    return (f.at<float>(y0, x0) * (1 - ax) + f.at<float>(y0, x1) * ax) * (1 - ay) +
           (f.at<float>(y1, x0) * (1 - ax) + f.at<float>(y1, x1) * ax) * ay;
}

Consistency forward_backward(const cv::Mat& fwd, const cv::Mat& bwd, const ConsistencyParams& p) {
    Consistency c;
    c.confidence = cv::Mat(fwd.size(), CV_32F);
    c.occluded = cv::Mat(fwd.size(), CV_8U);
    c.fb_occluded = cv::Mat(fwd.size(), CV_8U);
    const float W = (float)fwd.cols, H = (float)fwd.rows;
    for (int y = 0; y < fwd.rows; ++y)
        for (int x = 0; x < fwd.cols; ++x) {
            const cv::Vec2f f = fwd.at<cv::Vec2f>(y, x);
            const float tx = x + f[0], ty = y + f[1];
            bool occ = !(tx >= -0.5f && ty >= -0.5f && tx <= W - 0.5f && ty <= H - 0.5f);
            bool fb_occ = occ;
            float conf = 0.f;
            if (!occ) {
                const cv::Vec2f b = sample2(bwd, tx, ty);
                const float ex = f[0] + b[0], ey = f[1] + b[1];
                const float e2 = ex * ex + ey * ey;
                const float m2 = f.dot(f) + b.dot(b);
                occ = e2 > p.alpha * m2 + p.beta;
                fb_occ = occ;
                if (!occ && p.motion_boundary) {
                    const cv::Vec2f gx = (fwd.at<cv::Vec2f>(y, std::min(x + 1, fwd.cols - 1)) -
                                          fwd.at<cv::Vec2f>(y, std::max(x - 1, 0))) * 0.5f;
                    const cv::Vec2f gy = (fwd.at<cv::Vec2f>(std::min(y + 1, fwd.rows - 1), x) -
                                          fwd.at<cv::Vec2f>(std::max(y - 1, 0), x)) * 0.5f;
                    occ = gx.dot(gx) + gy.dot(gy) > p.boundary_alpha * f.dot(f) + p.boundary_beta;
                }
                conf = occ ? 0.f : std::exp(-e2 / (2.0f * (float)(p.sigma * p.sigma)));
            }
            c.confidence.at<float>(y, x) = conf;
            c.occluded.at<uint8_t>(y, x) = occ ? 1 : 0;
            c.fb_occluded.at<uint8_t>(y, x) = fb_occ ? 1 : 0;
        }
    return c;
}

namespace {

// True when (xi, yi) and its four neighbours (clamped) of id map m all hold another id than `own`.
bool inside_other(const cv::Mat& m, int xi, int yi, uint8_t own) {
    const int dx[5] = {0, 1, -1, 0, 0}, dy[5] = {0, 0, 0, 1, -1};
    for (int k = 0; k < 5; ++k) {
        const int x = std::min(std::max(xi + dx[k], 0), m.cols - 1), y = std::min(std::max(yi + dy[k], 0), m.rows - 1);
        if (m.at<uint8_t>(y, x) == own) return false;
    }
    return true;
}

// One chained step refined by pyramidal Lucas-Kanade (11x11 window, one pyramid level) started at the
// flow's prediction p1: the local window's translation estimate replaces the dense flow's, whose smoothing
// lags small moving objects (measured: 5% of their motion per frame). A refinement is kept only where LK
// converged, moved the prediction by less than 1 px, and tracks back from its result to within 0.1 px of
// p0; elsewhere the flow's prediction stays.
void refine_step(const cv::Mat& a, const cv::Mat& b, const std::vector<cv::Point2f>& p0, std::vector<cv::Point2f>& p1) {
    std::vector<cv::Point2f> r = p1, back = p0;
    std::vector<uint8_t> st, st_b;
    std::vector<float> err;
    const cv::Size win(11, 11);
    const cv::TermCriteria crit(cv::TermCriteria::COUNT | cv::TermCriteria::EPS, 20, 0.005);
    cv::calcOpticalFlowPyrLK(a, b, p0, r, st, err, win, 1, crit, cv::OPTFLOW_USE_INITIAL_FLOW);
    cv::calcOpticalFlowPyrLK(b, a, r, back, st_b, err, win, 1, crit, cv::OPTFLOW_USE_INITIAL_FLOW);
    for (size_t k = 0; k < p0.size(); ++k) {
        const cv::Point2f moved = r[k] - p1[k], round = back[k] - p0[k];
        if (st[k] && st_b[k] && moved.dot(moved) < 1.f && round.dot(round) < 0.01f) p1[k] = r[k];
    }
}

}  // namespace

QueryTracks chain_tracks(int q, int grid, const std::vector<cv::Mat>& fwd, const std::vector<cv::Mat>& bwd,
                         const std::vector<Consistency>& cons_fwd, const std::vector<Consistency>& cons_bwd,
                         const std::vector<cv::Mat>* ids, const std::vector<cv::Mat>* lab, float max_delta_e,
                         const std::vector<cv::Mat>* grey) {
    if (grid < 1) throw InputError("--grid must be >= 1 (a query point every --grid pixels), it is " + std::to_string(grid));
    const int T = (int)fwd.size() + 1;
    auto colour = [&](int t, float x, float y) {
        const cv::Mat& m = (*lab)[t];
        const int xi = std::min(std::max((int)std::lround(x), 0), m.cols - 1);
        const int yi = std::min(std::max((int)std::lround(y), 0), m.rows - 1);
        return m.at<cv::Vec3f>(yi, xi);
    };
    const bool by_colour = lab && max_delta_e > 0 && (int)lab->size() == T;
    const int W = fwd.empty() ? 0 : fwd[0].cols, H = fwd.empty() ? 0 : fwd[0].rows;
    QueryTracks tr;
    tr.query_frame = q;
    tr.frames = T;
    std::vector<cv::Point2f> pts;
    for (int y = grid / 2; y < H; y += grid)
        for (int x = grid / 2; x < W; x += grid) pts.emplace_back((float)x, (float)y);
    tr.points = (int)pts.size();
    tr.data.assign((size_t)T * tr.points * 4, 0.f);
    auto put = [&](int t, int i, float x, float y, bool vis, float conf) {
        float* d = &tr.data[((size_t)t * tr.points + i) * 4];
        d[0] = x;
        d[1] = y;
        d[2] = vis ? 1.f : 0.f;
        d[3] = vis ? conf : 0.f;
    };
    const int N = tr.points;
    const bool refine = grey && (int)grey->size() == T;
    std::vector<uint8_t> own(N, 0);
    for (int i = 0; i < N; ++i) {
        put(q, i, pts[i].x, pts[i].y, true, 1.f);
        if (ids) own[i] = (*ids)[q].at<uint8_t>((int)pts[i].y, (int)pts[i].x);
    }
    // Both directions from the query frame, all points a step at a time (the refinement runs per frame pair).
    for (int dir = -1; dir <= 1; dir += 2) {
        std::vector<float> x(N), y(N), conf(N, 1.f);
        std::vector<uint8_t> alive(N, 1);
        std::vector<cv::Vec3f> last(N);
        for (int i = 0; i < N; ++i) {
            x[i] = pts[i].x, y[i] = pts[i].y;
            if (by_colour) last[i] = colour(q, x[i], y[i]);
        }
        for (int t = q + dir; t >= 0 && t < T; t += dir) {
            const int from = t - dir;  // frame the step starts in
            const cv::Mat& f = dir > 0 ? fwd[from] : bwd[t];
            const Consistency& c = dir > 0 ? cons_fwd[from] : cons_bwd[t];
            std::vector<int> moved;
            std::vector<cv::Point2f> p0, p1;
            for (int i = 0; i < N; ++i) {
                if (!alive[i]) continue;
                // Occlusion and confidence at the nearest pixel of the current position.
                const int xi = std::min(std::max((int)std::lround(x[i]), 0), W - 1);
                const int yi = std::min(std::max((int)std::lround(y[i]), 0), H - 1);
                if (c.occluded.at<uint8_t>(yi, xi)) {
                    alive[i] = 0;
                    continue;
                }
                const cv::Vec2f d = sample2(f, x[i], y[i]);
                conf[i] = std::min(conf[i], sample1(c.confidence, (float)xi, (float)yi));
                moved.push_back(i);
                p0.emplace_back(x[i], y[i]);
                p1.emplace_back(x[i] + d[0], y[i] + d[1]);
            }
            if (refine && !p0.empty()) refine_step((*grey)[from], (*grey)[t], p0, p1);
            for (size_t k = 0; k < moved.size(); ++k) {
                const int i = moved[k];
                x[i] = p1[k].x, y[i] = p1[k].y;
                if (x[i] < -0.5f || y[i] < -0.5f || x[i] > W - 0.5f || y[i] > H - 0.5f) alive[i] = 0;
                else if (ids && inside_other((*ids)[t], std::min(std::max((int)std::lround(x[i]), 0), W - 1),
                                             std::min(std::max((int)std::lround(y[i]), 0), H - 1), own[i]))
                    alive[i] = 0;
                else if (by_colour) {
                    const cv::Vec3f now = colour(t, x[i], y[i]);
                    if (cv::norm(now - last[i]) > max_delta_e) alive[i] = 0;
                    last[i] = now;
                }
            }
            for (int i = 0; i < N; ++i) put(t, i, x[i], y[i], alive[i] != 0, conf[i]);
        }
    }
    return tr;
}

std::vector<cv::Mat> lab_frames(const std::vector<cv::Mat>& rgb8) {
    std::vector<cv::Mat> out;
    for (const auto& m : rgb8) {
        cv::Mat f, lab;
        m.convertTo(f, CV_32FC3, 1.0 / 255.0);
        cv::blur(f, f, cv::Size(3, 3));
        cv::cvtColor(f, lab, cv::COLOR_RGB2Lab);
        out.push_back(lab);
    }
    return out;
}

namespace {
// Least-squares affine map x -> x + flow(x) over the pixels of `sel` (CV_8U): 2x3 CV_32F, empty when the
// pixels do not determine it.
cv::Mat affine_of_flow(const cv::Mat& flow, const cv::Mat& sel) {
    cv::Matx33d ata = cv::Matx33d::zeros();
    cv::Matx32d atb = cv::Matx32d::zeros();
    int n = 0;
    for (int y = 0; y < sel.rows; ++y)
        for (int x = 0; x < sel.cols; ++x) {
            if (!sel.at<uint8_t>(y, x)) continue;
            const cv::Vec2f d = flow.at<cv::Vec2f>(y, x);
            const cv::Vec3d a(x, y, 1.0);
            ata += a * a.t();
            atb += a * cv::Matx12d(x + d[0], y + d[1]);
            ++n;
        }
    if (n < 3) return {};
    cv::Matx32d s;
    if (!cv::solve(ata, atb, s, cv::DECOMP_SVD)) return {};
    cv::Mat m(2, 3, CV_32F);
    for (int r = 0; r < 2; ++r)
        for (int c = 0; c < 3; ++c) m.at<float>(r, c) = (float)s(c, r);
    return m;
}

// Soft IoU of two float masks in [0, 1]: sum of the minimum over sum of the maximum.
double soft_iou(const cv::Mat& a, const cv::Mat& b) {
    cv::Mat lo, hi;
    cv::min(a, b, lo);
    cv::max(a, b, hi);
    const double u = cv::sum(hi)[0];
    return u > 0 ? cv::sum(lo)[0] / u : 0.0;
}

cv::Point2d apply(const cv::Mat& m, cv::Point2d p) {
    return {m.at<float>(0, 0) * p.x + m.at<float>(0, 1) * p.y + m.at<float>(0, 2),
            m.at<float>(1, 0) * p.x + m.at<float>(1, 1) * p.y + m.at<float>(1, 2)};
}

// One direction of an object's registration: the flow's least-squares affine fit over the object's mask
// (eroded by 2 px), where it takes the mask's centroid, and the object's translation registered by ECC.
struct Registered {
    cv::Mat fit;                 // 2x3, the flow's affine fit
    cv::Point2d centroid, to;    // the mask's centroid in a, and where the fit takes it
    cv::Point2d translation;     // registered
    bool ok = false;
};

Registered register_translation(const cv::Mat& flow, const cv::Mat& ga, const cv::Mat& gb, const cv::Mat& in_a,
                                const cv::Mat& in_b, int min_pixels) {
    Registered r;
    cv::Mat core;
    cv::erode(in_a, core, cv::Mat(), cv::Point(-1, -1), 2);
    if (cv::countNonZero(core) < min_pixels / 2) core = in_a;
    r.fit = affine_of_flow(flow, core);
    if (r.fit.empty()) return r;
    const cv::Moments ma = cv::moments(in_a, true), mb = cv::moments(in_b, true);
    r.centroid = {ma.m10 / ma.m00, ma.m01 / ma.m00};
    const cv::Point2d cb(mb.m10 / mb.m00, mb.m01 / mb.m00);
    r.to = apply(r.fit, r.centroid);
    // Started where the flow's fit takes the centroid and where b's mask has its centroid; the better
    // correlation wins (at least 0.5). Translation only: with rotation (MOTION_EUCLIDEAN) the synthetic
    // objects' tracks were further off (docs/prep.md).
    double best = -1;
    for (const cv::Point2d& to : {r.to, cb}) {
        cv::Mat w = (cv::Mat_<float>(2, 3) << 1, 0, to.x - r.centroid.x, 0, 1, to.y - r.centroid.y);
        try {
            const double rho = cv::findTransformECC(
                ga, gb, w, cv::MOTION_TRANSLATION,
                cv::TermCriteria(cv::TermCriteria::COUNT | cv::TermCriteria::EPS, 50, 1e-5), in_b, 5);
            if (rho > best) best = rho, r.translation = {w.at<float>(0, 2), w.at<float>(1, 2)};
        } catch (const cv::Exception&) {
            // Diverged, or (OpenCV 4.6) a start at the exact answer, whose correction degenerates: either
            // way this start gives nothing; the flow stays when no start does.
        }
    }
    r.ok = best >= 0.5;
    return r;
}

// How well the flow's fit moved by `delta` carries mask in_a onto in_b: the soft IoU of the linearly warped
// mask, over the pixels of b that the warp reaches from inside a's image (an object entering the frame shows
// parts in b that no warp of a's mask can cover, which would otherwise favour a warp that stretches the
// mask towards the border).
double carried_iou(const Registered& r, cv::Point2d delta, const cv::Mat& in_a, const cv::Mat& in_b) {
    cv::Mat fa, fb, ones(in_a.size(), CV_32F, cv::Scalar(1.f)), warped, reach;
    in_a.convertTo(fa, CV_32F, 1.0 / 255);
    in_b.convertTo(fb, CV_32F, 1.0 / 255);
    cv::Mat m = r.fit.clone();
    m.at<float>(0, 2) += (float)delta.x;
    m.at<float>(1, 2) += (float)delta.y;
    cv::warpAffine(fa, warped, m, fa.size(), cv::INTER_LINEAR);
    cv::warpAffine(ones, reach, m, fa.size(), cv::INTER_NEAREST);
    return soft_iou(warped, fb.mul(reach));
}

void shift_inside(cv::Mat& flow, const cv::Mat& sel, cv::Point2d d) {
    for (int y = 0; y < flow.rows; ++y)
        for (int x = 0; x < flow.cols; ++x)
            if (sel.at<uint8_t>(y, x)) flow.at<cv::Vec2f>(y, x) += cv::Vec2f((float)d.x, (float)d.y);
}
}  // namespace

ObjectRegistration register_objects(cv::Mat& fwd, cv::Mat& bwd, const cv::Mat& grey_a, const cv::Mat& grey_b,
                                    const cv::Mat& ids_a, const cv::Mat& ids_b, int min_pixels) {
    ObjectRegistration out;
    double lo, hi_a, hi_b;
    cv::minMaxLoc(ids_a, &lo, &hi_a);
    cv::minMaxLoc(ids_b, &lo, &hi_b);
    cv::Mat ga, gb;
    grey_a.convertTo(ga, CV_32F);
    grey_b.convertTo(gb, CV_32F);
    for (int k = 1; k <= (int)std::min(hi_a, hi_b); ++k) {
        const cv::Mat in_a = ids_a == k, in_b = ids_b == k;
        if (cv::countNonZero(in_a) < min_pixels || cv::countNonZero(in_b) < min_pixels) continue;
        ++out.objects;
        // Registered both ways. Where the two agree within 1 px their mean is the object's motion both ways,
        // so that the corrected directions pass the forward-backward check; where they do not, each direction
        // takes its own (and the check ends the tracks it cannot confirm). Both directions or neither.
        const Registered f = register_translation(fwd, ga, gb, in_a, in_b, min_pixels);
        const Registered b = register_translation(bwd, gb, ga, in_b, in_a, min_pixels);
        if (!f.ok || !b.ok) continue;
        const cv::Point2d disagree = f.translation + b.translation;
        const bool agree = disagree.dot(disagree) <= 1.0;
        const cv::Point2d tf = agree ? 0.5 * (f.translation - b.translation) : f.translation;
        const cv::Point2d tb = agree ? -tf : b.translation;
        const cv::Point2d df = f.centroid + tf - f.to, db = b.centroid + tb - b.to;
        // Kept where it carries the mask at least as well as the flow does (within 0.01), both ways.
        const double iou_f = carried_iou(f, df, in_a, in_b), iou_b = carried_iou(b, db, in_b, in_a);
        if (iou_f < carried_iou(f, {0, 0}, in_a, in_b) - 0.01 || iou_b < carried_iou(b, {0, 0}, in_b, in_a) - 0.01)
            continue;
        ++out.registered;
        // The motion is reported (for the fit's mask carry, which otherwise moves with the centroid) only
        // where it also carries the mask as well as the centroids' shift does: on a deforming object (a
        // running dog) the registered translation can beat the flow's and still trail the mask.
        const bool report = iou_f >= carried_iou(f, b.centroid - f.to, in_a, in_b) - 0.01 &&
                            iou_b >= carried_iou(b, f.centroid - b.to, in_b, in_a) - 0.01;
        if (report) out.motion.emplace_back(k, tf);
        shift_inside(fwd, in_a, df);
        shift_inside(bwd, in_b, db);
    }
    return out;
}

std::vector<ObjectFlow> object_flows(const cv::Mat& grey_a, const cv::Mat& grey_b, const cv::Mat& ids_a,
                                     const cv::Mat& ids_b, FlowMethod method, int min_pixels) {
    CV_Assert(grey_a.type() == CV_8U && grey_b.type() == CV_8U);
    CV_Assert(grey_a.size() == ids_a.size() && grey_b.size() == ids_b.size() && ids_a.size() == ids_b.size());
    std::vector<ObjectFlow> out;
    double lo, hi_a, hi_b;
    cv::minMaxLoc(ids_a, &lo, &hi_a);
    cv::minMaxLoc(ids_b, &lo, &hi_b);
    const cv::Rect frame(0, 0, ids_a.cols, ids_a.rows);
    for (int k = 1; k <= (int)std::min(hi_a, hi_b); ++k) {
        const cv::Mat in_a = ids_a == k, in_b = ids_b == k;
        if (cv::countNonZero(in_a) < min_pixels || cv::countNonZero(in_b) < min_pixels) continue;
        const cv::Rect u = cv::boundingRect(in_a) | cv::boundingRect(in_b);
        const int m = std::max(16, (int)std::lround(0.3 * std::max(u.width, u.height)));
        cv::Rect box(u.x - m, u.y - m, u.width + 2 * m, u.height + 2 * m);
        box &= frame;
        if (std::min(box.width, box.height) < std::max(16, flow_min_side(method))) continue;  // too small a crop
        // The fill: far from the object's mean grey, so that the mask's outline is an edge the flow follows.
        const double mean = 0.5 * (cv::mean(grey_a, in_a)[0] + cv::mean(grey_b, in_b)[0]);
        const uint8_t fill = mean < 128 ? 255 : 0;
        auto alone = [&](const cv::Mat& grey, const cv::Mat& in) {
            cv::Mat g = grey(box).clone(), rgb;
            g.setTo(cv::Scalar(fill), in(box) == 0);
            cv::cvtColor(g, rgb, cv::COLOR_GRAY2RGB);
            return rgb;
        };
        ObjectFlow f;
        f.id = k;
        f.box = box;
        try {
            f.flow = compute_flow(alone(grey_a, in_a), alone(grey_b, in_b), method);
        } catch (const std::exception&) {
            // A method that cannot take this crop after all: the dense flow stays on the object.
            continue;
        }
        out.push_back(std::move(f));
    }
    return out;
}

namespace {
// The share of sel_a's pixels that `flow` (a -> b, over the whole frame) takes onto in_b, inside the image.
double landing_share(const cv::Mat& flow, const cv::Mat& sel_a, const cv::Mat& in_b) {
    int n = 0, on = 0;
    for (int y = 0; y < sel_a.rows; ++y)
        for (int x = 0; x < sel_a.cols; ++x) {
            if (!sel_a.at<uint8_t>(y, x)) continue;
            ++n;
            const cv::Vec2f d = flow.at<cv::Vec2f>(y, x);
            const int xi = (int)std::lround(x + d[0]), yi = (int)std::lround(y + d[1]);
            on += xi >= 0 && yi >= 0 && xi < in_b.cols && yi < in_b.rows && in_b.at<uint8_t>(yi, xi);
        }
    return n ? (double)on / n : 0.0;
}

// `flow` with the object's own flow put in on its mask `in` (inside the object flow's box).
cv::Mat with_object_flow(const cv::Mat& flow, const ObjectFlow& o, const cv::Mat& in) {
    cv::Mat out = flow.clone(), region = out(o.box);
    o.flow.copyTo(region, in(o.box));
    return out;
}
}  // namespace

int apply_object_flows(cv::Mat& fwd, cv::Mat& bwd, const std::vector<ObjectFlow>& fwd_objects,
                       const std::vector<ObjectFlow>& bwd_objects, const cv::Mat& ids_a, const cv::Mat& ids_b) {
    int used = 0;
    for (const ObjectFlow& f : fwd_objects) {
        const auto b = std::find_if(bwd_objects.begin(), bwd_objects.end(), [&](const ObjectFlow& o) { return o.id == f.id; });
        if (b == bwd_objects.end()) continue;
        const cv::Mat in_a = ids_a == f.id, in_b = ids_b == f.id;
        cv::Mat f2 = with_object_flow(fwd, f, in_a), b2 = with_object_flow(bwd, *b, in_b);
        if (landing_share(f2, in_a, in_b) < landing_share(fwd, in_a, in_b) - 0.01 ||
            landing_share(b2, in_b, in_a) < landing_share(bwd, in_b, in_a) - 0.01)
            continue;
        fwd = f2;
        bwd = b2;
        ++used;
    }
    return used;
}

}  // namespace vgr::prep

namespace vgr::prep {

std::vector<OrderPair> occlusion_order_pairs(const std::vector<cv::Mat>& fwd, const std::vector<cv::Mat>& bwd,
                                             int max_per_frame) {
    std::vector<Consistency> cf(fwd.size()), cb(fwd.size());
    for (size_t t = 0; t < fwd.size() && t < bwd.size(); ++t) {
        cf[t] = forward_backward(fwd[t], bwd[t]);
        cb[t] = forward_backward(bwd[t], fwd[t]);
    }
    return occlusion_order_pairs(fwd, bwd, cf, cb, max_per_frame);
}

std::vector<OrderPair> occlusion_order_pairs(const std::vector<cv::Mat>& fwd, const std::vector<cv::Mat>& bwd,
                                             const std::vector<Consistency>& cf, const std::vector<Consistency>& cb,
                                             int max_per_frame) {
    const int T = (int)fwd.size() + 1;
    CV_Assert(bwd.size() == fwd.size() && cf.size() == fwd.size() && cb.size() == fwd.size());
    std::vector<OrderPair> out;
    if (T < 3) return out;
    const int W = fwd[0].cols, H = fwd[0].rows;
    // lost[t]: pixels of t not seen at t + 1; gained[t]: pixels of t + 1 not seen at t (the plain check).
    std::vector<cv::Mat> lost(T - 1), gained(T - 1);
    for (int t = 0; t + 1 < T; ++t) {
        lost[t] = cf[t].fb_occluded;
        gained[t] = cb[t].fb_occluded;
    }
    auto pixel = [&](float x, float y, int* xi, int* yi) {
        *xi = (int)std::lround(x), *yi = (int)std::lround(y);
        return *xi >= 0 && *yi >= 0 && *xi < W && *yi < H;
    };
    for (int t = 1; t + 1 < T; ++t) {
        std::vector<OrderPair> frame;
        for (int y = 0; y < H; ++y)
            for (int x = 0; x < W; ++x) {
                const bool losing = lost[t].at<uint8_t>(y, x) && !gained[t - 1].at<uint8_t>(y, x);
                const bool uncovered = gained[t - 1].at<uint8_t>(y, x) && !lost[t].at<uint8_t>(y, x);
                if (!losing && !uncovered) continue;
                int xi, yi, qi, qj;
                cv::Vec2f v, w;  // p's own motion (per frame), the covering surface's
                if (losing) {
                    v = -bwd[t - 1].at<cv::Vec2f>(y, x);  // t - 1 -> t at p
                    if (!pixel(x + v[0], y + v[1], &xi, &yi) || gained[t].at<uint8_t>(yi, xi)) continue;
                    w = -bwd[t].at<cv::Vec2f>(yi, xi);     // the cover's t -> t + 1
                    if (!pixel(x + v[0] - w[0], y + v[1] - w[1], &qi, &qj) || lost[t].at<uint8_t>(qj, qi)) continue;
                } else {
                    v = fwd[t].at<cv::Vec2f>(y, x);       // t -> t + 1 at p
                    if (!pixel(x - v[0], y - v[1], &xi, &yi) || lost[t - 1].at<uint8_t>(yi, xi)) continue;
                    w = fwd[t - 1].at<cv::Vec2f>(yi, xi); // the cover's t - 1 -> t
                    if (!pixel(x - v[0] + w[0], y - v[1] + w[1], &qi, &qj) || gained[t - 1].at<uint8_t>(qj, qi)) continue;
                }
                const float dq = std::hypot((float)(qi - x), (float)(qj - y)), dv = (float)cv::norm(v - w);
                if (dq < 2.f || dv < 1.f) continue;
                // q must lie inside the cover, not on a flow smoothed across its edge: q's own motion at frame t,
                // there and 2 px further from p, is the cover's (within 0.5 px).
                const float ux = (qi - x) / dq, uy = (qj - y) / dq;
                auto motion_at = [&](float px, float py) {
                    return losing ? sample2(fwd[t], px, py) : cv::Vec2f(-sample2(bwd[t - 1], px, py));
                };
                if (cv::norm(motion_at((float)qi, (float)qj) - w) > 0.5 ||
                    cv::norm(motion_at(qi + 2.f * ux, qj + 2.f * uy) - w) > 0.5)
                    continue;
                frame.push_back({t, x, y, qi, qj});
            }
        // Each q once, and no q that is some pair's p (the loss writes both pixels' gradients without atomics).
        cv::Mat behind = cv::Mat::zeros(H, W, CV_8U), front = cv::Mat::zeros(H, W, CV_8U);
        for (const auto& p : frame) behind.at<uint8_t>(p.by, p.bx) = 1;
        std::vector<OrderPair> kept;
        for (const auto& p : frame) {
            if (behind.at<uint8_t>(p.fy, p.fx) || front.at<uint8_t>(p.fy, p.fx)) continue;
            front.at<uint8_t>(p.fy, p.fx) = 1;
            kept.push_back(p);
        }
        const size_t cap = (size_t)std::max(1, max_per_frame), every = std::max<size_t>(1, (kept.size() + cap - 1) / cap);
        for (size_t i = 0; i < kept.size(); i += every) out.push_back(kept[i]);
    }
    return out;
}

}  // namespace vgr::prep
