// Owns: the layered depth from the motion prior's occlusions (occlusion_depth.hpp; docs/training.md "Depth
// order from occlusions").
#include "train/occlusion_depth.hpp"

#include <algorithm>
#include <cmath>
#include <utility>
#include <Eigen/Sparse>
#include <opencv2/imgproc.hpp>

#include "train/track_index.hpp"

namespace vgr {

namespace {

// Co-moving neighbours: two tracks seen together in at least kMinCommon frames whose offset stays within
// kDriftPx + kDriftRel x its length of the offset where first seen together.
constexpr int kMinCommon = 4;
constexpr float kDriftPx = 0.75f, kDriftRel = 0.25f;
// A track's end is read at the kLookFrames frames after it, around where its own motion would have carried
// it (within kLookCells x the tracks' spacing): an occlusion when at least kMinOthers of the tracks seen
// there move otherwise (their velocity off the ended track's by more than kOtherPx + kOtherRel |v|) and
// none moves with it (within kSamePx + kSameRel |v|).
constexpr int kLookFrames = 3, kMinOthers = 3, kMaxPairs = 4;
constexpr float kLookCells = 0.75f, kSamePx = 0.4f, kSameRel = 0.2f, kOtherPx = 0.8f, kOtherRel = 0.3f;
// The solve: links weigh 1, an order pair kPairWeight while the pair is less than a layer apart; the depths'
// pull to 0 (their gauge) kGauge; kActiveRounds rounds of dropping satisfied pairs.
constexpr double kPairWeight = 1.0, kGauge = 1e-3;
constexpr int kActiveRounds = 4;

bool comoving(const TrackIndex& tr, int T, size_t i, size_t j) {
    int common = 0;
    float ox = 0, oy = 0, tol = 0;
    for (int t = 0; t < T; ++t) {
        if (!tr.seen(i, t) || !tr.seen(j, t)) continue;
        const float dx = tr.at(i, t)[0] - tr.at(j, t)[0], dy = tr.at(i, t)[1] - tr.at(j, t)[1];
        if (common++ == 0) {
            ox = dx, oy = dy;
            tol = kDriftPx + kDriftRel * std::sqrt(dx * dx + dy * dy);
        } else if (std::hypot(dx - ox, dy - oy) > tol) {
            return false;
        }
    }
    return common >= kMinCommon;
}

// Velocity of track k into frame t from frame t - dir, when seen at both.
bool velocity(const TrackIndex& tr, size_t k, int t, int dir, float& vx, float& vy) {
    if (!tr.seen(k, t) || !tr.seen(k, t - dir)) return false;
    vx = tr.at(k, t)[0] - tr.at(k, t - dir)[0];
    vy = tr.at(k, t)[1] - tr.at(k, t - dir)[1];
    return true;
}

}  // namespace

std::vector<float> occlusion_track_depths(const Scene& s, OcclusionDepthStats* stats) {
    const int T = s.frames;
    if (!s.has_tracks() || s.track_points <= 0 || T < 2) return {};
    const int W = s.width, H = s.height;
    const float g = (float)std::sqrt((double)W * H / (double)s.track_points);  // the prior's grid spacing
    const TrackIndex tr(s, g);  // cells of g: the 3x3 around a point hold every track within g of it
    std::vector<int> query;     // [K] each track's query frame
    for (const auto& [q, data] : s.tracks) query.insert(query.end(), (size_t)s.track_points, q);
    const size_t K = tr.size();

    // Links: at its query frame, each track against up to 3 tracks of each of the 9 cells around it.
    std::vector<std::pair<uint32_t, uint32_t>> links;
    for (size_t i = 0; i < K; ++i) {
        const int q = query[i];
        if (!tr.seen(i, q)) continue;
        const float x = tr.at(i, q)[0], y = tr.at(i, q)[1];
        size_t last_cell = (size_t)-1;
        int tried = 0;
        tr.near_by_cell(q, x, y, [&](size_t c, size_t j) {
            if (c != last_cell) last_cell = c, tried = 0;
            if (j <= i || tried >= 3) return;
            const float dx = tr.at(j, q)[0] - x, dy = tr.at(j, q)[1] - y;
            if (dx * dx + dy * dy > 2.25f * g * g) return;
            ++tried;
            if (comoving(tr, T, i, j)) links.emplace_back((uint32_t)i, (uint32_t)j);
        });
    }

    // Occlusion events: where a track ends (towards either end of the clip) inside the image, the tracks seen
    // in the next frames around where it would have gone.
    std::vector<std::pair<uint32_t, uint32_t>> pairs;  // (behind, in front)
    size_t events = 0;
    const float margin = g;
    std::vector<std::pair<float, uint32_t>> found;
    for (size_t a = 0; a < K; ++a) {
        const int q = query[a];
        if (!tr.seen(a, q)) continue;
        for (int dir : {1, -1}) {
            int t = q;
            while (tr.seen(a, t + dir)) t += dir;
            if (t + dir < 0 || t + dir >= T) continue;  // seen to the clip's end
            const float x = tr.at(a, t)[0], y = tr.at(a, t)[1];
            if (x < margin || y < margin || x > W - 1 - margin || y > H - 1 - margin) continue;  // left the image
            float vx = 0, vy = 0, wx, wy;
            int nv = 0;
            for (int u = t; u != t - 2 * dir; u -= dir)
                if (velocity(tr, a, u, dir, wx, wy)) vx += wx, vy += wy, ++nv;
            if (nv) vx /= (float)nv, vy /= (float)nv;
            const float speed = std::hypot(vx, vy);
            const float same = kSamePx + kSameRel * speed, other = kOtherPx + kOtherRel * speed;
            int n_same = 0, n_other = 0;
            std::vector<uint32_t> fronts;
            for (int k = 1; k <= kLookFrames; ++k) {
                const int u = t + k * dir;
                if (u < 0 || u >= T) break;
                const float px = x + vx * (float)k, py = y + vy * (float)k, r = kLookCells * g;
                found.clear();
                tr.near(u, px, py, [&](size_t j) {
                    const float dx = tr.at(j, u)[0] - px, dy = tr.at(j, u)[1] - py;
                    const float d2 = dx * dx + dy * dy;
                    if (d2 <= r * r) found.emplace_back(d2, (uint32_t)j);
                });
                std::sort(found.begin(), found.end());
                int used = 0;
                for (const auto& [d2, j] : found) {
                    if (used >= 4) break;
                    if (j == a) continue;  // the ended track itself, back after a dropout: not its own occluder
                    float jx, jy;
                    if (!velocity(tr, j, u, dir, jx, jy)) continue;
                    ++used;
                    const float dv = std::hypot(jx - vx, jy - vy);
                    if (dv <= same) ++n_same;
                    else if (dv >= other) {
                        ++n_other;
                        if (std::find(fronts.begin(), fronts.end(), j) == fronts.end()) fronts.push_back(j);
                    }
                }
            }
            if (n_same > 0 || n_other < kMinOthers) continue;
            ++events;
            for (size_t f = 0; f < fronts.size() && (int)f < kMaxPairs; ++f) pairs.emplace_back((uint32_t)a, fronts[f]);
        }
    }

    // The solve: min sum over links (d_i - d_j)^2 + w sum over active pairs (d_b - d_f - 1)^2 + g sum d^2,
    // a pair active while d_b - d_f < 1 (larger = farther).
    std::vector<float> depth(K, 0.f);
    if (!pairs.empty()) {
        std::vector<uint8_t> active(pairs.size(), 1);
        Eigen::VectorXd d = Eigen::VectorXd::Zero((Eigen::Index)K);
        for (int round = 0; round < kActiveRounds; ++round) {
            std::vector<Eigen::Triplet<double>> trip;
            trip.reserve(4 * (links.size() + pairs.size()) + K);
            Eigen::VectorXd b = Eigen::VectorXd::Zero((Eigen::Index)K);
            auto spring = [&](uint32_t i, uint32_t j, double w) {
                trip.emplace_back(i, i, w);
                trip.emplace_back(j, j, w);
                trip.emplace_back(i, j, -w);
                trip.emplace_back(j, i, -w);
            };
            for (const auto& [i, j] : links) spring(i, j, 1.0);
            for (size_t p = 0; p < pairs.size(); ++p) {
                if (!active[p]) continue;
                const auto [bk, fk] = pairs[p];
                spring(bk, fk, kPairWeight);
                b[bk] += kPairWeight;
                b[fk] -= kPairWeight;
            }
            for (size_t k = 0; k < K; ++k) trip.emplace_back((int)k, (int)k, kGauge);
            Eigen::SparseMatrix<double> A((Eigen::Index)K, (Eigen::Index)K);
            A.setFromTriplets(trip.begin(), trip.end());
            Eigen::ConjugateGradient<Eigen::SparseMatrix<double>, Eigen::Lower | Eigen::Upper> cg;
            cg.setTolerance(1e-4);
            cg.setMaxIterations(1000);
            cg.compute(A);
            d = cg.solveWithGuess(b, d);
            bool changed = false;
            for (size_t p = 0; p < pairs.size(); ++p) {
                const bool want = d[pairs[p].first] - d[pairs[p].second] < 1.0;
                if (want != (active[p] != 0)) active[p] = want ? 1 : 0, changed = true;
            }
            if (!changed) break;
        }
        for (size_t k = 0; k < K; ++k) depth[k] = std::isfinite(d[(Eigen::Index)k]) ? (float)d[(Eigen::Index)k] : 0.f;
        // An order belongs to regions, not to single tracks: each track takes the median depth of the tracks
        // seen within g of it at its query frame (itself included), which removes the lone depths a deforming
        // surface's tracks get from their own pairs and keeps a surface's where most of its tracks agree.
        std::vector<float> filtered(K), around;
        for (size_t i = 0; i < K; ++i) {
            const int q = query[i];
            filtered[i] = depth[i];
            if (!tr.seen(i, q)) continue;
            const float x = tr.at(i, q)[0], y = tr.at(i, q)[1];
            around.clear();
            tr.near(q, x, y, [&](size_t j) {
                const float dx = tr.at(j, q)[0] - x, dy = tr.at(j, q)[1] - y;
                if (dx * dx + dy * dy <= g * g) around.push_back(depth[j]);
            });
            if (around.empty()) continue;
            std::nth_element(around.begin(), around.begin() + (std::ptrdiff_t)(around.size() / 2), around.end());
            filtered[i] = around[around.size() / 2];
        }
        depth = std::move(filtered);
    }
    if (stats) {
        stats->tracks = K;
        stats->links = links.size();
        stats->events = events;
        stats->pairs = pairs.size();
        std::vector<float> sorted = depth;
        std::sort(sorted.begin(), sorted.end());
        stats->nearest = K ? sorted[(size_t)(0.02 * (K - 1))] : 0.f;
        stats->farthest = K ? sorted[(size_t)(0.98 * (K - 1))] : 0.f;
        const float mid = K ? sorted[K / 2] : 0.f;
        stats->ordered = (size_t)std::count_if(depth.begin(), depth.end(), [&](float v) { return std::abs(v - mid) >= 0.5f; });
        for (const auto& [bk, fk] : pairs) {
            const float gap = depth[bk] - depth[fk];
            stats->kept += gap >= 0.5f;
            stats->contradicted += gap <= -0.5f;
        }
    }
    return depth;
}

bool layered_depth_from_occlusions(Scene& s, OcclusionDepthStats* stats) {
    if (s.has_depth() || s.objects > 0 || !s.has_tracks()) return false;
    OcclusionDepthStats st;
    const auto d = occlusion_track_depths(s, &st);
    if (stats) *stats = st;
    if (d.empty() || st.pairs == 0) return false;
    const float lo = st.nearest, hi = st.farthest;
    if (!(hi - lo >= 0.5f)) return false;  // less than half a layer between near and far: nothing ordered
    const int W = s.width, H = s.height, N = s.track_points;
    const size_t hw = (size_t)W * H;
    auto level = [&](float v) {
        return kLayerObject + (kLayerBackground - kLayerObject) * std::clamp((v - lo) / (hi - lo), 0.f, 1.f);
    };
    const float middle = level(0.f);
    std::vector<std::vector<float>> depth((size_t)s.frames, std::vector<float>(hw, middle));
    std::vector<float> sum(hw);
    std::vector<int> cnt(hw);
    for (int t = 0; t < s.frames; ++t) {
        std::fill(sum.begin(), sum.end(), 0.f);
        std::fill(cnt.begin(), cnt.end(), 0);
        size_t k = 0;
        for (const auto& [q, data] : s.tracks)
            for (int p = 0; p < N; ++p, ++k) {
                const float* e = data.data() + ((size_t)t * N + p) * 4;
                if (e[2] <= 0.5f) continue;
                const int x = (int)std::lround(e[0]), y = (int)std::lround(e[1]);
                if (x < 0 || y < 0 || x >= W || y >= H) continue;
                sum[(size_t)y * W + x] += level(d[k]);
                cnt[(size_t)y * W + x] += 1;
            }
        // Every pixel takes the depth of the nearest seen track's pixel (a Voronoi fill).
        cv::Mat free(H, W, CV_8U, cv::Scalar(1));
        bool any = false;
        for (size_t p = 0; p < hw; ++p)
            if (cnt[p] > 0) free.at<uint8_t>((int)(p / W), (int)(p % W)) = 0, any = true;
        if (!any) continue;
        cv::Mat dist, labels;
        cv::distanceTransform(free, dist, labels, cv::DIST_L2, cv::DIST_MASK_5, cv::DIST_LABEL_PIXEL);
        std::vector<float> of_label((size_t)W * H + 1, middle);
        for (size_t p = 0; p < hw; ++p)
            if (cnt[p] > 0)
                of_label[(size_t)labels.at<int>((int)(p / W), (int)(p % W))] =
                    std::clamp(sum[p] / (float)cnt[p], kLayerObject, kLayerBackground);
        for (size_t p = 0; p < hw; ++p) depth[(size_t)t][p] = of_label[(size_t)labels.at<int>((int)(p / W), (int)(p % W))];
    }
    s.depth = std::move(depth);
    s.depth_source = "occlusions";
    return true;
}

}  // namespace vgr
