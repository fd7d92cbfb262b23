// Owns: the TAP-Vid scoring of tapvid.hpp (query sampling, occlusion accuracy, points within threshold,
// Jaccard, following DeepMind tapnet's compute_tapvid_metrics for one video), mask adherence and the
// pyramidal Lucas-Kanade baseline tracker. docs/evaluation.md states every definition.
#include "eval/tapvid.hpp"

#include <algorithm>
#include <cmath>
#include <limits>
#include <opencv2/video/tracking.hpp>

#include "host/errors.hpp"

namespace vgr::eval {
namespace {

constexpr double kNaN = std::numeric_limits<double>::quiet_NaN();
constexpr int kThresholds[5] = {1, 2, 4, 8, 16};

double ratio(double a, double b) { return b > 0 ? a / b : kNaN; }

// Number of complete tracks [N,T] in s (queries may be absent or one row per track).
size_t track_count(const TrackSet& s, const std::string& what) {
    if (s.frames <= 0 || !s.has_tracks()) throw InputError(what + ": the set has no tracks");
    const size_t T = (size_t)s.frames;
    if (s.occluded.size() % T || s.xy.size() != 2 * s.occluded.size())
        throw InputError(what + ": tracks are not [N,T,2] with occlusion [N,T] for T = " + std::to_string(T));
    const size_t N = s.occluded.size() / T;
    if (!s.queries.empty() && s.queries.size() != 3 * N)
        throw InputError(what + ": " + std::to_string(s.size()) + " queries for " + std::to_string(N) + " tracks");
    return N;
}

int query_frame(const TrackSet& s, size_t i) { return (int)std::lround(s.queries[3 * i]); }

}  // namespace

const char* query_mode_name(QueryMode m) { return m == QueryMode::First ? "first" : "strided"; }

TrackSet tapvid_queries(const TrackSet& gt, QueryMode mode, int stride) {
    const size_t N = track_count(gt, "ground truth");
    if (stride < 1) throw InputError("query stride must be at least 1, not " + std::to_string(stride));
    const size_t T = (size_t)gt.frames;
    TrackSet q;
    q.frames = gt.frames;
    q.width = gt.width;
    q.height = gt.height;
    auto add = [&](size_t track, size_t t) {
        const size_t k = track * T + t;
        q.queries.insert(q.queries.end(), {(float)t, gt.xy[2 * k], gt.xy[2 * k + 1]});
        q.xy.insert(q.xy.end(), gt.xy.begin() + (std::ptrdiff_t)(2 * track * T), gt.xy.begin() + (std::ptrdiff_t)(2 * (track + 1) * T));
        q.occluded.insert(q.occluded.end(), gt.occluded.begin() + (std::ptrdiff_t)(track * T),
                          gt.occluded.begin() + (std::ptrdiff_t)((track + 1) * T));
    };
    if (mode == QueryMode::First) {
        for (size_t i = 0; i < N; ++i)
            for (size_t t = 0; t < T; ++t)
                if (!gt.occluded[i * T + t]) {
                    add(i, t);
                    break;
                }
    } else {
        // Frame-major as tapnet's sample_queries_strided: every track visible at frame 0, then at frame
        // stride, ...
        for (size_t t = 0; t < T; t += (size_t)stride)
            for (size_t i = 0; i < N; ++i)
                if (!gt.occluded[i * T + t]) add(i, t);
    }
    return q;
}

TapVidMetrics tapvid_metrics(const TrackSet& gt, const TrackSet& pred, QueryMode mode) {
    const size_t N = track_count(gt, "ground truth");
    const size_t Np = track_count(pred, "predictions");
    if (Np != N || pred.frames != gt.frames)
        throw InputError("predictions hold " + std::to_string(Np) + " tracks of " + std::to_string(pred.frames) +
                         " frames, the ground truth " + std::to_string(N) + " of " + std::to_string(gt.frames));
    if (gt.size() != N || pred.size() != N) throw InputError("ground truth and predictions need one query row per track");
    if (gt.width <= 0 || gt.height <= 0) throw InputError("ground truth: the pixel size is unknown");
    if (pred.width != gt.width || pred.height != gt.height)
        throw InputError("predictions are at " + std::to_string(pred.width) + "x" + std::to_string(pred.height) +
                         ", the ground truth at " + std::to_string(gt.width) + "x" + std::to_string(gt.height));
    const int T = gt.frames;
    for (size_t i = 0; i < N; ++i) {
        const int tq = query_frame(gt, i);
        if (tq < 0 || tq >= T) throw InputError("ground truth: query " + std::to_string(i) + " has frame outside [0, " + std::to_string(T) + ")");
        if (pred.queries[3 * i] != gt.queries[3 * i] || std::fabs(pred.queries[3 * i + 1] - gt.queries[3 * i + 1]) > 0.01f ||
            std::fabs(pred.queries[3 * i + 2] - gt.queries[3 * i + 2]) > 0.01f)
            throw InputError("predictions: query " + std::to_string(i) + " differs from the ground truth's");
    }

    // Both sets are rescaled to 256x256 on their raw coordinates, as tapnet's readers do.
    const double sx = 256.0 / gt.width, sy = 256.0 / gt.height;
    size_t scored = 0, occ_equal = 0, gt_visible = 0;
    size_t correct[5] = {}, true_pos[5] = {}, false_pos[5] = {};
    std::vector<double> errors;
    for (size_t i = 0; i < N; ++i) {
        const int tq = query_frame(gt, i);
        for (int t = 0; t < T; ++t) {
            if (mode == QueryMode::First ? t <= tq : t == tq) continue;
            const size_t k = i * (size_t)T + (size_t)t;
            const bool vis = !gt.occluded[k], pvis = !pred.occluded[k];
            ++scored;
            occ_equal += vis == pvis;
            const double gx = gt.xy[2 * k], gy = gt.xy[2 * k + 1], px = pred.xy[2 * k], py = pred.xy[2 * k + 1];
            const double dx = px * sx - gx * sx, dy = py * sy - gy * sy, d2 = dx * dx + dy * dy;
            if (vis) {
                ++gt_visible;
                errors.push_back(std::hypot(px - gx, py - gy));
            }
            for (int j = 0; j < 5; ++j) {
                const bool within = d2 < (double)kThresholds[j] * kThresholds[j];
                correct[j] += vis && within;
                true_pos[j] += vis && within && pvis;
                false_pos[j] += pvis && (!vis || !within);
            }
        }
    }
    TapVidMetrics m;
    m.queries = N;
    m.scored = scored;
    m.oa = ratio((double)occ_equal, (double)scored);
    m.aj = m.delta_avg = 0;
    for (int j = 0; j < 5; ++j) {
        m.within[j] = ratio((double)correct[j], (double)gt_visible);
        m.jaccard[j] = ratio((double)true_pos[j], (double)(gt_visible + false_pos[j]));
        m.aj += m.jaccard[j] / 5;
        m.delta_avg += m.within[j] / 5;
    }
    if (errors.empty()) {
        m.median_error = kNaN;
    } else {
        const size_t h = errors.size() / 2;
        std::nth_element(errors.begin(), errors.begin() + (std::ptrdiff_t)h, errors.end());
        m.median_error = errors[h];
        if (errors.size() % 2 == 0) m.median_error = 0.5 * (m.median_error + *std::max_element(errors.begin(), errors.begin() + (std::ptrdiff_t)h));
    }
    return m;
}

double mask_adherence(const TrackSet& pred, const std::vector<std::vector<uint8_t>>& masks, int W, int H) {
    const size_t N = track_count(pred, "predictions");
    if (pred.size() != N) throw InputError("predictions need one query row per track");
    if (W <= 0 || H <= 0 || (pred.width > 0 && (pred.width != W || pred.height != H)))
        throw InputError("masks are " + std::to_string(W) + "x" + std::to_string(H) + ", the tracks " + std::to_string(pred.width) +
                         "x" + std::to_string(pred.height));
    const int T = pred.frames;
    if (masks.size() != (size_t)T)
        throw InputError(std::to_string(masks.size()) + " masks for " + std::to_string(T) + " frames of tracks");
    for (size_t t = 0; t < masks.size(); ++t)
        if (masks[t].size() != (size_t)W * H) throw InputError("mask " + std::to_string(t) + " is not " + std::to_string(W) + "x" + std::to_string(H));
    // The object id under a point (pixel centres at integers), 0 outside the image.
    auto id_at = [&](int t, double x, double y) -> int {
        const double fx = std::floor(x + 0.5), fy = std::floor(y + 0.5);
        if (!(fx >= 0 && fx < W && fy >= 0 && fy < H)) return 0;
        return masks[(size_t)t][(size_t)fy * W + (size_t)fx];
    };
    size_t pairs = 0, inside = 0;
    for (size_t i = 0; i < N; ++i) {
        const int tq = query_frame(pred, i);
        if (tq < 0 || tq >= T) throw InputError("predictions: query " + std::to_string(i) + " has frame outside [0, " + std::to_string(T) + ")");
        const int k = id_at(tq, pred.queries[3 * i + 1], pred.queries[3 * i + 2]);
        if (k == 0) continue;
        for (int t = tq + 1; t < T; ++t) {
            const size_t j = i * (size_t)T + (size_t)t;
            if (pred.occluded[j]) continue;
            ++pairs;
            inside += id_at(t, pred.xy[2 * j], pred.xy[2 * j + 1]) == k;
        }
    }
    return pairs ? (double)inside / (double)pairs : -1.0;
}

TrackSet lk_track(const std::vector<std::vector<uint8_t>>& grey_frames, int W, int H, const TrackSet& queries,
                  double fb_threshold) {
    const int T = (int)grey_frames.size();
    if (T == 0 || W <= 0 || H <= 0) throw InputError("lk_track: no frames");
    for (int t = 0; t < T; ++t)
        if (grey_frames[(size_t)t].size() != (size_t)W * H)
            throw InputError("lk_track: frame " + std::to_string(t) + " is not " + std::to_string(W) + "x" + std::to_string(H));
    check_queries(queries, T, W, H, "queries");
    const size_t N = queries.size();
    TrackSet out;
    out.resize(N, T);
    out.queries = queries.queries;
    out.width = W;
    out.height = H;
    std::fill(out.occluded.begin(), out.occluded.end(), 1);
    for (size_t i = 0; i < N; ++i) {
        for (int t = 0; t < T; ++t) {
            out.xy[2 * (i * T + t)] = queries.queries[3 * i + 1];
            out.xy[2 * (i * T + t) + 1] = queries.queries[3 * i + 2];
        }
        out.occluded[i * T + (size_t)query_frame(queries, i)] = 0;
    }
    auto frame = [&](int t) { return cv::Mat(H, W, CV_8UC1, const_cast<uint8_t*>(grey_frames[(size_t)t].data())); };
    const cv::Size win(21, 21);
    const int max_level = 3;
    auto inside = [&](const cv::Point2f& p) { return p.x >= -0.5f && p.x < W - 0.5f && p.y >= -0.5f && p.y < H - 0.5f; };

    for (int dir : {+1, -1}) {
        std::vector<size_t> alive;  // query rows tracked into the current frame
        const int first = dir > 0 ? 0 : T - 1, last = dir > 0 ? T - 1 : 0;
        for (int t = first; t != last; t += dir) {
            for (size_t i = 0; i < N; ++i)
                if (query_frame(queries, i) == t) alive.push_back(i);
            if (alive.empty()) continue;
            const int u = t + dir;
            std::vector<cv::Point2f> from, to, back;
            for (size_t i : alive) from.emplace_back(out.xy[2 * (i * T + t)], out.xy[2 * (i * T + t) + 1]);
            std::vector<uchar> st_f, st_b;
            std::vector<float> err;
            cv::calcOpticalFlowPyrLK(frame(t), frame(u), from, to, st_f, err, win, max_level);
            cv::calcOpticalFlowPyrLK(frame(u), frame(t), to, back, st_b, err, win, max_level);
            std::vector<size_t> still;
            for (size_t a = 0; a < alive.size(); ++a) {
                const size_t i = alive[a];
                const double fb = std::hypot(back[a].x - from[a].x, back[a].y - from[a].y);
                const bool ok = st_f[a] && st_b[a] && std::isfinite(to[a].x) && std::isfinite(to[a].y) && fb <= fb_threshold &&
                                inside(to[a]);
                if (ok) {
                    out.xy[2 * (i * T + u)] = to[a].x;
                    out.xy[2 * (i * T + u) + 1] = to[a].y;
                    out.occluded[i * T + u] = 0;
                    still.push_back(i);
                } else {
                    // Lost: occluded for the rest of this direction, held at its last position.
                    for (int v = u; v != last + dir; v += dir) {
                        out.xy[2 * (i * T + v)] = from[a].x;
                        out.xy[2 * (i * T + v) + 1] = from[a].y;
                    }
                }
            }
            alive.swap(still);
        }
    }
    return out;
}

}  // namespace vgr::eval
