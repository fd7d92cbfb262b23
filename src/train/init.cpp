// Owns: the initial model of a fit (init.hpp): the model configuration a scene and the options give, and
// the Gaussians lifted from the scene's priors — tracks fitted by least squares (CLBlast), else
// depth-lifted pixels, else the paper's random box.
#include "train/init.hpp"

#include <algorithm>
#include <array>
#include <cmath>
#include <memory>
#include <random>
#include <utility>
#include <Eigen/Dense>
#include <opencv2/imgproc.hpp>

#include "host/blas.hpp"
#include "host/errors.hpp"
#include "train/track_index.hpp"

namespace vgr {

ModelConfig model_config(const Scene& s, const TrainConfig& cfg) {
    ModelConfig c;
    c.width = s.width;
    c.height = s.height;
    c.frames = s.frames;
    c.P = cfg.P;
    c.L = cfg.fourier_terms(s.frames);
    c.Lr = cfg.L_rot;  // -1 or above L: ModelConfig::rot_terms() reads it as L
    c.labels = cfg.use_labels ? s.objects : 0;
    c.features = cfg.use_features ? s.feature_channels : 0;
    for (int k = 0; k < 3; ++k) c.background[k] = cfg.background[k];
    // The background lies behind everything: the far end of the lifted depths ([0.5, 2], DepthMap), so
    // that where alpha < 1 the rendered depth is pulled back, not into the middle of the scene.
    c.background_depth = s.has_depth() ? 2.0f : 1.0f;
    return c;
}

namespace {

// Depth prior -> z in [0.5, 2] by the clip's 2nd and 98th percentiles. The masks' layered depth maps its
// levels exactly: objects 0.5, background 2, occluders 0.1 in front of the objects (also where the objects
// cover under 2% of the clip, which the percentiles collapsed onto the background).
struct DepthMap {
    double lo = 0, hi = 1, lowest = 0;  // lowest: the clamp's lower end, in units of hi - lo from lo
    bool on = false;
    float z(const Scene& s, int t, float x, float y) const {
        if (!on) return 1.0f;
        const int xi = std::clamp((int)std::lround(x), 0, s.width - 1), yi = std::clamp((int)std::lround(y), 0, s.height - 1);
        const double d = s.depth[t][(size_t)yi * s.width + xi];
        return (float)(0.5 + 1.5 * std::clamp((d - lo) / std::max(hi - lo, 1e-12), lowest, 1.0));
    }
    // Whether the masks' layered depth marks an occluder at (x, y) of frame t (mask_occluders).
    static bool occluder(const Scene& s, int t, float x, float y) {
        const int xi = std::clamp((int)std::lround(x), 0, s.width - 1), yi = std::clamp((int)std::lround(y), 0, s.height - 1);
        return is_mask_occluder(s, t, (size_t)yi * s.width + xi);
    }
};

DepthMap depth_map(const Scene& s) {
    DepthMap m;
    if (!s.has_depth()) return m;
    if (s.depth_source == "occlusions") {  // layered_depth_from_occlusions: levels in [object, background]
        m.lo = kLayerObject, m.hi = kLayerBackground, m.on = true;
        return m;
    }
    if (s.depth_source == "masks") {
        m.lo = kLayerObject, m.hi = kLayerBackground, m.on = true;
        m.lowest = (kLayerOccluder - kLayerObject) / (kLayerBackground - kLayerObject);
        return m;
    }
    std::vector<float> sample;
    for (const auto& d : s.depth)
        for (size_t i = 0; i < d.size(); i += 7) sample.push_back(d[i]);
    std::sort(sample.begin(), sample.end());
    m.lo = sample[(size_t)(0.02 * (sample.size() - 1))];
    m.hi = sample[(size_t)(0.98 * (sample.size() - 1))];
    m.on = m.hi > m.lo;
    return m;
}

}  // namespace

std::vector<std::vector<float>> lifted_depths(const Scene& s) {
    const DepthMap m = depth_map(s);
    std::vector<std::vector<float>> out;
    if (!m.on) return out;
    for (int t = 0; t < s.frames; ++t) {
        auto& z = out.emplace_back((size_t)s.width * s.height);
        for (int y = 0; y < s.height; ++y)
            for (int x = 0; x < s.width; ++x) z[(size_t)y * s.width + x] = m.z(s, t, (float)x, (float)y);
    }
    return out;
}

namespace {

// How far off its object's mask (px) an object's target is taken to be hidden by an occluder rather than
// misplaced (init_mask_hide), and the depth it is given then: behind the background (2.0, the far end of the
// lifted depths) by half the lifted range.
constexpr float kHidePx = 3.f, kHideDepth = 2.75f;

// The largest change of a lifted depth from one frame to the next that is taken as the track's own surface
// moving (lifted depths span [0.5, 2]); a larger jump is the depth of something else at the tracked position
// (an occluder the prior missed, a boundary), and the depth before it is held instead.
constexpr float kMaxDepthStep = 0.2f;

// How many frames a background track must be seen on an occluder of the masks' layered depth to be put in
// front (one could be a stray pixel of mask_occluders).
constexpr int kOccluderFrames = 2;

// Walks seed i's lifted depths X[t, 3i + 2] out from its query frame q in both directions, holding the last
// accepted depth over every jump larger than max_step.
void hold_depth_jumps(std::vector<float>& X, int T, size_t n, size_t i, int q, float max_step) {
    auto z = [&](int t) -> float& { return X[(size_t)t * 3 * n + 3 * i + 2]; };
    for (int dir : {-1, 1}) {
        float last = z(q);
        for (int t = q + dir; t >= 0 && t < T; t += dir) {
            if (std::abs(z(t) - last) > max_step) z(t) = last;
            last = z(t);
        }
    }
}

// Co-moving neighbours: how many earlier frames of the path a neighbour's motion is compared over, and the
// largest difference of its displacement from the path's, per frame apart (px).
constexpr int kCoMovingFrames = 3;
constexpr float kCoMovingTolerance = 0.75f;

// Fills the frames of a path (x, y [T], known [T]: the seed's visible frames) that are not known, a frame at a
// time outward from known ones: the step from frame a to b = a + dir is the median step of the tracks
// visible at a and b within `radius` px of the path at a whose displacements from each of the up to
// kCoMovingFrames known frames before a (against dir) match the path's within kCoMovingTolerance px per
// frame, at least one such frame compared. A frame without such a neighbour stays unknown. With `stay_on`
// (the scene's masks, and obj > 0 the seed's object), a step that lands inside the image off the object's
// mask is not taken either (the neighbours belong to another surface there).
void carry_by_neighbours(const TrackIndex& idx, int T, float radius, std::vector<float>& x, std::vector<float>& y,
                         std::vector<uint8_t>& known, const Scene* stay_on = nullptr, int obj = 0) {
    std::vector<float> sx, sy;
    auto step = [&](int a, int b) {
        const int dir = b - a;
        sx.clear(), sy.clear();
        idx.near(a, x[a], y[a], [&](size_t k) {
            const float* pa = idx.at(k, a);
            const float* pb = idx.at(k, b);
            if (pb[2] <= 0.5f) return;
            if (std::hypot(pa[0] - x[a], pa[1] - y[a]) > radius) return;
            int compared = 0;
            for (int m = 1; m <= kCoMovingFrames; ++m) {
                const int c = a - dir * m;
                if (c < 0 || c >= T || !known[c]) break;
                const float* pc = idx.at(k, c);
                if (pc[2] <= 0.5f) break;
                const float ex = (pa[0] - pc[0]) - (x[a] - x[c]), ey = (pa[1] - pc[1]) - (y[a] - y[c]);
                if (std::hypot(ex, ey) > kCoMovingTolerance * (float)m) return;
                ++compared;
            }
            if (compared == 0) return;
            sx.push_back(pb[0] - pa[0]);
            sy.push_back(pb[1] - pa[1]);
        });
        if (sx.empty()) return false;
        auto median = [](std::vector<float>& v) {
            std::nth_element(v.begin(), v.begin() + v.size() / 2, v.end());
            return v[v.size() / 2];
        };
        const float nx = x[a] + median(sx), ny = y[a] + median(sy);
        if (stay_on && obj > 0) {
            const int xi = (int)std::lround(nx), yi = (int)std::lround(ny);
            if (xi >= 0 && yi >= 0 && xi < stay_on->width && yi < stay_on->height &&
                stay_on->label_ids[b][(size_t)yi * stay_on->width + xi] != obj)
                return false;
        }
        x[b] = nx;
        y[b] = ny;
        known[b] = 1;
        return true;
    };
    for (int t = 1; t < T; ++t)
        if (!known[t] && known[t - 1]) step(t - 1, t);
    for (int t = T - 2; t >= 0; --t)
        if (!known[t] && known[t + 1]) step(t + 1, t);
}

// Where each object's mask lies in each frame: the sums of its pixels' x, y, x^2, xy, y^2, their count,
// and whether one touches the image border, [objects + 1][T] (index 0, the background, unused). An object's
// short track is carried outside its visible frames by its mask's motion (init_mask_carry): for a rigid
// object in view the centroid moves with it, and the mask's principal axes turn with it.
struct MaskMoments {
    std::vector<std::vector<std::array<double, 7>>> c;  // [id][t] = sum x, y, xx, xy, yy, count, border
    explicit MaskMoments(const Scene& s) : c((size_t)s.objects + 1, std::vector<std::array<double, 7>>(s.frames)) {
        for (int t = 0; t < s.frames && !s.label_ids.empty(); ++t)
            for (int y = 0; y < s.height; ++y)
                for (int x = 0; x < s.width; ++x) {
                    const int id = s.label_ids[t][(size_t)y * s.width + x];
                    if (id <= 0 || id > s.objects) continue;
                    auto& e = c[(size_t)id][t];
                    e[0] += x, e[1] += y, e[2] += (double)x * x, e[3] += (double)x * y, e[4] += (double)y * y, e[5] += 1;
                    if (x == 0 || y == 0 || x == s.width - 1 || y == s.height - 1) e[6] = 1;
                }
    }
    bool seen(int id, int t) const { return id > 0 && (size_t)id < c.size() && c[(size_t)id][t][5] > 0; }
    double count(int id, int t) const { return c[(size_t)id][t][5]; }
    double x(int id, int t) const { return c[(size_t)id][t][0] / count(id, t); }
    double y(int id, int t) const { return c[(size_t)id][t][1] / count(id, t); }
    bool on_border(int id, int t) const { return c[(size_t)id][t][6] > 0; }
    // The mask's principal axis (radians, mod pi) and the ratio of its second moments along the two axes.
    std::pair<double, double> axis(int id, int t) const {
        const auto& e = c[(size_t)id][t];
        const double n = e[5], cx = e[0] / n, cy = e[1] / n;
        const double sxx = e[2] / n - cx * cx, sxy = e[3] / n - cx * cy, syy = e[4] / n - cy * cy;
        const double half = 0.5 * (sxx + syy), r = std::hypot(0.5 * (sxx - syy), sxy);
        return {0.5 * std::atan2(2 * sxy, sxx - syy), (half + r) / std::max(half - r, 1e-9)};
    }
};

// An object's motion from frame t to t + 1 about its mask's centroid c in t: x' = c + d + A (x - c), with A
// a rotation times a scale (the identity where the masks do not show one).
struct PairMotion {
    double a[4] = {1, 0, 0, 1};
    std::array<double, 2> apply(std::array<double, 2> p, const double c[2], const double d[2]) const {
        const double ux = p[0] - c[0], uy = p[1] - c[1];
        return {c[0] + d[0] + a[0] * ux + a[1] * uy, c[1] + d[1] + a[2] * ux + a[3] * uy};
    }
    std::array<double, 2> inverse(std::array<double, 2> q, const double c[2], const double d[2]) const {
        const double ux = q[0] - c[0] - d[0], uy = q[1] - c[1] - d[1], det = a[0] * a[3] - a[1] * a[2];
        return {c[0] + (a[3] * ux - a[1] * uy) / det, c[1] + (-a[2] * ux + a[0] * uy) / det};
    }
};

// Per object and frame pair, the turn (and, away from the border, the change of size) of its mask's
// principal axes where both masks have a clear axis (second moments >= 1.5 : 1), neither touches the
// border nor changes its area by more than a tenth, and the turned mask covers the next one at least as
// well as the shifted one does (IoU); else the identity. [objects + 1][T - 1].
std::vector<std::vector<PairMotion>> mask_turns(const Scene& s, const MaskMoments& mm) {
    const int T = s.frames, W = s.width, H = s.height;
    std::vector<std::vector<PairMotion>> out((size_t)s.objects + 1, std::vector<PairMotion>((size_t)std::max(T - 1, 0)));
    constexpr double kMinElongation = 1.5, kMaxScaleStep = 0.05;
    for (int id = 1; id <= s.objects; ++id)
        for (int t = 0; t + 1 < T; ++t) {
            if (mm.count(id, t) < 20 || mm.count(id, t + 1) < 20) continue;
            const auto [th0, e0] = mm.axis(id, t);
            const auto [th1, e1] = mm.axis(id, t + 1);
            if (e0 < kMinElongation || e1 < kMinElongation) continue;
            const double turn = std::remainder(th1 - th0, 3.14159265358979323846);  // axes are mod pi
            // A mask that grows or shrinks by more than a tenth in a frame is being covered or uncovered
            // (or cut by the border), not turning: its axes say nothing of the object's.
            const double scale = std::sqrt(mm.count(id, t + 1) / mm.count(id, t));
            if (std::abs(scale - 1.0) > kMaxScaleStep || mm.on_border(id, t) || mm.on_border(id, t + 1)) continue;
            PairMotion m;
            m.a[0] = scale * std::cos(turn), m.a[1] = -scale * std::sin(turn);
            m.a[2] = scale * std::sin(turn), m.a[3] = scale * std::cos(turn);
            const double c[2] = {mm.x(id, t), mm.y(id, t)};
            const double d[2] = {mm.x(id, t + 1) - c[0], mm.y(id, t + 1) - c[1]};
            // The overlap of frame t's mask moved by the motion with frame t + 1's: the pixels of t + 1's mask
            // whose preimage (nearest pixel) lies in t's.
            auto iou = [&](const PairMotion& pm) {
                double hit = 0;
                for (int y = 0; y < H; ++y)
                    for (int x = 0; x < W; ++x) {
                        if (s.label_ids[t + 1][(size_t)y * W + x] != id) continue;
                        const auto q = pm.inverse({(double)x, (double)y}, c, d);
                        const int qx = (int)std::lround(q[0]), qy = (int)std::lround(q[1]);
                        if (qx >= 0 && qy >= 0 && qx < W && qy < H && s.label_ids[t][(size_t)qy * W + qx] == id) ++hit;
                    }
                return hit / (mm.count(id, t) + mm.count(id, t + 1) - hit);
            };
            if (iou(m) >= iou(PairMotion{})) out[(size_t)id][(size_t)t] = m;
        }
    return out;
}

// Where object `id`'s point p at frame u is at frame v (both seen): moved pair by pair by the prep's
// registered translation (Scene::object_motion) where the pair has one, else by the shift of the mask's
// centroid, across frames without the mask from the last frame with it to the next; and turned about the
// centroid by the pair's `turns` (mask_turns; none: translation only). Without registered motion or turns
// that is p plus the centroid's shift from u to v. A centroid lags where the visible mask is cut by the
// border or an occluder; the registration follows the object's pixels.
std::array<double, 2> object_carry(const Scene& s, const MaskMoments& mm, const std::vector<PairMotion>* turns, int id,
                                   int u, int v, std::array<double, 2> p) {
    const int dir = v > u ? 1 : -1;
    const auto* reg = id >= 1 && (size_t)id <= s.object_motion.size() ? &s.object_motion[(size_t)id - 1] : nullptr;
    int last = u;  // the last frame passed where the object is seen
    for (int a = u; a != v; a += dir) {
        const int b = a + dir, pair = dir > 0 ? a : b;  // pair t holds the motion t -> t + 1
        const auto* m = reg ? &(*reg)[(size_t)pair] : nullptr;
        const bool registered = m && (*m)[2] > 0.5f;
        if (!registered && !mm.seen(id, b)) continue;  // bridged from `last` to the next frame with the mask
        if (!registered && last != a) {
            p[0] += mm.x(id, b) - mm.x(id, last), p[1] += mm.y(id, b) - mm.y(id, last);
            last = b;
            continue;
        }
        const double c[2] = {mm.x(id, pair), mm.y(id, pair)};
        const double d[2] = {registered ? (*m)[0] : mm.x(id, pair + 1) - c[0],
                             registered ? (*m)[1] : mm.y(id, pair + 1) - c[1]};
        const PairMotion pm = turns ? (*turns)[(size_t)pair] : PairMotion{};
        p = dir > 0 ? pm.apply(p, c, d) : pm.inverse(p, c, d);
        last = b;
    }
    return p;
}

// Where an object's target lands on the background (mask id 0) in a frame where the object is seen, it
// moves to the centre of the nearest pixel of that object's mask (init_mask_snap): the masks say the
// object is there, and a layered background cannot hide it. Targets inside another object's region (an
// occluder) or outside the image stay. X [T, 3n] in NDC, obj [n] (0: a background seed, untouched).
// One object and frame at a time, the nearest-pixel map built only where a target moves: O(HW) memory.
// With hide_px > 0 (init_mask_hide) a target more than hide_px from the mask but inside the mask's convex
// hull (where an occluder the masks call background cuts the object, not where a carry missed its edge)
// stays where it is, at depth hide_z: behind the background.
void snap_to_masks(const Scene& s, const MaskMoments& mm, const std::vector<int>& obj, std::vector<float>& X, size_t n,
                   float hide_px, float hide_z) {
    const int T = s.frames, W = s.width, H = s.height;
    cv::Mat outside(H, W, CV_8U), dist, nearest;
    std::vector<int> where;  // nearest-pixel label -> pixel index
    std::vector<cv::Point> pts, hull;  // object k's mask pixels at t and their convex hull (with hide_px > 0)
    for (int t = 0; t < T; ++t) {
        const auto& ids = s.label_ids[t];
        for (int k = 1; k <= s.objects; ++k) {
            if (!mm.seen(k, t)) continue;
            bool built = false;
            for (size_t i = 0; i < n; ++i) {
                if (obj[i] != k) continue;
                float* p = &X[(size_t)t * 3 * n + 3 * i];
                const double x = (p[0] + 1.0) * 0.5 * W - 0.5, y = (p[1] + 1.0) * 0.5 * H - 0.5;
                const int xi = (int)std::lround(x), yi = (int)std::lround(y);
                if (xi < 0 || yi < 0 || xi >= W || yi >= H || ids[(size_t)yi * W + xi] != 0) continue;
                // Behind an occluder the layered depth shows in front of the object: hidden there, not misplaced.
                if (DepthMap::occluder(s, t, (float)x, (float)y)) continue;
                if (!built) {
                    // Zeros at k's pixels; each pixel's label names its nearest zero pixel.
                    pts.clear();
                    for (int v = 0; v < H; ++v)
                        for (int u = 0; u < W; ++u) {
                            const bool on = ids[(size_t)v * W + u] == k;
                            outside.at<uint8_t>(v, u) = on ? 0 : 1;
                            if (on && hide_px > 0.f) pts.emplace_back(u, v);
                        }
                    cv::distanceTransform(outside, dist, nearest, cv::DIST_L2, cv::DIST_MASK_5, cv::DIST_LABEL_PIXEL);
                    where.assign((size_t)W * H + 1, -1);
                    for (int v = 0; v < H; ++v)
                        for (int u = 0; u < W; ++u)
                            if (ids[(size_t)v * W + u] == k) where[(size_t)nearest.at<int>(v, u)] = v * W + u;
                    hull.clear();
                    if (pts.size() >= 3) cv::convexHull(pts, hull);
                    built = true;
                }
                if (hull.size() >= 3 && dist.at<float>(yi, xi) > hide_px &&
                    cv::pointPolygonTest(hull, cv::Point2f((float)x, (float)y), false) >= 0) {
                    p[2] = hide_z;
                    continue;
                }
                const int j = where[(size_t)nearest.at<int>(yi, xi)];
                if (j < 0) continue;
                // Onto that pixel, keeping the target's offset within its own (targets snapped to one pixel stay apart).
                p[0] = (float)(((j % W) + (x - xi) + 0.5) / (0.5 * W) - 1.0);
                p[1] = (float)(((j / W) + (y - yi) + 0.5) / (0.5 * H) - 1.0);
            }
        }
    }
}

// Per frame t, the nearest frame where ok is set (the earlier one of two as near), or `none` where ok is
// nowhere set: two sweeps, O(T).
std::vector<int> nearest_where(const std::vector<uint8_t>& ok, int none) {
    const int T = (int)ok.size();
    std::vector<int> before(T, -1), out(T, none);
    for (int t = 0, last = -1; t < T; ++t) before[t] = last = ok[t] ? t : last;
    for (int t = T - 1, next = -1; t >= 0; --t) {
        next = ok[t] ? t : next;
        const int b = before[t];
        if (b >= 0 && (next < 0 || t - b <= next - t)) out[t] = b;
        else if (next >= 0) out[t] = next;
    }
    return out;
}
}  // namespace

HostModel initialise_model(Runtime& rt, const Scene& s, const TrainConfig& cfg, std::string* how) {
    HostModel m;
    m.config = model_config(s, cfg);
    const int T = s.frames, W = s.width, H = s.height, NB = m.config.nb(), A = m.config.attributes();
    const size_t hw = (size_t)W * H;
    std::mt19937 rng(cfg.seed);
    auto uni = [&](double lo, double hi) { return lo + (hi - lo) * (rng() / 4294967296.0); };
    const DepthMap dm = depth_map(s);
    auto ndc_x = [&](double x) { return (x + 0.5) / (0.5 * W) - 1.0; };
    auto ndc_y = [&](double y) { return (y + 0.5) / (0.5 * H) - 1.0; };
    auto colour = [&](int t, float x, float y, int c) {
        const int xi = std::clamp((int)std::lround(x), 0, W - 1), yi = std::clamp((int)std::lround(y), 0, H - 1);
        return s.images[t][(size_t)c * hw + (size_t)yi * W + xi];
    };
    size_t n = cfg.init_gaussians;
    struct Seed {
        int t;
        int point;  // track index, or -1
        float x, y;
    };
    std::vector<Seed> seeds;
    std::string method;
    if (s.has_tracks()) {
        std::vector<std::pair<int, int>> cand;  // (query frame, point) visible at its query frame
        for (const auto& [q, tr] : s.tracks)
            for (int p = 0; p < s.track_points; ++p)
                if (tr[((size_t)q * s.track_points + p) * 4 + 2] > 0.5f) cand.emplace_back(q, p);
        std::shuffle(cand.begin(), cand.end(), rng);
        n = std::min(n, cand.size());
        for (size_t i = 0; i < n; ++i) {
            const auto& tr = s.tracks.at(cand[i].first);
            const float* d = &tr[((size_t)cand[i].first * s.track_points + cand[i].second) * 4];
            seeds.push_back({cand[i].first, cand[i].second, d[0], d[1]});
        }
        const char* lifted = !dm.on                            ? "constant depth"
                             : s.depth_source == "masks"       ? "the masks' layered depth"
                             : s.depth_source == "occlusions" ? "the occlusions' layered depth"
                                                               : "the depth prior";
        method = "tracks lifted with " + std::string(lifted) +
                 ", trajectories fitted by least squares";
    } else if (dm.on) {
        for (size_t i = 0; i < n; ++i) seeds.push_back({(int)(rng() % T), -1, (float)uni(0, W - 1), (float)uni(0, H - 1)});
        method = "depth-lifted pixels";
    } else {
        method = "random box";
    }
    if (n == 0) throw InputError("the scene gives no point to initialise from");
    m.resize(n);
    const double spacing_px = std::sqrt((double)hw / (double)n);
    const double sigma_px = 0.6 * spacing_px;
    for (size_t i = 0; i < n; ++i) {
        m.quats[4 * i] = 1.f;
        m.log_scales[3 * i + 0] = (float)std::log(sigma_px / (0.5 * W));
        m.log_scales[3 * i + 1] = (float)std::log(sigma_px / (0.5 * H));
        m.log_scales[3 * i + 2] = (float)std::log(sigma_px / (0.5 * W));
        m.opacity_logits[i] = opacity_logit(cfg.init_opacity);
    }
    if (method == "random box") {
        for (size_t i = 0; i < n; ++i) {
            m.means[3 * i + 0] = (float)uni(-1, 1);
            m.means[3 * i + 1] = (float)uni(-1, 1);
            m.means[3 * i + 2] = (float)uni(0.5, 1.5);  // the paper's z in [0, 1] would sit on the near plane
            for (int c = 0; c < 3; ++c) m.colors[3 * i + c] = (float)uni(0, 1);
        }
    } else if (seeds[0].point < 0) {
        for (size_t i = 0; i < n; ++i) {
            const auto& sd = seeds[i];
            m.means[3 * i + 0] = (float)ndc_x(sd.x);
            m.means[3 * i + 1] = (float)ndc_y(sd.y);
            m.means[3 * i + 2] = dm.z(s, sd.t, sd.x, sd.y);
            for (int c = 0; c < 3; ++c) m.colors[3 * i + c] = colour(sd.t, sd.x, sd.y, c);
        }
    } else {
        // Positions of every seed track at every frame (outside its visible span carried on or held, below),
        // X [T, 3n]; trajectory [mean, coefs] = M X with M = (A^T A + lambda D)^-1 A^T.
        std::vector<float> X((size_t)T * 3 * n);
        // Co-moving neighbours are looked for within two grid spacings of the prior's query points.
        const float spacing = (float)std::sqrt((double)hw / std::max(s.track_points, 1));
        const float radius = 2.f * spacing;
        std::unique_ptr<TrackIndex> index;
        if (cfg.init_neighbours) {
            index = std::make_unique<TrackIndex>(s, radius);
            method += ", short tracks carried on by co-moving neighbours";
        }
        const bool has_ids = s.objects > 0 && (int)s.label_ids.size() == T;
        // Targets far off their object's mask hidden behind the background where the depth prior is the masks'
        // layers (kHidePx, kHideDepth).
        const bool hide = cfg.init_mask_snap && cfg.init_mask_hide && s.depth_source == "masks" && dm.on;
        std::unique_ptr<MaskMoments> centroids;
        std::vector<std::vector<PairMotion>> turns;
        if (cfg.init_mask_carry && has_ids) {
            centroids = std::make_unique<MaskMoments>(s);
            method += ", objects' unseen frames carried by their masks";
            if (cfg.init_mask_turn) {
                turns = mask_turns(s, *centroids);
                method += " (turning with them)";
            }
            if (cfg.init_mask_snap) method += ", objects' targets kept on their masks";
            if (hide) method += " (hidden behind the background far off them)";
        }
        std::vector<float> px(T), py(T);
        std::vector<uint8_t> known(T);
        std::vector<int> seed_obj(n);  // each seed's object (0: the background)
        size_t front_seeds = 0;         // background seeds put in front on occluders
        for (size_t i = 0; i < n; ++i) {
            const auto& sd = seeds[i];
            const auto& tr = s.tracks.at(sd.t);
            auto at = [&](int t) { return &tr[((size_t)t * s.track_points + sd.point) * 4]; };
            for (int t = 0; t < T; ++t) {
                known[t] = at(t)[2] > 0.5f;
                px[t] = at(t)[0], py[t] = at(t)[1];
            }
            // Outside its visible frames a track is carried on by its co-moving neighbours (init_neighbours),
            // then, where still unknown, held at its nearest known position or, with init_extrapolate, goes on
            // at the velocity of its first / last known frames (up to 3 frames apart; below 0.25 px a frame:
            // held): held, a short track of a moving object leaves a static trail of its colour in front.
            // The seed's object (its mask id at its query point; 0: the background, which is not carried).
            const int obj = has_ids ? s.label_ids[sd.t][(size_t)std::clamp((int)std::lround(sd.y), 0, H - 1) * W +
                                                         std::clamp((int)std::lround(sd.x), 0, W - 1)]
                                    : 0;
            seed_obj[i] = obj;
            if (index) carry_by_neighbours(*index, T, radius, px, py, known, has_ids ? &s : nullptr, obj);
            int f0 = -1, f1 = -1;
            for (int t = 0; t < T; ++t)
                if (known[t]) f1 = t, f0 = f0 < 0 ? t : f0;
            float v0[2] = {0, 0}, v1[2] = {0, 0};
            if (cfg.init_extrapolate && f0 >= 0) {
                auto velocity = [&](int a, int dir, float* v) {
                    int b = -1;
                    for (int k = 1; k <= 3; ++k)
                        if (a + dir * k >= 0 && a + dir * k < T && known[a + dir * k]) b = a + dir * k;
                    if (b < 0) return;
                    v[0] = (px[b] - px[a]) / (float)(b - a);
                    v[1] = (py[b] - py[a]) / (float)(b - a);
                    if (std::hypot(v[0], v[1]) < 0.25f) v[0] = v[1] = 0.f;
                };
                velocity(f0, +1, v0);
                velocity(f1, -1, v1);
            }
            std::vector<uint8_t> visible(T);
            for (int t = 0; t < T; ++t) visible[t] = at(t)[2] > 0.5f;
            const std::vector<int> near_known = nearest_where(known, sd.t), near_visible = nearest_where(visible, sd.t);
            for (int t = 0; t < T; ++t) {
                const int u = near_known[t];
                float x = px[u], y = py[u];
                if (centroids && obj > 0 && t != u && centroids->seen(obj, u)) {
                    // Carried with its object from u to the frame nearest t (from u's side) where the object is
                    // seen (object_carry), so that an object gone from view stays where it was last seen.
                    int v = t;
                    while (v != u && !centroids->seen(obj, v)) v += t > u ? -1 : 1;
                    const auto q = object_carry(s, *centroids, turns.empty() ? nullptr : &turns[(size_t)obj], obj, u, v, {x, y});
                    x = (float)q[0], y = (float)q[1];
                } else {
                    if (t < f0) x += v0[0] * (float)(t - f0), y += v0[1] * (float)(t - f0);
                    if (t > f1) x += v1[0] * (float)(t - f1), y += v1[1] * (float)(t - f1);
                }
                // The depth is the track's own surface's: lifted at its nearest visible frame.
                const int w = near_visible[t];
                X[(size_t)t * 3 * n + 3 * i + 0] = (float)ndc_x(x);
                X[(size_t)t * 3 * n + 3 * i + 1] = (float)ndc_y(y);
                X[(size_t)t * 3 * n + 3 * i + 2] = dm.z(s, w, at(w)[0], at(w)[1]);
            }
            if (cfg.init_depth_hold) hold_depth_jumps(X, T, n, i, sd.t, kMaxDepthStep);
            if (obj == 0 && dm.on && s.depth_source == "masks") {
                // A background track seen on an occluder of the masks' layered depth in kOccluderFrames frames
                // or more is that occluder's surface: in front of the objects in every frame, so that it hides
                // them where it crosses them, and not only in the frames the masks show it doing so.
                int on_occluder = 0;
                for (int t = 0; t < T; ++t)
                    if (visible[t] && DepthMap::occluder(s, t, at(t)[0], at(t)[1])) ++on_occluder;
                if (on_occluder >= kOccluderFrames) {
                    const float zf = (float)(0.5 + 1.5 * dm.lowest);
                    for (int t = 0; t < T; ++t) X[(size_t)t * 3 * n + 3 * i + 2] = zf;
                    ++front_seeds;
                }
            }
            for (int c = 0; c < 3; ++c) m.colors[3 * i + c] = colour(sd.t, sd.x, sd.y, c);
        }
        if (front_seeds) method += ", " + std::to_string(front_seeds) + " background tracks over occluders in front";
        if (centroids && cfg.init_mask_snap) snap_to_masks(s, *centroids, seed_obj, X, n, hide ? kHidePx : 0.f, kHideDepth);
        const int K = 1 + NB;
        Eigen::MatrixXd Am(T, K);
        for (int t = 0; t < T; ++t) {
            const auto b = trajectory_basis(m.config.P, m.config.L, m.config.tau(t));
            Am(t, 0) = 1.0;
            for (int j = 0; j < NB; ++j) Am(t, 1 + j) = b[j];
        }
        Eigen::MatrixXd N = Am.transpose() * Am;
        // A ridge on the coefficients, not on the mean, and on the linear term only enough to keep a one-frame
        // clip solvable: with 25 unknowns for a 24-frame clip the ridge chooses the solution, and with its
        // full weight on the linear term it shared a uniform motion among the Fourier terms, whose slope
        // vanishes at the clip's ends (a fast object's start lagged 3 px; docs/RESULTS.md).
        for (int j = 1; j < K; ++j) N(j, j) += (j == 1 && m.config.P >= 1 ? 1e-6 : 1e-2) * T;
        const Eigen::MatrixXd M = N.ldlt().solve(Am.transpose());  // [K, T]
        std::vector<float> Mf((size_t)K * T);
        for (int r = 0; r < K; ++r)
            for (int t = 0; t < T; ++t) Mf[(size_t)r * T + t] = (float)M(r, t);
        auto dM = rt.upload(Mf, "init.M");
        auto dX = rt.upload(X, "init.X");
        auto dC = rt.alloc<float>((size_t)K * 3 * n, "init.C");
        blas::gemm(rt, false, false, (size_t)K, 3 * n, (size_t)T, 1.0f, dM, (size_t)T, dX, 3 * n, 0.0f, dC, 3 * n);
        const auto C = rt.read(dC);
        for (size_t i = 0; i < n; ++i)
            for (int c = 0; c < 3; ++c) {
                m.means[3 * i + c] = C[3 * i + c];
                for (int j = 0; j < NB; ++j) m.pos_coefs[(i * NB + j) * 3 + c] = C[(size_t)(1 + j) * 3 * n + 3 * i + c];
            }
    }
    for (size_t i = 0; i < n * (size_t)A; ++i) m.attributes[i] = 0.f;
    // A seed on an object (its mask id at its query pixel) starts labelled as it, one-hot, so that the
    // per-Gaussian mask term holds it from the first step; the label loss refines the labels from there.
    if (cfg.init_labels && m.config.labels > 0 && (int)s.label_ids.size() == T) {
        size_t labelled = 0;
        for (size_t i = 0; i < seeds.size() && i < n; ++i) {
            const auto& sd = seeds[i];
            const int obj = s.label_ids[sd.t][(size_t)std::clamp((int)std::lround(sd.y), 0, H - 1) * W +
                                              std::clamp((int)std::lround(sd.x), 0, W - 1)];
            if (obj > 0 && obj <= m.config.labels) m.attributes[i * A + (size_t)(obj - 1)] = 1.f, ++labelled;
        }
        if (labelled) method += ", labels from the masks";
    }
    if (how) *how = method + " (" + std::to_string(n) + " Gaussians)";
    return m;
}

}  // namespace vgr
