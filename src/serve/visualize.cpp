// Owns: the implementation of visualize.hpp.
#include "serve/visualize.hpp"

#include <algorithm>
#include <cmath>
#include <Eigen/Dense>
#include <opencv2/imgproc.hpp>

#include "host/errors.hpp"

namespace vgr::serve {

namespace {

constexpr double kPi = 3.14159265358979323846;

uint8_t to8(double v) { return (uint8_t)std::lround(std::clamp(v, 0.0, 1.0) * 255.0); }

Rgb8 blank(const RenderMaps& m) {
    Rgb8 r;
    r.width = m.width;
    r.height = m.height;
    r.data.assign((size_t)m.width * m.height * 3, 0);
    return r;
}

// The turbo colour map as 256 RGB entries (OpenCV's table).
const std::vector<std::array<uint8_t, 3>>& turbo() {
    static const std::vector<std::array<uint8_t, 3>> lut = [] {
        cv::Mat ramp(1, 256, CV_8UC1), bgr;
        for (int i = 0; i < 256; ++i) ramp.at<uint8_t>(0, i) = (uint8_t)i;
        cv::applyColorMap(ramp, bgr, cv::COLORMAP_TURBO);
        std::vector<std::array<uint8_t, 3>> t(256);
        for (int i = 0; i < 256; ++i) {
            const auto p = bgr.at<cv::Vec3b>(0, i);
            t[i] = {p[2], p[1], p[0]};
        }
        return t;
    }();
    return lut;
}

// The wheel's hues in order (red, yellow, green, cyan, blue, magenta) with the number of steps between
// each and the next, as in the Middlebury flow benchmark's colour coding.
struct Wheel {
    std::vector<std::array<double, 3>> colors;
    Wheel() {
        const int steps[6] = {15, 6, 4, 11, 13, 6};
        const double from[6][3] = {{1, 0, 0}, {1, 1, 0}, {0, 1, 0}, {0, 1, 1}, {0, 0, 1}, {1, 0, 1}};
        for (int s = 0; s < 6; ++s)
            for (int i = 0; i < steps[s]; ++i) {
                const double a = (double)i / steps[s];
                std::array<double, 3> c{};
                for (int k = 0; k < 3; ++k) c[k] = from[s][k] + a * (from[(s + 1) % 6][k] - from[s][k]);
                colors.push_back(c);
            }
    }
};

}  // namespace

Rgb8 color_frame(const RenderMaps& m) {
    Rgb8 r = blank(m);
    const size_t hw = (size_t)m.width * m.height;
    for (size_t p = 0; p < hw; ++p)
        for (int k = 0; k < 3; ++k) r.data[3 * p + k] = to8(m.color[k * hw + p]);
    return r;
}

Rgb8 depth_frame(const RenderMaps& m, double near, double far) {
    Rgb8 r = blank(m);
    const auto& lut = turbo();
    const size_t hw = (size_t)m.width * m.height;
    for (size_t p = 0; p < hw; ++p) {
        const double a = std::clamp((far - m.depth[p]) / (far - near), 0.0, 1.0);  // 1 near, 0 far
        const auto& c = lut[(size_t)std::lround(a * 255)];
        std::copy(c.begin(), c.end(), r.data.begin() + 3 * p);
    }
    return r;
}

Rgb8 alpha_frame(const RenderMaps& m) {
    Rgb8 r = blank(m);
    const size_t hw = (size_t)m.width * m.height;
    for (size_t p = 0; p < hw; ++p) r.data[3 * p] = r.data[3 * p + 1] = r.data[3 * p + 2] = to8(m.alpha[p]);
    return r;
}

std::array<uint8_t, 3> label_color(int k) {
    // Hues spread by the golden angle, saturation 0.85, full value (OpenCV's 8-bit HSV: hue in 0..179).
    const double h = std::fmod(0.08 + 0.618033988749895 * (k - 1), 1.0);
    cv::Mat hsv(1, 1, CV_8UC3, cv::Scalar(std::lround(h * 179), std::lround(0.85 * 255), 255)), rgb;
    cv::cvtColor(hsv, rgb, cv::COLOR_HSV2RGB);
    const auto p = rgb.at<cv::Vec3b>(0, 0);
    return {p[0], p[1], p[2]};
}

Rgb8 label_frame(const RenderMaps& m, int labels) {
    Rgb8 r = color_frame(m);
    const size_t hw = (size_t)m.width * m.height;
    std::vector<std::array<uint8_t, 3>> palette(labels + 1);
    for (int k = 1; k <= labels; ++k) palette[k] = label_color(k);
    for (size_t p = 0; p < hw; ++p) {
        int best = 0;
        float v = 0.5f;
        for (int k = 0; k < labels; ++k)
            if (m.extras[k * hw + p] > v) v = m.extras[k * hw + p], best = k + 1;
        for (int c = 0; c < 3; ++c) {
            const double base = r.data[3 * p + c] / 255.0;
            r.data[3 * p + c] = best ? to8(0.45 * base + 0.55 * palette[best][c] / 255.0) : to8(0.6 * base);
        }
    }
    return r;
}

std::vector<uint8_t> label_mask(const RenderMaps& m, int k) {
    const size_t hw = (size_t)m.width * m.height;
    std::vector<uint8_t> out(hw);
    for (size_t p = 0; p < hw; ++p) out[p] = m.extras[(size_t)(k - 1) * hw + p] > 0.5f ? 255 : 0;
    return out;
}

FeatureBasis feature_basis(const HostModel& m) {
    const ModelConfig& c = m.config;
    if (c.features <= 0) throw InputError("the model has no feature channels (fit it with a scene that has features)");
    FeatureBasis b;
    b.first = c.labels;
    b.channels = c.features;
    const int F = c.features, A = c.attributes();
    const size_t step = std::max<size_t>(1, m.count / 20000);
    std::vector<size_t> rows;
    for (size_t i = 0; i < m.count; i += step) rows.push_back(i);
    Eigen::MatrixXd X((Eigen::Index)rows.size(), F);
    for (size_t r = 0; r < rows.size(); ++r)
        for (int f = 0; f < F; ++f) X((Eigen::Index)r, f) = m.attributes[rows[r] * A + b.first + f];
    const Eigen::RowVectorXd mean = X.colwise().mean();
    X.rowwise() -= mean;
    const Eigen::MatrixXd cov = X.transpose() * X / std::max<double>(1, (double)rows.size() - 1);
    Eigen::SelfAdjointEigenSolver<Eigen::MatrixXd> es(cov);
    b.mean.assign(F, 0.f);
    b.axes.assign(3 * (size_t)F, 0.f);
    for (int f = 0; f < F; ++f) b.mean[f] = (float)mean(f);
    for (int k = 0; k < std::min(3, F); ++k) {
        const Eigen::Index col = F - 1 - k;  // eigenvalues ascend
        Eigen::VectorXd v = es.eigenvectors().col(col);
        // A fixed sign: the largest component positive, so colours do not flip between runs.
        Eigen::Index imax = 0;
        v.cwiseAbs().maxCoeff(&imax);
        if (v(imax) < 0) v = -v;
        for (int f = 0; f < F; ++f) b.axes[(size_t)k * F + f] = (float)v(f);
        b.spread[k] = (float)std::sqrt(std::max(es.eigenvalues()(col), 1e-12));
    }
    return b;
}

Rgb8 feature_frame(const RenderMaps& m, const FeatureBasis& b) {
    Rgb8 r = blank(m);
    const size_t hw = (size_t)m.width * m.height;
    for (size_t p = 0; p < hw; ++p) {
        const float a = m.alpha[p];
        if (a < 0.05f) continue;
        for (int k = 0; k < 3; ++k) {
            double y = 0;
            for (int f = 0; f < b.channels; ++f)
                y += b.axes[(size_t)k * b.channels + f] * (m.extras[(size_t)(b.first + f) * hw + p] / a - b.mean[f]);
            r.data[3 * p + k] = to8(0.5 + y / (4.0 * b.spread[k]));
        }
    }
    return r;
}

std::array<uint8_t, 3> flow_color(double du, double dv, double max_flow) {
    static const Wheel wheel;
    const int n = (int)wheel.colors.size();
    const double rad = std::min(1.0, std::hypot(du, dv) / std::max(max_flow, 1e-9));
    const double a = std::atan2(-dv, -du) / kPi;  // in [-1, 1]
    const double fk = (a + 1) / 2 * (n - 1);
    const int k0 = (int)std::floor(fk), k1 = (k0 + 1) % n;
    const double f = fk - k0;
    std::array<uint8_t, 3> out{};
    for (int c = 0; c < 3; ++c) {
        const double col = (1 - f) * wheel.colors[k0 % n][c] + f * wheel.colors[k1][c];
        out[c] = to8(1 - rad * (1 - col));  // white at rest, the hue at full speed
    }
    return out;
}

Rgb8 flow_frame(const RenderMaps& m, double max_flow) {
    Rgb8 r = blank(m);
    const size_t hw = (size_t)m.width * m.height;
    for (size_t p = 0; p < hw; ++p) {
        const auto c = flow_color(m.extras[p], m.extras[hw + p], max_flow);
        std::copy(c.begin(), c.end(), r.data.begin() + 3 * p);
    }
    return r;
}

Rgb8 compose_stereo(const Rgb8& left, const Rgb8& right, Stereo mode) {
    if (mode == Stereo::None) return left;
    const int W = left.width, H = left.height;
    Rgb8 r;
    r.height = H;
    if (mode == Stereo::SideBySide) {
        r.width = 2 * W;
        r.data.resize((size_t)2 * W * H * 3);
        for (int y = 0; y < H; ++y) {
            std::copy_n(left.data.begin() + (size_t)y * W * 3, (size_t)W * 3, r.data.begin() + (size_t)y * 2 * W * 3);
            std::copy_n(right.data.begin() + (size_t)y * W * 3, (size_t)W * 3, r.data.begin() + ((size_t)y * 2 * W + W) * 3);
        }
        return r;
    }
    r.width = W;
    r.data = right.data;
    for (size_t p = 0; p < (size_t)W * H; ++p) r.data[3 * p] = left.data[3 * p];
    return r;
}

}  // namespace vgr::serve
