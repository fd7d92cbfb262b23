// Owns: the sweep benchmark (sweep.hpp): the two series, the fits and the plot.
#include "bench/sweep.hpp"

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <opencv2/core.hpp>
#include <opencv2/imgproc.hpp>

#include "bench/bench_util.hpp"
#include "host/errors.hpp"
#include "io/atomic_file.hpp"
#include "io/image_io.hpp"

namespace vgr::bench {

std::pair<double, double> straight_line(const std::vector<double>& x, const std::vector<double>& y) {
    const size_t n = std::min(x.size(), y.size());
    if (n < 2) return {0.0, n ? y[0] : 0.0};
    double mx = 0, my = 0;
    for (size_t i = 0; i < n; ++i) mx += x[i], my += y[i];
    mx /= n, my /= n;
    double sxx = 0, sxy = 0;
    for (size_t i = 0; i < n; ++i) sxx += (x[i] - mx) * (x[i] - mx), sxy += (x[i] - mx) * (y[i] - my);
    const double s = sxx > 0 ? sxy / sxx : 0.0;
    return {s, my - s * mx};
}

std::pair<double, double> power_law(const std::vector<double>& x, const std::vector<double>& y) {
    std::vector<double> lx, ly;
    for (size_t i = 0; i < std::min(x.size(), y.size()); ++i)
        if (x[i] > 0 && y[i] > 0) lx.push_back(std::log(x[i])), ly.push_back(std::log(y[i]));
    const auto [b, la] = straight_line(lx, ly);
    return {b, std::exp(la)};
}

nlohmann::json bench_sweep(const std::string& device, const SweepOptions& o) {
    if (o.gaussians.size() < 2 || o.sizes.size() < 2)
        throw InputError("bench sweep: each series needs at least two points");
    nlohmann::json j;
    j["benchmark"] = "sweep";
    auto run = [&](size_t n, int w, int h) {
        StepWorkload wl = o.base;
        wl.gaussians = n;
        wl.width = w;
        wl.height = h;
        if (!o.quiet) std::fprintf(stderr, "  sweep: %zu Gaussians at %dx%d ...\n", n, w, h);
        auto r = bench_step(device, wl, false);
        if (!j.contains("device")) j["device"] = r["device"];
        return nlohmann::json{{"gaussians", n},
                              {"width", w},
                              {"height", h},
                              {"step_ms", r["step_ms"]},
                              {"kernel_ms", r["kernel_ms"]},
                              {"device_bytes", r["device_bytes"]}};
    };
    for (const auto& wl : {o.base}) check_workload(wl);
    std::vector<double> xn, yn, bn, xp, yp, bp;
    j["gaussians_series"] = nlohmann::json::array();
    for (size_t n : o.gaussians) {
        auto r = run(n, o.gaussians_width, o.gaussians_height);
        xn.push_back((double)n);
        yn.push_back(r["step_ms"].get<double>());
        bn.push_back(r["device_bytes"].get<double>());
        j["gaussians_series"].push_back(r);
    }
    j["sizes_series"] = nlohmann::json::array();
    for (const auto& [w, h] : o.sizes) {
        auto r = run(o.sizes_gaussians, w, h);
        xp.push_back((double)w * h);
        yp.push_back(r["step_ms"].get<double>());
        bp.push_back(r["device_bytes"].get<double>());
        j["sizes_series"].push_back(r);
    }
    j["frames"] = o.base.frames;
    j["features"] = o.base.features;
    j["repeats"] = o.base.repeats;
    const auto [en, an] = power_law(xn, yn);
    const auto [ep, ap] = power_law(xp, yp);
    j["exponent_gaussians"] = en;
    j["factor_gaussians"] = an;
    j["exponent_pixels"] = ep;
    j["factor_pixels"] = ap;
    j["device_bytes_per_gaussian"] = straight_line(xn, bn).first;
    j["device_bytes_per_pixel"] = straight_line(xp, bp).first;
    if (!o.plot.empty()) {
        plot_sweep(j, o.plot);
        j["plot"] = o.plot;
    }
    return j;
}

namespace {

// One log-log panel at (x0, y0) of size w x h inside img.
void panel(cv::Mat& img, int x0, int y0, int w, int h, const std::vector<double>& x, const std::vector<double>& y,
           double exponent, double factor, const std::string& xlabel, const std::string& title) {
    const cv::Scalar ink(40, 40, 40), grid(215, 215, 215), dot(200, 90, 20), fit(40, 40, 200);
    double lx0 = 1e300, lx1 = -1e300, ly0 = 1e300, ly1 = -1e300;
    for (size_t i = 0; i < x.size(); ++i) {
        if (x[i] <= 0 || y[i] <= 0) continue;
        lx0 = std::min(lx0, std::log10(x[i])), lx1 = std::max(lx1, std::log10(x[i]));
        ly0 = std::min(ly0, std::log10(y[i])), ly1 = std::max(ly1, std::log10(y[i]));
    }
    if (lx0 > lx1) return;
    lx0 = std::floor(lx0), lx1 = std::ceil(lx1), ly0 = std::floor(ly0), ly1 = std::ceil(ly1);
    if (lx1 <= lx0) lx1 = lx0 + 1;
    if (ly1 <= ly0) ly1 = ly0 + 1;
    const int L = 70, B = 50, R = 20, T = 30;
    auto px = [&](double v) { return x0 + L + (int)std::lround((std::log10(v) - lx0) / (lx1 - lx0) * (w - L - R)); };
    auto py = [&](double v) { return y0 + h - B - (int)std::lround((std::log10(v) - ly0) / (ly1 - ly0) * (h - B - T)); };
    for (double e = lx0; e <= lx1 + 1e-9; e += 1) {
        const int X = px(std::pow(10.0, e));
        cv::line(img, {X, y0 + T}, {X, y0 + h - B}, grid, 1);
        char b[32];
        std::snprintf(b, sizeof b, "1e%d", (int)e);
        cv::putText(img, b, {X - 14, y0 + h - B + 18}, cv::FONT_HERSHEY_SIMPLEX, 0.4, ink, 1, cv::LINE_AA);
    }
    for (double e = ly0; e <= ly1 + 1e-9; e += 1) {
        const int Y = py(std::pow(10.0, e));
        cv::line(img, {x0 + L, Y}, {x0 + w - R, Y}, grid, 1);
        char b[32];
        std::snprintf(b, sizeof b, "%g ms", std::pow(10.0, e));
        cv::putText(img, b, {x0 + 4, Y + 4}, cv::FONT_HERSHEY_SIMPLEX, 0.4, ink, 1, cv::LINE_AA);
    }
    cv::rectangle(img, {x0 + L, y0 + T}, {x0 + w - R, y0 + h - B}, ink, 1);
    const double a = std::pow(10.0, lx0), b = std::pow(10.0, lx1);
    cv::Point p0(px(a), py(factor * std::pow(a, exponent))), p1(px(b), py(factor * std::pow(b, exponent)));
    if (cv::clipLine(cv::Rect(x0 + L, y0 + T, w - L - R, h - B - T), p0, p1)) cv::line(img, p0, p1, fit, 1, cv::LINE_AA);
    for (size_t i = 0; i < x.size(); ++i)
        if (x[i] > 0 && y[i] > 0) cv::circle(img, {px(x[i]), py(y[i])}, 4, dot, cv::FILLED, cv::LINE_AA);
    char t[160];
    std::snprintf(t, sizeof t, "%s: step ~ %s^%.2f", title.c_str(), xlabel.c_str(), exponent);
    cv::putText(img, t, {x0 + L, y0 + 20}, cv::FONT_HERSHEY_SIMPLEX, 0.5, ink, 1, cv::LINE_AA);
    cv::putText(img, xlabel, {x0 + w / 2, y0 + h - 12}, cv::FONT_HERSHEY_SIMPLEX, 0.45, ink, 1, cv::LINE_AA);
}

}  // namespace

void plot_sweep(const nlohmann::json& j, const std::string& path) {
    const int W = 1000, H = 420;
    cv::Mat img(H, W, CV_8UC3, cv::Scalar(255, 255, 255));
    std::vector<double> xn, yn, xp, yp;
    for (const auto& r : j.at("gaussians_series")) xn.push_back(r["gaussians"]), yn.push_back(r["step_ms"]);
    for (const auto& r : j.at("sizes_series"))
        xp.push_back(r["width"].get<double>() * r["height"].get<double>()), yp.push_back(r["step_ms"]);
    const auto& g0 = j.at("gaussians_series").at(0);
    const std::string dev = j.contains("device") ? j["device"].value("label", std::string()) : std::string();
    panel(img, 0, 20, W / 2, H - 20, xn, yn, j["exponent_gaussians"], j["factor_gaussians"], "Gaussians",
          "at " + std::to_string(g0["width"].get<int>()) + "x" + std::to_string(g0["height"].get<int>()));
    panel(img, W / 2, 20, W / 2, H - 20, xp, yp, j["exponent_pixels"], j["factor_pixels"], "pixels",
          "at " + std::to_string(j.at("sizes_series").at(0)["gaussians"].get<size_t>()) + " Gaussians");
    cv::putText(img, "vgr bench sweep: full training step, " + dev, {10, 16}, cv::FONT_HERSHEY_SIMPLEX, 0.45,
                cv::Scalar(40, 40, 40), 1, cv::LINE_AA);
    cv::Mat rgb;
    cv::cvtColor(img, rgb, cv::COLOR_BGR2RGB);
    io::write_png_u8(path, W, H, 3, rgb.data);
}

}  // namespace vgr::bench
