// Owns: the known-motion evaluation of flow_eval.hpp.
#include "prep/flow_eval.hpp"

#include <chrono>
#include <cmath>
#include <opencv2/imgproc.hpp>
#include <random>

#include "host/errors.hpp"

namespace vgr::prep {

std::vector<std::pair<std::string, cv::Mat>> synthetic_motions(int W, int H, unsigned seed) {
    std::vector<std::pair<std::string, cv::Mat>> out;
    auto field = [&](auto fn) {
        cv::Mat G(H, W, CV_32FC2);
        for (int y = 0; y < H; ++y)
            for (int x = 0; x < W; ++x) G.at<cv::Vec2f>(y, x) = fn((double)x, (double)y);
        return G;
    };
    out.emplace_back("translation (3.3, -1.7)", field([](double, double) { return cv::Vec2f(3.3f, -1.7f); }));
    const double cx = W / 2.0, cy = H / 2.0, a = 2.0 * CV_PI / 180.0, s = 1.03;
    out.emplace_back("rotation 2 deg + zoom 1.03", field([&](double x, double y) {
                         const double dx = x - cx, dy = y - cy;
                         const double nx = s * (std::cos(a) * dx - std::sin(a) * dy) + cx;
                         const double ny = s * (std::sin(a) * dx + std::cos(a) * dy) + cy;
                         return cv::Vec2f((float)(nx - x), (float)(ny - y));
                     }));
    std::mt19937 rng(seed);
    auto u = [&](double lo, double hi) { return lo + (hi - lo) * (rng() / 4294967296.0); };
    struct Bump {
        double x, y, r, dx, dy;
    };
    std::vector<Bump> bumps;
    for (int i = 0; i < 6; ++i) bumps.push_back({u(0, W), u(0, H), u(0.08, 0.25) * std::min(W, H), u(-6, 6), u(-6, 6)});
    out.emplace_back("smooth non-rigid (6 bumps, <= 6 px)", field([&](double x, double y) {
                         double gx = 0, gy = 0;
                         for (const auto& b : bumps) {
                             const double w = std::exp(-((x - b.x) * (x - b.x) + (y - b.y) * (y - b.y)) / (2 * b.r * b.r));
                             gx += w * b.dx;
                             gy += w * b.dy;
                         }
                         return cv::Vec2f((float)gx, (float)gy);
                     }));
    out.emplace_back("large translation (12, 7)", field([](double, double) { return cv::Vec2f(12.f, 7.f); }));
    return out;
}

cv::Mat warp_backward(const cv::Mat& rgb8, const cv::Mat& G) {
    cv::Mat mapx(G.size(), CV_32F), mapy(G.size(), CV_32F), out;
    for (int y = 0; y < G.rows; ++y)
        for (int x = 0; x < G.cols; ++x) {
            const auto g = G.at<cv::Vec2f>(y, x);
            mapx.at<float>(y, x) = x + g[0];
            mapy.at<float>(y, x) = y + g[1];
        }
    cv::remap(rgb8, out, mapx, mapy, cv::INTER_LINEAR, cv::BORDER_REFLECT);
    return out;
}

std::vector<FlowScore> evaluate_flow(const cv::Mat& rgb8, const std::vector<FlowMethod>& methods, unsigned seed) {
    std::vector<FlowScore> out;
    const auto motions = synthetic_motions(rgb8.cols, rgb8.rows, seed);
    for (const auto& [name, G] : motions) {
        const cv::Mat I1 = warp_backward(rgb8, G);
        for (auto m : methods) {
            compute_flow(I1, rgb8, m);  // warm-up (allocations, OpenCV's lazy init)
            const auto t0 = std::chrono::steady_clock::now();
            const cv::Mat est = compute_flow(I1, rgb8, m);
            const double ms = std::chrono::duration<double, std::milli>(std::chrono::steady_clock::now() - t0).count();
            double sum = 0, bad = 0;
            long n = 0;
            for (int y = 0; y < G.rows; ++y)
                for (int x = 0; x < G.cols; ++x) {
                    const auto g = G.at<cv::Vec2f>(y, x);
                    if (x + g[0] < 0 || y + g[1] < 0 || x + g[0] > G.cols - 1 || y + g[1] > G.rows - 1) continue;
                    const auto e = est.at<cv::Vec2f>(y, x) - g;
                    const double err = std::sqrt(e.dot(e));
                    sum += err;
                    bad += err > 3.0;
                    ++n;
                }
            out.push_back({flow_method_name(m), name, n ? sum / n : 0, n ? bad / n : 0, ms});
        }
    }
    return out;
}

TrackScore evaluate_tracks(const cv::Mat& rgb8, FlowMethod method, int frames, int grid, unsigned seed) {
    // A clip whose frame t is I0 warped by t * G (smooth non-rigid plus a drift): a point x0 of frame 0 is
    // at the x with x + t G(x) = x0 in frame t.
    if (frames < 2 || frames > 10000) throw InputError("--track-frames must be in 2..10000, it is " + std::to_string(frames));
    if (grid < 1) throw InputError("--grid must be >= 1, it is " + std::to_string(grid));
    const int W = rgb8.cols, H = rgb8.rows;
    auto motions = synthetic_motions(W, H, seed);
    cv::Mat G = motions[2].second * (1.0 / 3.0);
    G += cv::Scalar(0.6, 0.25);
    std::vector<cv::Mat> seq;
    for (int t = 0; t < frames; ++t) seq.push_back(warp_backward(rgb8, G * (double)t));
    std::vector<cv::Mat> fwd(frames - 1), bwd(frames - 1);
    std::vector<Consistency> cf(frames - 1), cb(frames - 1);
    for (int t = 0; t + 1 < frames; ++t) {
        fwd[t] = compute_flow(seq[t], seq[t + 1], method);
        bwd[t] = compute_flow(seq[t + 1], seq[t], method);
        cf[t] = forward_backward(fwd[t], bwd[t]);
        cb[t] = forward_backward(bwd[t], fwd[t]);
    }
    const auto tr = chain_tracks(0, grid, fwd, bwd, cf, cb);
    auto truth = [&](float x0, float y0, int t, float& x, float& y) {
        x = x0;
        y = y0;
        for (int it = 0; it < 50; ++it) {
            const auto g = sample2(G, x, y);
            x = x0 - t * g[0];
            y = y0 - t * g[1];
        }
    };
    TrackScore s;
    s.method = flow_method_name(method);
    s.frames = frames;
    for (int which = 0; which < 2; ++which) {
        const int t = which == 0 ? frames - 1 : frames / 2;
        double sum = 0;
        int n = 0, vis = 0;
        for (int i = 0; i < tr.points; ++i) {
            const float* q = &tr.data[(size_t)i * 4];
            const float* d = &tr.data[((size_t)t * tr.points + i) * 4];
            float x, y;
            truth(q[0], q[1], t, x, y);
            if (x < 0 || y < 0 || x > W - 1 || y > H - 1) continue;  // truly left the image
            ++n;
            if (d[2] > 0) {
                ++vis;
                sum += std::hypot(d[0] - x, d[1] - y);
            }
        }
        if (which == 0) {
            s.epe_last = vis ? sum / vis : 0;
            s.visible_last = n ? (double)vis / n : 0;
        } else {
            s.epe_mid = vis ? sum / vis : 0;
        }
    }
    return s;
}

}  // namespace vgr::prep
