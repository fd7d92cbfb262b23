// Owns: the fit's reports (report.hpp): log.jsonl, the progress line, loss.png and render_mid.png.
#include "train/report.hpp"

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <opencv2/imgproc.hpp>

#include "host/errors.hpp"
#include "io/atomic_file.hpp"
#include "io/image_io.hpp"
#include "train/image_loss.hpp"

namespace vgr {
namespace fs = std::filesystem;

std::string fmt(const char* f, double v) {
    char b[64];
    std::snprintf(b, sizeof b, f, v);
    return b;
}

std::string duration(double s) {
    if (!std::isfinite(s) || s < 0) return "?";
    const int m = (int)(s / 60), sec = (int)s % 60;
    return m > 0 ? std::to_string(m) + "m" + (sec < 10 ? "0" : "") + std::to_string(sec) + "s" : std::to_string(sec) + "s";
}

void write_json_atomic(const fs::path& path, const nlohmann::json& j) {
    const fs::path tmp = path.string() + ".tmp";
    {
        std::ofstream out(tmp);
        out << j.dump(2) << "\n";
        if (!out) throw InputError("cannot write " + path.string());
    }
    std::error_code ec;
    fs::rename(tmp, path, ec);
    if (ec) throw InputError("cannot write " + path.string() + ": " + ec.message());
}

FitLog::FitLog(const fs::path& out, bool resume, int start) {
    std::vector<std::string> keep;
    {
        std::ifstream in(out / "log.jsonl");
        std::string line;
        while (resume && std::getline(in, line)) {
            try {
                auto j = nlohmann::json::parse(line);
                if (j.at("step").get<int>() > start) break;
                curve_.push_back({j.at("step").get<int>(), {j.at("l1").get<float>(), j.at("ssim").get<float>(), j.at("mse").get<float>()}});
                keep.push_back(line);
            } catch (...) {
                break;
            }
        }
    }
    // Rewritten through a temporary and a rename: a crash here keeps the old log whole.
    std::string text;
    for (const auto& l : keep) text += l + "\n";
    io::write_file_atomic((out / "log.jsonl").string(), text);
    log_.open(out / "log.jsonl", std::ios::app);
}

void FitLog::add(int step, const std::vector<float>& v, size_t gaussians, double secs) {
    if (v.size() < 8) return;
    const double psnr = psnr_from_mse(v[2]);
    const double loss = ImageLoss::loss(v[0], v[1]);
    nlohmann::json j = {{"step", step}, {"loss", loss}, {"l1", v[0]}, {"ssim", v[1]}, {"mse", v[2]},
                        {"psnr", psnr}, {"depth", v[3]}, {"flow", v[4]}, {"label", v[5]}, {"feature", v[6]}, {"arap", v[7]},
                        {"gflow", v.size() > 8 ? v[8] : 0.f}, {"smooth", v.size() > 9 ? v[9] : 0.f}, {"gmask", v.size() > 10 ? v[10] : 0.f}, {"order", v.size() > 11 ? v[11] : 0.f}, {"gaussians", gaussians}, {"seconds", secs}};
    log_ << j.dump() << "\n";
    log_.flush();
    curve_.push_back({step, {v[0], v[1], v[2]}});
}

void print_progress(int step, int iters, double rate, const std::vector<float>& v, size_t gaussians) {
    if (v.size() < 8) return;
    std::fprintf(stderr,
                 "\rstep %d/%d  %.1f it/s  loss %.4f (l1 %.4f ssim %.3f depth %.4f flow %.4f arap %.2g)  PSNR %.2f  %zu G  "
                 "ETA %s   ",
                 step, iters, rate, ImageLoss::loss(v[0], v[1]), v[0], v[1], v[3], v[4], v[7], psnr_from_mse(v[2]),
                 gaussians, duration((iters - step) / std::max(rate, 1e-9)).c_str());
}

// Loss and PSNR curves as a PNG (OpenCV drawing).
void write_curve(const fs::path& path, const std::vector<std::pair<int, std::vector<float>>>& log) {
    const int W = 800, H = 400, ml = 60, mr = 60, mt = 30, mb = 40;
    cv::Mat img(H, W, CV_8UC3, cv::Scalar(255, 255, 255));
    if (log.size() >= 2) {
        const double x0 = log.front().first, x1 = std::max<double>(log.back().first, x0 + 1);
        double lmin = 1e30, lmax = -1e30, pmin = 1e30, pmax = -1e30;
        for (const auto& [s, v] : log) {
            const double l = ImageLoss::loss(v[0], v[1]), p = psnr_from_mse(v[2]);
            lmin = std::min(lmin, l), lmax = std::max(lmax, l);
            if (std::isfinite(p)) pmin = std::min(pmin, p), pmax = std::max(pmax, p);
        }
        if (lmax <= lmin) lmax = lmin + 1e-6;
        if (pmax <= pmin) pmax = pmin + 1e-6;
        auto X = [&](double s) { return (int)(ml + (W - ml - mr) * (s - x0) / (x1 - x0)); };
        auto YL = [&](double l) { return (int)(mt + (H - mt - mb) * (1 - (l - lmin) / (lmax - lmin))); };
        auto YP = [&](double p) { return (int)(mt + (H - mt - mb) * (1 - (p - pmin) / (pmax - pmin))); };
        for (size_t i = 1; i < log.size(); ++i) {
            const auto& a = log[i - 1];
            const auto& b = log[i];
            cv::line(img, {X(a.first), YL(ImageLoss::loss(a.second[0], a.second[1]))},
                     {X(b.first), YL(ImageLoss::loss(b.second[0], b.second[1]))}, cv::Scalar(200, 60, 30), 1, cv::LINE_AA);
            const double pa = psnr_from_mse(a.second[2]), pb = psnr_from_mse(b.second[2]);
            if (std::isfinite(pa) && std::isfinite(pb))
                cv::line(img, {X(a.first), YP(pa)}, {X(b.first), YP(pb)}, cv::Scalar(30, 30, 200), 1, cv::LINE_AA);
        }
        cv::rectangle(img, {ml, mt}, {W - mr, H - mb}, cv::Scalar(0, 0, 0));
        auto text = [&](const std::string& s, int x, int y, cv::Scalar c) {
            cv::putText(img, s, {x, y}, cv::FONT_HERSHEY_SIMPLEX, 0.45, c, 1, cv::LINE_AA);
        };
        text("render loss (0.8 L1 + 0.2 (1-SSIM))", ml, 20, cv::Scalar(200, 60, 30));
        text("training-frame PSNR (dB)", W - 280, 20, cv::Scalar(30, 30, 200));
        text(fmt("%.4f", lmax), 2, mt + 10, cv::Scalar(200, 60, 30));
        text(fmt("%.4f", lmin), 2, H - mb, cv::Scalar(200, 60, 30));
        text(fmt("%.1f", pmax), W - mr + 5, mt + 10, cv::Scalar(30, 30, 200));
        text(fmt("%.1f", pmin), W - mr + 5, H - mb, cv::Scalar(30, 30, 200));
        text("step " + std::to_string((int)x0), ml, H - 15, cv::Scalar(0, 0, 0));
        text(std::to_string((int)x1), W - mr - 40, H - 15, cv::Scalar(0, 0, 0));
    }
    cv::Mat rgb;
    cv::cvtColor(img, rgb, cv::COLOR_BGR2RGB);
    io::write_png_u8(path.string(), W, H, 3, rgb.data);
}

void write_preview(const fs::path& path, const std::vector<float>& planar, int width, int height) {
    const size_t hw = (size_t)width * height;
    std::vector<uint8_t> px(hw * 3);
    for (size_t p = 0; p < hw; ++p)
        for (int c = 0; c < 3; ++c) px[p * 3 + c] = (uint8_t)std::lround(std::clamp(planar[c * hw + p], 0.f, 1.f) * 255.f);
    io::write_png_u8(path.string(), width, height, 3, px.data());
}

void write_summary(const fs::path& out, const FitSummary& sum, double train_seconds, const DeviceInfo& device,
                   const std::string& scene_dir, const Scene& scene, const std::string& how,
                   const std::vector<double>& per_frame, const TrainConfig& cfg) {
    nlohmann::json sj = {{"psnr", sum.psnr}, {"ssim", sum.ssim}, {"seconds", sum.seconds}, {"train_seconds", train_seconds},
                         {"iterations", sum.iterations}, {"gaussians", sum.gaussians}, {"device", sum.device},
                         {"render_overflows", sum.render_overflows},
                         {"platform", device.platform_name}, {"scene", fs::absolute(scene_dir).string()},
                         {"frames", scene.frames}, {"width", scene.width}, {"height", scene.height},
                         {"init", how}, {"per_frame_psnr", per_frame}, {"config", cfg.to_json()},
                         {"priors", {{"depth", scene.has_depth()}, {"depth_source", scene.has_depth() ? scene.depth_source : "none"}, {"tracks", scene.has_tracks()},
                                     {"masks", scene.objects > 0}, {"features", scene.feature_channels > 0}}}};
    write_json_atomic(out / "summary.json", sj);
}

}  // namespace vgr
