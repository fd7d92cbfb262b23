// Owns: the drawing and encoding of track_viz.hpp.
#include "eval/track_viz.hpp"

#include <algorithm>
#include <cmath>
#include <opencv2/imgproc.hpp>

#include "host/errors.hpp"
#include "io/video_writer.hpp"

namespace vgr::eval {


void write_track_video(const std::string& path, const std::vector<std::vector<float>>& frames, int W, int H,
                       const TrackSet& s, double fps, int trail) {
    const int T = (int)frames.size();
    if (T == 0 || s.frames != T) throw InputError("--viz: the tracks do not match the clip's frames");
    const int scale = std::max(1, (int)std::lround(480.0 / std::max(H, 1)));
    const int VW = W * scale, VH = H * scale;
    io::VideoWriter vw(path, VW, VH, fps, "--viz " + path);
    const size_t N = s.size();
    // Colour per track from its query position (hue along x, value along y), as tracking papers draw them.
    std::vector<cv::Scalar> col(N);
    for (size_t n = 0; n < N; ++n) {
        const float hx = s.width > 0 ? s.queries[3 * n + 1] / s.width : 0.f;
        const float vy = s.height > 0 ? s.queries[3 * n + 2] / s.height : 0.f;
        cv::Mat hsv(1, 1, CV_8UC3, cv::Scalar(std::clamp(hx, 0.f, 1.f) * 179, 220, 155 + 100 * std::clamp(1 - vy, 0.f, 1.f))), bgr;
        cv::cvtColor(hsv, bgr, cv::COLOR_HSV2BGR);
        const auto p = bgr.at<cv::Vec3b>(0, 0);
        col[n] = cv::Scalar(p[0], p[1], p[2]);
    }
    const size_t hw = (size_t)W * H;
    const int radius = std::max(2, scale + 1);
    for (int t = 0; t < T; ++t) {
        cv::Mat img(H, W, CV_8UC3);
        for (int y = 0; y < H; ++y)
            for (int x = 0; x < W; ++x) {
                const size_t p = (size_t)y * W + x;
                auto b = [&](int c) { return (uint8_t)std::lround(std::clamp(frames[t][c * hw + p], 0.f, 1.f) * 255.f); };
                img.at<cv::Vec3b>(y, x) = cv::Vec3b(b(2), b(1), b(0));
            }
        cv::Mat big;
        cv::resize(img, big, cv::Size(VW, VH), 0, 0, cv::INTER_LINEAR);
        auto pt = [&](size_t n, int u) {
            const size_t k = n * T + u;
            return cv::Point2f((s.xy[2 * k] + 0.5f) * scale - 0.5f, (s.xy[2 * k + 1] + 0.5f) * scale - 0.5f);
        };
        for (size_t n = 0; n < N; ++n) {
            for (int u = std::max(1, t - trail + 1); u <= t; ++u) {
                if (s.occluded[n * T + u] || s.occluded[n * T + u - 1]) continue;
                const double fade = 1.0 - (double)(t - u) / trail;
                cv::line(big, pt(n, u - 1), pt(n, u), col[n] * fade, std::max(1, scale / 2), cv::LINE_AA);
            }
            const bool occ = s.occluded[n * T + t];
            cv::circle(big, pt(n, t), radius, col[n], occ ? 1 : cv::FILLED, cv::LINE_AA);
        }
        cv::Mat rgb;
        cv::cvtColor(big, rgb, cv::COLOR_BGR2RGB);
        vw.write_rgb(rgb.ptr<uint8_t>());
    }
    vw.commit();
}

}  // namespace vgr::eval
