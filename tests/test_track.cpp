// Owns: tests of the dense-tracking read-out (src/eval/track_model.hpp, kernels/track/track.cl) and of
// `vgr track`: the kernels against plain CPU references, tracks of a hand-made model whose trajectories and
// occlusions are known exactly, the occlusion rules, and the command's files and bad input.
#include <algorithm>
#include <array>
#include <cmath>
#include <cstdio>
#include <filesystem>
#include <fstream>
#include <random>

#include "doctest/doctest.h"
#include "eval/track_model.hpp"
#include "eval/tracks.hpp"
#include "host/errors.hpp"
#include "model/model.hpp"
#include "run_cli.hpp"
#include "scratch_dir.hpp"
#include "test_devices.hpp"
#include "vgr/splat.hpp"

using namespace vgr;
using namespace vgr::test;
namespace fs = std::filesystem;

namespace {

float logit(float p) { return std::log(p / (1 - p)); }

// 64x48, 5 frames, linear trajectories (P = 1, L = 0: mu(t) = mean + a tau). A: front (z 0.8), moves from
// NDC x -0.5 to 0.5 along y = 0; B: back (z 1.5), still at x = 0.25, covered by A at t = 3 (tau 0.75);
// C: still at (−0.6, 0.6), depth 1.0, alone.
HostModel crossing_model() {
    HostModel m;
    m.config.width = 64, m.config.height = 48, m.config.frames = 5, m.config.P = 1, m.config.L = 0;
    m.resize(3);
    const float sx = std::log(2.0f / 32), sy = std::log(2.0f / 24), sz = std::log(0.05f);
    const float pos[3][3] = {{-0.5f, 0.f, 0.8f}, {0.25f, 0.f, 1.5f}, {-0.6f, 0.6f, 1.0f}};
    const float vel[3][3] = {{1.0f, 0.f, 0.f}, {0.f, 0.f, 0.f}, {0.f, 0.f, 0.f}};
    for (int i = 0; i < 3; ++i) {
        for (int c = 0; c < 3; ++c) {
            m.means[3 * i + c] = pos[i][c];
            m.pos_coefs[3 * i + c] = vel[i][c];
            m.colors[3 * i + c] = 0.3f + 0.2f * i;
        }
        m.quats[4 * i] = 1;
        m.log_scales[3 * i] = sx, m.log_scales[3 * i + 1] = sy, m.log_scales[3 * i + 2] = sz;
        m.opacity_logits[i] = logit(0.98f);
    }
    return m;
}

std::array<float, 2> pixel_of(const HostModel& m, int i, int t) {
    const double tau = m.config.tau(t);
    const double x = m.means[3 * i] + tau * m.pos_coefs[3 * i], y = m.means[3 * i + 1] + tau * m.pos_coefs[3 * i + 1];
    return {(float)((x + 1) * 0.5 * m.config.width - 0.5), (float)((y + 1) * 0.5 * m.config.height - 0.5)};
}

eval::TrackSet queries_at(const HostModel& m, const std::vector<std::array<int, 2>>& gauss_frame) {
    eval::TrackSet q;
    q.frames = m.config.frames, q.width = m.config.width, q.height = m.config.height;
    for (auto [i, t] : gauss_frame) {
        const auto p = pixel_of(m, i, t);
        q.queries.insert(q.queries.end(), {(float)t, p[0], p[1]});
    }
    return q;
}


// Random inputs of the blend kernels: n Gaussians with P + 2L basis functions at T times tau0 + dtau t, and
// Q queries of K (id, weight) pairs, every `skip`-th weight 0 (left out by the gate), the last query empty.
struct BlendInputs {
    std::vector<float> means, coefs, basis, w;
    std::vector<uint32_t> ids;
};
BlendInputs random_blend_inputs(std::mt19937& rng, int n, int Q, int K, int T, int P, int L, double tau0, double dtau, int skip) {
    const int NB = P + 2 * L;
    std::uniform_real_distribution<float> u(-1, 1);
    BlendInputs b;
    b.means.resize(3 * (size_t)n), b.coefs.resize((size_t)n * NB * 3), b.basis.resize((size_t)T * NB);
    b.w.resize((size_t)Q * K), b.ids.resize((size_t)Q * K);
    for (auto& v : b.means) v = u(rng);
    for (auto& v : b.coefs) v = 0.3f * u(rng);
    for (int t = 0; t < T; ++t) {
        const auto f = trajectory_basis(P, L, tau0 + dtau * t);
        for (int j = 0; j < NB; ++j) b.basis[(size_t)t * NB + j] = (float)f[j];
    }
    for (size_t k = 0; k < b.ids.size(); ++k) {
        b.ids[k] = rng() % n;
        b.w[k] = (int)(k % skip) == skip - 1 ? 0.f : 0.5f + 0.5f * u(rng);
    }
    for (int k = 0; k < K; ++k) b.w[(size_t)(Q - 1) * K + k] = 0.f;
    return b;
}

}  // namespace

TEST_CASE("track: track_blend and track_sample match CPU references on every device") {
    for_each_device([&](Runtime& rt) {
        const int n = 37, Q = 5, K = 4, T = 3, W = 23, H = 17, P = 2, L = 1, NB = P + 2 * L;
        std::mt19937 rng(3);
        std::uniform_real_distribution<float> u(-1, 1);
        const BlendInputs in = random_blend_inputs(rng, n, Q, K, T, P, L, 0.2, 0.3, 3);
        const auto &means = in.means, &coefs = in.coefs, &basis = in.basis, &w = in.w;
        const auto& ids = in.ids;
        auto k_blend = rt.kernel("track/track.cl", "track_blend", "-DTRAJ_P=2 -DTRAJ_L=1");
        auto dm = rt.upload(means, "m"), dc = rt.upload(coefs, "c"), db = rt.upload(basis, "b"), dw = rt.upload(w, "w");
        auto di = rt.upload(ids, "ids");
        auto out = rt.alloc<float>((size_t)Q * T * 4, "out");
        k_blend.args((uint32_t)Q, K, T, W, H, di, dw, dm, dc, db, out);
        rt.launch(k_blend, Range(64, (size_t)T), Range(64, 1));
        const auto got = rt.read(out);
        double worst = 0;
        for (int q = 0; q < Q; ++q)
            for (int t = 0; t < T; ++t) {
                double acc[3] = {0, 0, 0}, ws = 0;
                for (int k = 0; k < K; ++k) {
                    const double wk = w[(size_t)q * K + k];
                    if (wk <= 0) continue;
                    const uint32_t i = ids[(size_t)q * K + k];
                    double mu[3] = {means[3 * i], means[3 * i + 1], means[3 * i + 2]};
                    for (int j = 0; j < NB; ++j)
                        for (int c = 0; c < 3; ++c) mu[c] += (double)basis[(size_t)t * NB + j] * coefs[((size_t)i * NB + j) * 3 + c];
                    acc[0] += wk * ((mu[0] + 1) * 0.5 * W - 0.5);
                    acc[1] += wk * ((mu[1] + 1) * 0.5 * H - 0.5);
                    acc[2] += wk * mu[2];
                    ws += wk;
                }
                const float* v = &got[((size_t)q * T + t) * 4];
                for (int c = 0; c < 3; ++c) worst = std::max(worst, std::abs((ws > 0 ? acc[c] / ws : 0.0) - v[c]));
                worst = std::max(worst, std::abs(ws - v[3]));
            }
        CHECK(worst < 1e-4);

        // Bilinear samples, clamped at the borders.
        std::vector<float> maps((size_t)2 * W * H), last((size_t)W * H), pts = {0.f, 0.f, 3.25f, 4.5f, 22.f, 16.f, -3.f, 20.f, 10.7f, 0.1f};
        for (auto& v : maps) v = u(rng);
        for (auto& v : last) v = u(rng);
        const int NQ = (int)pts.size() / 2;
        auto k_s = rt.kernel("track/track.cl", "track_sample");
        auto dp = rt.upload(pts, "p"), dmap = rt.upload(maps, "maps"), dl = rt.upload(last, "last");
        auto out2 = rt.alloc<float>((size_t)NQ * 3, "out2");
        k_s.args((uint32_t)NQ, 2, W, H, dp, dmap, dl, out2);
        rt.launch(k_s, Range(64), Range(64));
        const auto s = rt.read(out2);
        for (int q = 0; q < NQ; ++q) {
            const double x = std::clamp((double)pts[2 * q], 0.0, W - 1.0), y = std::clamp((double)pts[2 * q + 1], 0.0, H - 1.0);
            const int x0 = std::min((int)std::floor(x), W - 1), y0 = std::min((int)std::floor(y), H - 1);
            const int x1 = std::min(x0 + 1, W - 1), y1 = std::min(y0 + 1, H - 1);
            const double fx = x - x0, fy = y - y0;
            for (int c = 0; c < 3; ++c) {
                const float* m = c < 2 ? &maps[(size_t)c * W * H] : last.data();
                auto at = [&](int xx, int yy) { return (double)m[(size_t)yy * W + xx]; };
                const double want = (1 - fx) * (1 - fy) * at(x0, y0) + fx * (1 - fy) * at(x1, y0) + (1 - fx) * fy * at(x0, y1) +
                                    fx * fy * at(x1, y1);
                CHECK(std::abs(want - s[(size_t)q * 3 + c]) < 1e-5);
            }
        }
    });
}

// The robust blend's CPU reference (track_blend_robust in kernels/track/track.cl), in double: per query and
// frame, the kept Gaussians' pixel motion from the query frame (qframe < 0: positions), its weighted median
// per axis, and the weighted mean (with depth) of the motions within trim px of it (trim <= 0: the medians).
// *margin <- the smallest |distance - trim| met, so a test can see that float rounding cannot flip an inlier.
std::vector<double> robust_blend_ref(int Q, int K, int T, int W, int H, double trim, const std::vector<uint32_t>& ids,
                                     const std::vector<float>& w, const std::vector<int32_t>& qf,
                                     const std::vector<float>& means, const std::vector<float>& coefs,
                                     const std::vector<float>& basis, int NB, double* margin) {
    auto pos = [&](uint32_t i, int t, double* p) {
        double mu[3] = {means[3 * i], means[3 * i + 1], means[3 * i + 2]};
        for (int j = 0; j < NB; ++j)
            for (int c = 0; c < 3; ++c) mu[c] += (double)basis[(size_t)t * NB + j] * coefs[((size_t)i * NB + j) * 3 + c];
        p[0] = (mu[0] + 1) * 0.5 * W - 0.5, p[1] = (mu[1] + 1) * 0.5 * H - 0.5, p[2] = mu[2];
    };
    auto wmedian = [](std::vector<std::pair<double, double>> a, double total) {
        std::sort(a.begin(), a.end());
        double c = 0;
        for (const auto& [v, wk] : a)
            if ((c += wk) >= 0.5 * total) return v;
        return a.back().first;
    };
    std::vector<double> out((size_t)Q * T * 4, 0.0);
    *margin = 1e9;
    for (int q = 0; q < Q; ++q)
        for (int t = 0; t < T; ++t) {
            std::vector<std::array<double, 4>> d;  // du, dv, z, w
            double total = 0;
            for (int k = 0; k < K; ++k) {
                const double wk = w[(size_t)q * K + k];
                if (wk <= 0) continue;
                double p[3], p0[3] = {0, 0, 0};
                pos(ids[(size_t)q * K + k], t, p);
                if (qf[(size_t)q] >= 0) pos(ids[(size_t)q * K + k], qf[(size_t)q], p0);
                d.push_back({p[0] - p0[0], p[1] - p0[1], p[2], wk});
                total += wk;
            }
            if (d.empty()) continue;
            std::vector<std::pair<double, double>> xs, ys, zs;
            for (const auto& e : d) xs.push_back({e[0], e[3]}), ys.push_back({e[1], e[3]}), zs.push_back({e[2], e[3]});
            const double mx = wmedian(xs, total), my = wmedian(ys, total);
            double* o = &out[((size_t)q * T + t) * 4];
            double su = 0, sv = 0, sz = 0, sw = 0;
            for (const auto& e : d) {
                const double dist = std::hypot(e[0] - mx, e[1] - my);
                if (trim > 0) *margin = std::min(*margin, std::abs(dist - trim));
                if (trim > 0 && dist <= trim) su += e[3] * e[0], sv += e[3] * e[1], sz += e[3] * e[2], sw += e[3];
            }
            if (sw > 0) o[0] = su / sw, o[1] = sv / sw, o[2] = sz / sw, o[3] = sw;
            else o[0] = mx, o[1] = my, o[2] = wmedian(zs, total), o[3] = total;
        }
    return out;
}

TEST_CASE("track: track_blend_robust matches its CPU reference and follows the majority's motion where the mean does not") {
    for_each_device([&](Runtime& rt) {
        auto k = rt.kernel("track/track.cl", "track_blend_robust", "-DTRAJ_P=2 -DTRAJ_L=1");
        const int P = 2, L = 1, NB = P + 2 * L;
        auto run = [&](int Q, int K, int T, int W, int H, float trim, const std::vector<uint32_t>& ids, const std::vector<float>& w,
                       const std::vector<int32_t>& qf, const std::vector<float>& means, const std::vector<float>& coefs,
                       const std::vector<float>& basis) {
            auto di = rt.upload(ids, "ids");
            auto dq = rt.upload(qf, "qf");
            auto dw = rt.upload(w, "w"), dm = rt.upload(means, "m"), dc = rt.upload(coefs, "c"), db = rt.upload(basis, "b");
            auto out = rt.alloc<float>((size_t)Q * T * 4, "out");
            k.args((uint32_t)Q, K, T, W, H, trim, di, dw, dq, dm, dc, db, out);
            rt.launch(k, Range(64, (size_t)T), Range(64, 1));
            return rt.read(out);
        };
        {  // Random Gaussians, weights, query frames (one query reads positions), every trim and the median.
            const int n = 41, Q = 7, K = 9, T = 4, W = 31, H = 19;
            std::mt19937 rng(5);
            const BlendInputs in = random_blend_inputs(rng, n, Q, K, T, P, L, 0.1, 0.25, 4);
            const auto &means = in.means, &coefs = in.coefs, &basis = in.basis, &w = in.w;
            const auto& ids = in.ids;
            std::vector<int32_t> qf(Q);
            for (int q = 0; q < Q; ++q) qf[q] = q == 2 ? -1 : (int)(rng() % T);
            for (float trim : {0.f, 1.5f, 4.f}) {
                CAPTURE(trim);
                double margin = 0;
                const auto want = robust_blend_ref(Q, K, T, W, H, trim, ids, w, qf, means, coefs, basis, NB, &margin);
                REQUIRE(margin > 1e-3);  // no inlier decision within float rounding of the radius (a fixed seed)
                const auto got = run(Q, K, T, W, H, trim, ids, w, qf, means, coefs, basis);
                double worst = 0;
                for (size_t e = 0; e < want.size(); ++e) worst = std::max(worst, std::abs(want[e] - got[e]));
                CHECK(worst < 1e-4);
                for (int t = 0; t < T; ++t)  // at its own frame a query's motion is zero
                    if (t == qf[0]) CHECK(got[(size_t)t * 4] == 0.f);
            }
        }
        {  // Three Gaussians at one query pixel: two (weight 0.75) move 5 px right, one (0.25) 20 px down.
            const int T = 2, W = 40, H = 40;
            std::vector<float> means = {0.f, 0.f, 1.f, 0.02f, 0.f, 1.f, 0.f, 0.03f, 1.f}, coefs((size_t)3 * NB * 3, 0.f),
                               basis((size_t)T * NB, 0.f);
            basis[0] = 0.f, basis[NB] = 1.f;  // b_0 = 0 at frame 0, 1 at frame 1; the other functions 0
            coefs[0 * NB * 3 + 0] = coefs[1 * NB * 3 + 0] = 5.f * 2.f / W;  // x: 5 px
            coefs[2 * NB * 3 + 1] = 20.f * 2.f / H;                          // y: 20 px
            const std::vector<uint32_t> ids = {0, 1, 2};
            const std::vector<float> w = {0.4f, 0.35f, 0.25f};
            const std::vector<int32_t> qf = {0};
            const auto trimmed = run(1, 3, T, W, H, 1.f, ids, w, qf, means, coefs, basis);
            CHECK(trimmed[4] == doctest::Approx(5.f));  // frame 1: the majority's motion
            CHECK(trimmed[5] == doctest::Approx(0.f));
            CHECK(trimmed[7] == doctest::Approx(0.75f));  // the inliers' weight
            const auto median = run(1, 3, T, W, H, 0.f, ids, w, qf, means, coefs, basis);
            CHECK(median[4] == doctest::Approx(5.f));
            CHECK(median[5] == doctest::Approx(0.f));
            // The weighted mean (track_blend) lands between the two motions, on neither: (3.75, 5).
            auto k_mean = rt.kernel("track/track.cl", "track_blend", "-DTRAJ_P=2 -DTRAJ_L=1");
            auto di = rt.upload(ids, "ids");
            auto dw = rt.upload(w, "w"), dm = rt.upload(means, "m"), dc = rt.upload(coefs, "c"), db = rt.upload(basis, "b");
            auto out = rt.alloc<float>((size_t)T * 4, "out");
            k_mean.args(1u, 3, T, W, H, di, dw, dm, dc, db, out);
            rt.launch(k_mean, Range(64, (size_t)T), Range(64, 1));
            const auto mean = rt.read(out);
            CHECK(mean[4] - mean[0] == doctest::Approx(3.75f));
            CHECK(mean[5] - mean[1] == doctest::Approx(5.f));
        }
    });
}

TEST_CASE("track: a hand-made model is tracked exactly, and a point is occluded where a nearer one covers it") {
    const HostModel m = crossing_model();
    for_each_device([&](Runtime& rt) {
        // A from frame 0, B from frame 0, C from frame 2, A from frame 4 (backwards in time).
        const auto q = queries_at(m, {{0, 0}, {1, 0}, {2, 2}, {0, 4}});
        std::vector<std::vector<float>> frames;
        const auto r = eval::track_model(rt, m, q, {}, &frames);
        CHECK(frames.size() == 5);
        const auto& s = r.tracks;
        REQUIRE(s.size() == 4);
        REQUIRE(s.frames == 5);
        const int who[4] = {0, 1, 2, 0};
        double worst = 0;
        for (int n = 0; n < 4; ++n)
            for (int t = 0; t < 5; ++t) {
                const auto p = pixel_of(m, who[n], t);
                const size_t k = (size_t)n * 5 + t;
                // Where A covers B (n = 1, t = 3) the read-out still follows B's own Gaussian only if B is
                // drawn at the query pixel; B's query is at frame 0 where B is alone.
                worst = std::max({worst, (double)std::abs(s.xy[2 * k] - p[0]), (double)std::abs(s.xy[2 * k + 1] - p[1])});
            }
        MESSAGE("largest track error " << worst << " px");
        CHECK(worst < 0.02);
        CHECK(r.support[0] > 0.9f);
        CHECK(r.depth_span > 0.4f);
        // Occlusion: only B at frame 3 by the default (alpha) rule. The background rule blends the background
        // depth (1.0) into the rendered depth wherever alpha < 1, so B (z 1.5, behind the background depth)
        // reads as hidden even where it is alone: it holds only where A covers B (docs/tracking.md).
        for (int n = 0; n < 4; ++n)
            for (int t = 0; t < 5; ++t) {
                INFO("query " << n << " frame " << t);
                CHECK(r.tracks.occluded[(size_t)n * 5 + t] == (n == 1 && t == 3 ? 1 : 0));
            }
        // The share of the weight drawn at the tracked position that is the query's own Gaussians: B's own
        // Gaussian holds about 2% where A covers it (frame 3), all of it elsewhere.
        CHECK(r.share[1 * 5 + 3] < 0.1f);
        for (int t : {0, 1, 2, 4}) CHECK(r.share[1 * 5 + t] > 0.9f);
        for (int t = 0; t < 5; ++t) CHECK(r.share[0 * 5 + t] > 0.9f);
        auto rs = r;
        eval::apply_occlusion(rs, eval::OcclusionRule::Alpha, 1e30f, 0.1f);  // the share test alone
        for (int n = 0; n < 4; ++n)
            for (int t = 0; t < 5; ++t) CHECK(rs.tracks.occluded[(size_t)n * 5 + t] == (n == 1 && t == 3 ? 1 : 0));
        auto rb = r;
        eval::apply_occlusion(rb, eval::OcclusionRule::Background, 0.05f);
        CHECK(rb.tracks.occluded[1 * 5 + 3] == 1);
        CHECK(rb.tracks.occluded[0 * 5 + 3] == 0);
        // Depth of the tracked point itself: B stays at 1.5, A at 0.8.
        CHECK(std::abs(r.z[1 * 5 + 3] - 1.5f) < 1e-3);
        CHECK(std::abs(r.z[0 * 5 + 2] - 0.8f) < 1e-3);
        // Points that leave the image are occluded: move A fast enough to leave at frame 4.
        HostModel fast = m;
        fast.pos_coefs[0] = 1.8f;
        const auto rf = eval::track_model(rt, fast, queries_at(fast, {{0, 0}}), {});
        CHECK(rf.tracks.xy[2 * 4] > 63.5f);
        CHECK(rf.tracks.occluded[4] == 1);
        CHECK(rf.tracks.occluded[0] == 0);
    });
}

TEST_CASE("track: the median rule finds a semi-transparent occluder that the blended depth misses") {
    // crossing_model with A (z 0.8) at opacity 0.55: where it covers B (z 1.5) at frame 3 it holds just over half
    // the weight drawn there and B the rest, so the depth of what is drawn (alpha rule) is their blend (~1.11)
    // while the depth where half the weight is reached (median rule) is A's. At a margin of 0.6 x span
    // (~0.42) the alpha rule reads B visible there, the median rule hidden; alone, B is visible by both.
    HostModel m = crossing_model();
    m.opacity_logits[0] = logit(0.55f);
    for_each_device([&](Runtime& rt) {
        const auto q = queries_at(m, {{1, 0}, {0, 0}});
        eval::TrackOptions o;
        CHECK(o.rule == eval::OcclusionRule::Median);  // the default
        o.rule = eval::OcclusionRule::Alpha;
        o.margin = 0.6f;
        auto r = eval::track_model(rt, m, q, o);
        const size_t b3 = 3, a3 = 5 + 3;  // query 0 is B, query 1 is A
        CHECK(std::abs(r.d_median[b3] - 0.8f) < 1e-3);
        CHECK(std::abs(r.d_alpha[b3] - 1.11f) < 0.03);
        CHECK(std::abs(r.d_median[2] - 1.5f) < 1e-3);  // B alone at frame 2
        CHECK(std::abs(r.d_median[a3] - 0.8f) < 1e-3);
        CHECK(r.tracks.occluded[b3] == 0);  // alpha: missed
        eval::apply_occlusion(r, eval::OcclusionRule::Median, o.margin);
        for (int t = 0; t < 5; ++t) {
            INFO("frame " << t);
            CHECK(r.tracks.occluded[(size_t)t] == (t == 3 ? 1 : 0));
            CHECK(r.tracks.occluded[5 + (size_t)t] == 0);
        }
        o.rule = eval::OcclusionRule::Median;
        const auto rm = eval::track_model(rt, m, q, o);
        CHECK(rm.tracks.occluded == r.tracks.occluded);
        CHECK(std::string(eval::occlusion_rule_name(eval::OcclusionRule::Median)) == "median");
    });
}

TEST_CASE("track: the displacement read-out follows a point off a Gaussian's centre, the centre read-out does not") {
    const HostModel m = crossing_model();
    for_each_device([&](Runtime& rt) {
        // 1.5 px right of A's centre at frame 0: the point moves with A, so it stays 1.5 px right of A's centre.
        auto q = queries_at(m, {{0, 0}});
        q.queries[1] += 1.5f;
        const auto d = eval::track_model(rt, m, q, {});
        eval::TrackOptions centre;
        centre.displacement = false;
        const auto c = eval::track_model(rt, m, q, centre);
        for (int t = 1; t < 5; ++t) {
            const auto p = pixel_of(m, 0, t);
            CHECK(std::abs(d.tracks.xy[2 * t] - (p[0] + 1.5f)) < 0.02f);
            CHECK(std::abs(c.tracks.xy[2 * t] - p[0]) < 0.02f);  // the blended centre: 1.5 px off the point
            CHECK(std::abs(d.tracks.xy[2 * t + 1] - p[1]) < 0.02f);
        }
        CHECK(d.tracks.xy[0] == q.queries[1]);  // the query frame holds the query
    });
}

TEST_CASE("track: the weights pass gives the forward's weights (sum w colour + T bg = the rendered colour)") {
    for_each_device([&](Runtime& rt) {
        for (auto variant : {RasterVariant::Tile, RasterVariant::Pixel}) {
            if (!raster_variant_supported(rt.device(), variant, 0)) continue;
            const int W = 45, H = 37, n = 300;
            SplatConfig sc;
            sc.width = W, sc.height = H, sc.P = 1, sc.L = 0, sc.C = 0, sc.raster = variant;
            HostModel m;
            m.config.width = W, m.config.height = H, m.config.frames = 2, m.config.P = 1, m.config.L = 0;
            m.resize(n);
            std::mt19937 rng(9);
            std::uniform_real_distribution<float> u(0, 1);
            for (int i = 0; i < n; ++i) {
                m.means[3 * i] = 2 * u(rng) - 1, m.means[3 * i + 1] = 2 * u(rng) - 1, m.means[3 * i + 2] = 0.5f + u(rng);
                m.quats[4 * i] = 1, m.quats[4 * i + 1] = 0.3f * u(rng);
                for (int c = 0; c < 3; ++c) m.log_scales[3 * i + c] = std::log(0.03f + 0.08f * u(rng)), m.colors[3 * i + c] = u(rng);
                m.opacity_logits[i] = 4 * u(rng) - 1;
            }
            auto g = upload_model(rt, m, n);
            SplatEngine e(rt, sc);
            SplatCamera cam;
            cam.bg = {0.2f, 0.4f, 0.6f};
            e.forward(g, cam, 0.f);
            std::vector<float> pts;
            for (int y = 0; y < H; y += 3)
                for (int x = 0; x < W; x += 2) pts.insert(pts.end(), {(float)x + 0.3f, (float)y - 0.2f});
            const size_t Q = pts.size() / 2;
            const int K = 128;
            auto dp = rt.upload(pts, "pts");
            auto ids = rt.alloc<uint32_t>(Q * K, "ids");
            auto w = rt.alloc<float>(Q * K, "w");
            auto cnt = rt.alloc<uint32_t>(Q, "cnt");
            e.point_weights(dp, Q, K, ids, w, cnt);
            const auto hid = rt.read(ids), hc = rt.read(cnt);
            const auto hw = rt.read(w), col = rt.read(e.color()), al = rt.read(e.alpha());
            double worst = 0;
            uint32_t most = 0;
            for (size_t q = 0; q < Q; ++q) {
                const int px = (int)std::lround(pts[2 * q]), py = std::clamp((int)std::lround(pts[2 * q + 1]), 0, H - 1);
                const size_t pix = (size_t)py * W + px;
                double acc[3] = {0, 0, 0}, ws = 0;
                most = std::max(most, hc[q]);
                for (uint32_t k = 0; k < hc[q]; ++k) {
                    const uint32_t i = hid[q * K + k];
                    for (int c = 0; c < 3; ++c) acc[c] += hw[q * K + k] * m.colors[3 * i + c];
                    ws += hw[q * K + k];
                }
                for (int c = 0; c < 3; ++c)
                    worst = std::max(worst, std::abs(acc[c] + (1 - ws) * cam.bg[c] - col[(size_t)c * W * H + pix]));
                worst = std::max(worst, std::abs(ws - al[pix]));
                if (hc[q] < (uint32_t)K) CHECK(hid[q * K + hc[q]] == 0xffffffffu);
            }
            MESSAGE(std::string(variant == RasterVariant::Tile ? "tile" : "pixel") << " rasterizer: max |sum w c + T bg - colour| " << worst
                                                                   << ", up to " << most << " Gaussians per pixel");
            CHECK(most > 3);
            CHECK(most < (uint32_t)K);
            CHECK(worst < 1e-4);
        }
    });
}

TEST_CASE("track: at an edge the depth gate follows the surface the pixel shows, bad queries are refused") {
    const HostModel m = crossing_model();
    for_each_device([&](Runtime& rt) {
        // 2.5 px left of B's centre at frame 2, where A (in front) has come within 4 px: both are drawn there, A
        // with the larger share of the weight once A's Gaussian covers the pixel.
        HostModel edge = m;
        edge.means[3 * 0] = 0.25f - 0.75f - 4.0f / 32;  // A reaches 4 px left of B at frame 3 (tau 0.75)
        auto q = queries_at(edge, {{1, 3}});
        q.queries[1] -= 2.0f;
        eval::TrackOptions all, all_trimmed;
        all.gate = -1.f;  // every Gaussian drawn there, averaged: the paper's plain blend
        all.blend = eval::Blend::Mean;
        all_trimmed.gate = -1.f;
        const auto gated = eval::track_model(rt, edge, q, {}), mixed = eval::track_model(rt, edge, q, all);
        const auto trimmed = eval::track_model(rt, edge, q, all_trimmed);
        // A moves 8 px a frame; B is still. The gated read-out follows one surface (the front one, A, which holds
        // most of the weight), so from frame 3 to 4 it moves by A's 8 px; the mixture moves by less. Without the
        // gate the trimmed blend follows A as well: B's motion lies far from the weighted median, A's.
        const float gated_step = gated.tracks.xy[2 * 4] - gated.tracks.xy[2 * 3];
        const float mixed_step = mixed.tracks.xy[2 * 4] - mixed.tracks.xy[2 * 3];
        const float trimmed_step = trimmed.tracks.xy[2 * 4] - trimmed.tracks.xy[2 * 3];
        MESSAGE("edge query: gated step " << gated_step << " px, mixed " << mixed_step << " px, ungated trimmed "
                                          << trimmed_step << " px");
        CHECK(std::abs(gated_step - 8.f) < 0.05f);
        CHECK(mixed_step < 7.5f);
        CHECK(mixed_step > 0.5f);
        CHECK(std::abs(trimmed_step - 8.f) < 0.05f);
        auto bad = q;
        bad.queries[0] = 5;  // frame outside the clip
        CHECK_THROWS_AS(eval::track_model(rt, m, bad, {}), InputError);
        bad = q;
        bad.queries[1] = 64.f;  // x outside the image
        CHECK_THROWS_AS(eval::track_model(rt, m, bad, {}), InputError);
    });
}

TEST_CASE("track: vgr track writes CSV, npz and a video, bad input gets one line and leaves nothing") {
    auto d = scratch_dir("track-cli");
    const HostModel m = crossing_model();
    save_model((d / "fit" / "model").string(), m);
    {
        std::ofstream q(d / "q.csv");
        const auto a = pixel_of(m, 0, 0), b = pixel_of(m, 1, 0);
        q << "t,x,y\n0," << a[0] << "," << a[1] << "\n0," << b[0] << "," << b[1] << "\n";
    }
    int code = 0;
    std::string out = test::run_cli("track " + (d / "fit").string() + " --queries " + (d / "q.csv").string() + " -o " +
                              (d / "t.csv").string() + " --viz " + (d / "t.avi").string() + " -q",
                          &code);
    INFO(out);
    REQUIRE(code == 0);
    std::ifstream in(d / "t.csv");
    std::string line;
    std::getline(in, line);
    CHECK(line == "query,t,x,y,occluded");
    int rows = 0, occluded = 0;
    while (std::getline(in, line)) {
        ++rows;
        occluded += line.back() == '1';
    }
    CHECK(rows == 2 * 5);
    CHECK(occluded == 1);  // B behind A at frame 3
    CHECK(fs::file_size(d / "t.avi") > 1000);

    // --details: the evidence of each flag. B at frame 3 lies behind what is drawn there by more than the
    // margin (0.2 of the depth span) and holds little of the weight; every other row is in front of that.
    out = test::run_cli("track " + (d / "fit").string() + " --queries " + (d / "q.csv").string() + " -o " +
                            (d / "t2.csv").string() + " --details " + (d / "why.csv").string() + " -q",
                        &code);
    REQUIRE(code == 0);
    {
        std::ifstream w(d / "why.csv");
        std::getline(w, line);
        CHECK(line == "query,t,z,depth,behind,share,surface_share");
        int n_rows = 0;
        while (std::getline(w, line)) {
            int q = -1, t = -1;
            float z, depth, behind, share, surface_share;
            REQUIRE(std::sscanf(line.c_str(), "%d,%d,%f,%f,%f,%f,%f", &q, &t, &z, &depth, &behind, &share, &surface_share) == 7);
            INFO(line);
            ++n_rows;
            if (q == 1 && t == 3) {
                CHECK(behind > 0.2f);
                CHECK(share < 0.1f);
                CHECK(std::abs(z - 1.5f) < 1e-3);
            } else {
                CHECK(behind <= 0.2f);
            }
        }
        CHECK(n_rows == 2 * 5);
    }

    // A grid at another size, to npz.
    out = test::run_cli("track " + (d / "fit" / "model").string() + " --grid 16 --grid-frame 1 --size 128x96 -o " + (d / "g.npz").string() + " -q",
              &code);
    REQUIRE(code == 0);
    const auto g = eval::read_tracks_npz((d / "g.npz").string());
    CHECK(g.size() == 8 * 6);
    CHECK(g.frames == 5);
    CHECK(g.width == 128);
    CHECK(g.queries[0] == 1.f);

    // Bad input: one line naming the problem, exit 1, no output file.
    auto refused = [&](const std::string& args, const std::string& needle) { test::check_refused(args, needle, d / "bad.csv"); };
    {
        std::ofstream q(d / "far.csv");
        q << "t,x,y\n0,1,1\n0,500,3\n";
    }
    {
        std::ofstream q(d / "late.csv");
        q << "t,x,y\n9,1,1\n";
    }
    {
        std::ofstream q(d / "junk.csv");
        q << "t,x,y\n0,1\n";
    }
    const std::string fit = (d / "fit").string(), o = " -o " + (d / "bad.csv").string();
    refused("track " + fit + " --queries " + (d / "far.csv").string() + o, "1");
    refused("track " + fit + " --queries " + (d / "late.csv").string() + o, "0");
    refused("track " + fit + " --queries " + (d / "junk.csv").string() + o, "junk.csv");
    refused("track " + fit + " --queries " + (d / "missing.csv").string() + o, "missing.csv");
    refused("track " + (d / "nothing").string() + " --grid 8" + o, "nothing");
    refused("track " + fit + " --grid 8 --grid-frame 7" + o, "--grid-frame");
    refused("track " + fit + " --grid 8 -o " + (d / "bad.txt").string(), "bad.txt");
    refused("track " + fit + " --grid 8" + o + " --details " + (d / "why.txt").string(), "why.txt");
    CHECK(!fs::exists(d / "why.txt"));
}

TEST_CASE("track: with label channels a query follows the object the model labels there, not the depth median") {
    // 64x48, 5 frames, one label channel. At frame 0 two Gaussians share a pixel: A in front (z 0.8,
    // opacity 0.4, label 1.0) moving 8 px a frame, B behind (z 1.5, opacity 0.98, label 0.3) still. B holds
    // the larger weight (0.59 against 0.4), so the depth median picks B; the blended label (0.58 of 0.99)
    // says the pixel shows the object, whose one Gaussian is A.
    HostModel m;
    m.config.width = 64, m.config.height = 48, m.config.frames = 5, m.config.P = 1, m.config.L = 0, m.config.labels = 1;
    m.resize(2);
    const float z[2] = {0.8f, 1.5f}, vel[2] = {1.0f, 0.f}, opacity[2] = {0.4f, 0.98f}, label[2] = {1.0f, 0.3f};
    for (int i = 0; i < 2; ++i) {
        m.means[3 * i] = -0.5f, m.means[3 * i + 1] = 0.f, m.means[3 * i + 2] = z[i];
        m.pos_coefs[3 * i] = vel[i];
        for (int c = 0; c < 3; ++c) m.colors[3 * i + c] = 0.5f;
        m.quats[4 * i] = 1;
        m.log_scales[3 * i] = std::log(2.0f / 32), m.log_scales[3 * i + 1] = std::log(2.0f / 24);
        m.log_scales[3 * i + 2] = std::log(0.05f);
        m.opacity_logits[i] = logit(opacity[i]);
        m.attributes[i] = label[i];
    }
    const auto q = queries_at(m, {{0, 0}});
    for_each_device([&](Runtime& rt) {
        eval::TrackOptions by_depth;
        by_depth.label_surface = false;
        const auto labelled = eval::track_model(rt, m, q, {}), depth = eval::track_model(rt, m, q, by_depth);
        const float step = labelled.tracks.xy[2 * 4] - labelled.tracks.xy[0], still = depth.tracks.xy[2 * 4] - depth.tracks.xy[0];
        MESSAGE("label surface: moved " << step << " px over 4 frames; depth median alone: " << still << " px");
        CHECK(std::abs(step - 32.f) < 0.05f);
        CHECK(std::abs(still) < 0.05f);
        HostModel unlabelled = m;  // a label below 0.5 on both: the background's, where depth decides as before
        unlabelled.attributes[0] = 0.2f;
        const auto bg = eval::track_model(rt, unlabelled, q, {});
        CHECK(std::abs(bg.tracks.xy[2 * 4] - bg.tracks.xy[0]) < 0.05f);
    });
}

TEST_CASE("track: the surface-share test hides an object's point where the labels show something else there, at any depth") {
    // 64x48, 5 frames, one label channel. A (the object, label 1.0, z 0.8) moves 8 px a frame from x 15.5. Two
    // still, nearly opaque Gaussians lie on its path just in front of it, closer than the depth margin: C, of
    // the same object (label 1.0, z 0.78), where A is at frame 1, and B, labelled background (0.0, z 0.75),
    // where A is at frame 3. D (background, z 2.0) in a corner widens the depth span, so the depth rule
    // hides neither. The share test (A's own Gaussians) hides A's point at both frames; the surface-share test
    // only at frame 3, where what is drawn is not the object.
    HostModel m;
    m.config.width = 64, m.config.height = 48, m.config.frames = 5, m.config.P = 1, m.config.L = 0, m.config.labels = 1;
    m.resize(4);
    const float x[4] = {-0.5f, 0.25f, -0.25f, -0.9f}, y[4] = {0.f, 0.f, 0.f, -0.9f}, z[4] = {0.8f, 0.75f, 0.78f, 2.0f};
    const float vel[4] = {1.f, 0.f, 0.f, 0.f}, opacity[4] = {0.9f, 0.98f, 0.98f, 0.98f}, label[4] = {1.f, 0.f, 1.f, 0.f};
    const float px[4] = {1.f, 2.f, 2.f, 1.f};  // sigma in pixels
    for (int i = 0; i < 4; ++i) {
        m.means[3 * i] = x[i], m.means[3 * i + 1] = y[i], m.means[3 * i + 2] = z[i];
        m.pos_coefs[3 * i] = vel[i];
        for (int c = 0; c < 3; ++c) m.colors[3 * i + c] = 0.5f;
        m.quats[4 * i] = 1;
        m.log_scales[3 * i] = std::log(2.f * px[i] / 64), m.log_scales[3 * i + 1] = std::log(2.f * px[i] / 48);
        m.log_scales[3 * i + 2] = std::log(0.05f);
        m.opacity_logits[i] = logit(opacity[i]);
        m.attributes[i] = label[i];
    }
    const auto q = queries_at(m, {{0, 0}});
    for_each_device([&](Runtime& rt) {
        const auto r = eval::track_model(rt, m, q, {});
        for (int t = 0; t < 5; ++t) {
            INFO("frame " << t);
            CHECK(std::abs(r.tracks.xy[2 * t] - (15.5f + 8.f * t)) < 0.05f);
            CHECK(r.tracks.occluded[t] == 0);  // in front of C and B by less than the margin
        }
        MESSAGE("share at frames 1 and 3: " << r.share[1] << ", " << r.share[3] << "; surface share " << r.surface_share[1]
                                            << ", " << r.surface_share[3]);
        CHECK(r.share[1] < 0.2f);
        CHECK(r.share[3] < 0.2f);
        CHECK(r.surface_share[1] > 0.9f);
        CHECK(r.surface_share[3] < 0.2f);
        for (int t : {0, 2, 4}) CHECK(r.surface_share[t] > 0.9f);
        eval::TrackOptions surface;
        surface.min_surface_share = 0.5f;
        const auto rs = eval::track_model(rt, m, q, surface);
        for (int t = 0; t < 5; ++t) CHECK(rs.tracks.occluded[t] == (t == 3 ? 1 : 0));
        auto own = r;
        eval::apply_occlusion(own, eval::OcclusionRule::Alpha, 0.2f, 0.5f);
        for (int t = 0; t < 5; ++t) CHECK(own.tracks.occluded[t] == (t == 1 || t == 3 ? 1 : 0));
        // Without the label surface a query names no surface: the test has nothing to compare and stays off.
        eval::TrackOptions plain = surface;
        plain.label_surface = false;
        const auto rp = eval::track_model(rt, m, q, plain);
        for (int t = 0; t < 5; ++t) CHECK(rp.surface_share[t] == 1.f);
    });
}
