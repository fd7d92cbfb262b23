// Owns: the implementation of appearance.hpp — edit images in, the region and the selection on the host,
// the engine, loss kernels and Adam on the device for the colour re-fit, and the selected colours back.
#include "serve/appearance.hpp"

#include <algorithm>
#include <cmath>
#include <filesystem>

#include "host/errors.hpp"
#include "io/image_io.hpp"
#include "io/paths.hpp"
#include "train/adam.hpp"
#include "vgr/splat.hpp"

namespace vgr::serve {

namespace {

constexpr uint32_t kNoGaussian = 0xffffffffu;
constexpr size_t kPointsPerPass = 16384;  // region pixels per weights pass (bounds its [Q,K] buffers)

std::string size_text(int w, int h) { return std::to_string(w) + "x" + std::to_string(h); }

io::Image read_sized(const std::string& path, int width, int height, const std::string& what) {
    io::Image img = io::read_image(path);
    if (img.width != width || img.height != height)
        throw InputError(what + " " + path + " is " + size_text(img.width, img.height) + ", the model's working size is " +
                         size_text(width, height));
    for (float v : img.data)
        if (!std::isfinite(v)) throw InputError(what + " " + path + " holds NaN or Inf");
    return img;
}

SplatCamera model_camera(const ModelConfig& c) {
    SplatCamera cam;
    cam.bg = {c.background[0], c.background[1], c.background[2]};
    cam.bg_depth = c.background_depth;
    return cam;
}

SplatConfig colour_engine_config(const ModelConfig& c) {
    SplatConfig sc;
    sc.width = c.width;
    sc.height = c.height;
    use_basis(sc, c);
    sc.C = 0;
    return sc;
}

// Pixel centres of the region, as weights-pass points [Q,2].
std::vector<float> region_points(const std::vector<uint8_t>& region, int width) {
    std::vector<float> pts;
    for (size_t p = 0; p < region.size(); ++p)
        if (region[p]) pts.insert(pts.end(), {(float)(p % (size_t)width), (float)(p / (size_t)width)});
    return pts;
}

// The re-fit's target: the repainted frame inside the region, the original render outside it.
std::vector<float> refit_target(const std::vector<float>& edited, const std::vector<float>& render,
                                const std::vector<uint8_t>& region) {
    const size_t hw = region.size();
    std::vector<float> y = render;
    for (size_t c = 0; c < 3; ++c)
        for (size_t p = 0; p < hw; ++p)
            if (region[p]) y[c * hw + p] = edited[c * hw + p];
    return y;
}

// Root mean of a per-pixel squared error err [H,W] (summed over 3 channels) over the pixels where
// (region != 0) == inside.
double rmse_where(const std::vector<float>& err, const std::vector<uint8_t>& region, bool inside) {
    double s = 0;
    size_t n = 0;
    for (size_t p = 0; p < region.size(); ++p) {
        if ((region[p] != 0) != inside) continue;
        s += err[p];
        n += 3;
    }
    return n ? std::sqrt(s / (double)n) : 0.0;
}

std::vector<uint8_t> edit_region(const AppearanceInput& in, const std::vector<float>& render, const ModelConfig& c,
                                 const AppearanceOptions& o) {
    if (!in.mask.empty()) return in.mask;
    const auto diff = difference_region(in.edited, render, in.scene_frame, c.width, c.height, o.threshold);
    return dilate_region(diff, c.width, c.height, o.dilate);
}

void check_input(const HostModel& m, const AppearanceInput& in) {
    const ModelConfig& c = m.config;
    const size_t hw = (size_t)c.width * c.height;
    if (in.frame < 0 || in.frame >= c.frames)
        throw InputError("appearance edit: frame " + std::to_string(in.frame) + " is outside the clip (0.." +
                         std::to_string(c.frames - 1) + ")");
    if (in.edited.size() != 3 * hw) throw InputError("appearance edit: the repainted frame is not " + size_text(c.width, c.height));
    if (!in.mask.empty() && in.mask.size() != hw) throw InputError("appearance edit: the mask is not " + size_text(c.width, c.height));
    if (!in.scene_frame.empty() && in.scene_frame.size() != 3 * hw)
        throw InputError("appearance edit: the scene's frame is not " + size_text(c.width, c.height));
    if (m.count == 0) throw InputError("appearance edit: the model holds no Gaussian");
}

// The device side of one appearance edit: the model's arrays, an engine rendering the edited frame, and the
// loss kernels and Adam of the colour re-fit.
class FrameRefit {
public:
    FrameRefit(Runtime& rt, const HostModel& m, int frame)
        : rt_(rt),
          n_(m.count),
          hw_((size_t)m.config.width * m.config.height),
          tau_((float)m.config.tau(frame)),
          sc_(colour_engine_config(m.config)),
          cam_(model_camera(m.config)),
          g_(upload_model(rt, m, m.count)),
          none_(rt.alloc<float>(1, "edit.no_extras")),
          params_(g_.view(none_, n_)),
          engine_(rt, sc_),
          loss_(rt, m.config.width, m.config.height) {}

    // The frame's colour [3,H,W]; the weights pass reads this render.
    std::vector<float> render() {
        engine_.forward(params_, cam_, tau_);
        return rt_.read(engine_.color(), 3 * hw_);
    }

    // selected [N]: 1 for each Gaussian whose weight reaches min_weight at some region pixel of the last render.
    std::vector<uint8_t> drawn_in(const std::vector<uint8_t>& region, const AppearanceOptions& o) {
        const std::vector<float> pts = region_points(region, sc_.width);
        const size_t total = pts.size() / 2, K = (size_t)std::max(1, o.max_pairs);
        const size_t chunk = std::min(total, kPointsPerPass);
        std::vector<uint8_t> selected(n_, 0);
        if (chunk == 0) return selected;
        auto dpts = rt_.alloc<float>(2 * chunk, "edit.region_points");
        auto ids = rt_.alloc<uint32_t>(chunk * K, "edit.region_ids");
        auto wts = rt_.alloc<float>(chunk * K, "edit.region_weights");
        auto counts = rt_.alloc<uint32_t>(chunk, "edit.region_counts");
        for (size_t at = 0; at < total; at += chunk) {
            const size_t q = std::min(chunk, total - at);
            rt_.write(dpts, pts.data() + 2 * at, 2 * q);
            engine_.point_weights(dpts, q, (int)K, ids, wts, counts);
            const auto hid = rt_.read(ids, q * K);
            const auto hw = rt_.read(wts, q * K);
            for (size_t e = 0; e < q * K; ++e)
                if (hid[e] != kNoGaussian && hid[e] < n_ && hw[e] >= o.min_weight) selected[hid[e]] = 1;
        }
        return selected;
    }

    // Per-pixel squared error [H,W] against the target before the first step and after the last.
    struct Errors {
        std::vector<float> before, after;
    };
    // o.steps Adam steps on the colours of the selected Gaussians toward `target` [3,H,W] at the frame.
    Errors refit(const std::vector<float>& target, const std::vector<uint8_t>& selected, const AppearanceOptions& o) {
        auto y = rt_.upload(target, "edit.target");
        auto sel = rt_.upload(selected, "edit.selected");
        RenderGrads up = RenderGrads::allocate(rt_, sc_);
        GaussianBuffers grads = GaussianBuffers::allocate(rt_, sc_, n_, "edit.grad");
        auto grad2d = rt_.alloc<float>(n_, "edit.grad2d");
        auto err = rt_.alloc<float>(hw_, "edit.error");
        AdamMoments mo{rt_.alloc<float>(3 * n_, "edit.adam_m"), rt_.alloc<float>(3 * n_, "edit.adam_v")};
        rt_.fill(mo.m, 0.f);
        rt_.fill(mo.v, 0.f);
        Adam adam(rt_);
        const float scale = 1.f / (3.f * (float)hw_);
        Errors out;
        for (int step = 1; step <= o.steps; ++step) {
            engine_.forward(params_, cam_, tau_);
            if (step == 1) {
                loss_.error(engine_.color(), y, err);
                out.before = rt_.read(err);
            }
            loss_.error_bwd(engine_.color(), y, scale, up.color);
            engine_.backward(params_, up, grads, grad2d);
            loss_.mask_rows(sel, n_, 3, grads.colors);
            const float lr = (float)exponential_lr(o.lr0, o.lr1, step - 1, o.steps - 1);
            adam.step(g_.colors, grads.colors, mo.m, mo.v, 3 * n_, lr, step);
        }
        engine_.forward(params_, cam_, tau_);
        loss_.error(engine_.color(), y, err);
        out.after = rt_.read(err);
        return out;
    }

    std::vector<float> colours() { return rt_.read(g_.colors, 3 * n_); }  // [N,3]

private:
    Runtime& rt_;
    size_t n_, hw_;
    float tau_;
    SplatConfig sc_;
    SplatCamera cam_;
    GaussianBuffers g_;
    Buffer<float> none_;
    GaussianBuffers params_;
    SplatEngine engine_;
    RecolorKernels loss_;
};

}  // namespace

std::vector<float> read_edit_image(const std::string& path, int width, int height) {
    const io::Image img = read_sized(path, width, height, "edited frame");
    const size_t hw = (size_t)width * height;
    std::vector<float> out(3 * hw);
    for (size_t p = 0; p < hw; ++p)
        for (int c = 0; c < 3; ++c) {
            const float v = img.data[p * img.channels + std::min(c, img.channels < 3 ? 0 : c)];
            out[(size_t)c * hw + p] = std::clamp(v, 0.f, 1.f);
        }
    return out;
}

std::vector<uint8_t> read_edit_mask(const std::string& path, int width, int height) {
    const io::Image img = read_sized(path, width, height, "mask");
    const size_t hw = (size_t)width * height;
    const int colours = std::min(img.channels, 3);
    std::vector<uint8_t> mask(hw, 0);
    size_t set = 0;
    for (size_t p = 0; p < hw; ++p) {
        for (int c = 0; c < colours; ++c)
            if (img.data[p * img.channels + c] != 0.f) mask[p] = 1;
        set += mask[p];
    }
    if (set == 0) throw InputError("mask " + path + " has no non-zero pixel");
    return mask;
}

std::vector<float> read_scene_frame(const std::string& scene_dir, int frame, int width, int height) {
    if (scene_dir.empty()) return {};
    const auto file = std::filesystem::path(scene_dir) / "frames" / io::frame_file_name(frame, ".png");
    std::error_code ec;
    if (!std::filesystem::is_regular_file(file, ec)) return {};
    const io::Image img = io::read_image(file.string());
    if (img.width != width || img.height != height || img.channels < 3) return {};
    const size_t hw = (size_t)width * height;
    std::vector<float> out(3 * hw);
    for (size_t p = 0; p < hw; ++p)
        for (int c = 0; c < 3; ++c) out[(size_t)c * hw + p] = img.data[p * img.channels + c];
    return out;
}

std::vector<uint8_t> difference_region(const std::vector<float>& edited, const std::vector<float>& render,
                                       const std::vector<float>& scene, int width, int height, float threshold) {
    const size_t hw = (size_t)width * height;
    auto differs = [&](const std::vector<float>& ref, size_t p) {
        for (size_t c = 0; c < 3; ++c)
            if (std::abs(edited[c * hw + p] - ref[c * hw + p]) > threshold) return true;
        return false;
    };
    std::vector<uint8_t> region(hw, 0);
    for (size_t p = 0; p < hw; ++p) region[p] = differs(render, p) && (scene.empty() || differs(scene, p));
    return region;
}

std::vector<uint8_t> dilate_region(const std::vector<uint8_t>& region, int width, int height, int r) {
    if (r <= 0) return region;
    // Separable: a row pass, then a column pass, each taking the maximum over [-r, r].
    std::vector<uint8_t> rows(region.size(), 0), out(region.size(), 0);
    for (int y = 0; y < height; ++y)
        for (int x = 0; x < width; ++x)
            for (int d = std::max(0, x - r); d <= std::min(width - 1, x + r) && !rows[(size_t)y * width + x]; ++d)
                rows[(size_t)y * width + x] = region[(size_t)y * width + d];
    for (int y = 0; y < height; ++y)
        for (int x = 0; x < width; ++x)
            for (int d = std::max(0, y - r); d <= std::min(height - 1, y + r) && !out[(size_t)y * width + x]; ++d)
                out[(size_t)y * width + x] = rows[(size_t)d * width + x];
    return out;
}

AppearanceReport edit_appearance(Runtime& rt, HostModel& m, const AppearanceInput& in, const AppearanceOptions& o) {
    check_input(m, in);
    if (o.steps < 1) throw InputError("appearance edit: steps must be >= 1");
    const std::string what = "appearance edit of frame " + std::to_string(in.frame);
    FrameRefit dev(rt, m, in.frame);
    const std::vector<float> render = dev.render();
    AppearanceReport rep;
    rep.used_scene = in.mask.empty() && !in.scene_frame.empty();
    const std::vector<uint8_t> region = edit_region(in, render, m.config, o);
    rep.region_pixels = (size_t)std::count(region.begin(), region.end(), (uint8_t)1);
    if (rep.region_pixels == 0) throw InputError(what + ": the repainted frame differs from the render nowhere (give --mask)");
    const std::vector<uint8_t> selected = dev.drawn_in(region, o);
    rep.selected = (size_t)std::count(selected.begin(), selected.end(), (uint8_t)1);
    if (rep.selected == 0) throw InputError(what + ": no Gaussian is drawn in the edited region");

    const auto err = dev.refit(refit_target(in.edited, render, region), selected, o);
    rep.region_rmse_before = rmse_where(err.before, region, true);
    rep.region_rmse_after = rmse_where(err.after, region, true);
    rep.outside_rmse_after = rmse_where(err.after, region, false);
    // Only the selected rows come back: every other value is the host's own, bit for bit.
    const std::vector<float> colours = dev.colours();
    for (size_t i = 0; i < m.count; ++i)
        if (selected[i]) std::copy(colours.begin() + 3 * i, colours.begin() + 3 * i + 3, m.colors.begin() + 3 * i);
    return rep;
}

RecolorKernels::RecolorKernels(Runtime& rt, int width, int height) : rt_(rt), hw_((size_t)width * height) {
    const char* f = "edit/recolor.cl";
    k_err_ = rt.kernel(f, "recolor_error");
    k_err_bwd_ = rt.kernel(f, "recolor_error_bwd");
    k_mask_ = rt.kernel(f, "recolor_mask_rows");
    wg_ = std::min<size_t>({64, rt.device().max_work_group_size, k_err_.max_work_group(), k_err_bwd_.max_work_group(),
                            k_mask_.max_work_group()});
    wg_ = std::max<size_t>(wg_, 1);
}

namespace {
void need(const std::string& what, size_t have, size_t want) {
    if (have < want)
        throw LaunchError("recolor: buffer '" + what + "' holds " + std::to_string(have) + " values, " + std::to_string(want) +
                          " needed");
}
}  // namespace

void RecolorKernels::error(const Buffer<float>& x, const Buffer<float>& y, Buffer<float>& err) {
    need(x.name(), x.size(), 3 * hw_);
    need(y.name(), y.size(), 3 * hw_);
    need(err.name(), err.size(), hw_);
    k_err_.args((uint32_t)hw_, x, y, err);
    rt_.launch(k_err_, Range(round_up(hw_, wg_)), Range(wg_));
}

void RecolorKernels::error_bwd(const Buffer<float>& x, const Buffer<float>& y, float scale, Buffer<float>& v_x) {
    need(x.name(), x.size(), 3 * hw_);
    need(y.name(), y.size(), 3 * hw_);
    need(v_x.name(), v_x.size(), 3 * hw_);
    k_err_bwd_.args((uint32_t)(3 * hw_), scale, x, y, v_x);
    rt_.launch(k_err_bwd_, Range(round_up(3 * hw_, wg_)), Range(wg_));
}

void RecolorKernels::mask_rows(const Buffer<uint8_t>& selected, size_t n, int width, Buffer<float>& v) {
    if (width < 1) throw LaunchError("recolor: row width must be >= 1");
    if (n * (size_t)width > 0xFFFFFFFFull) throw LaunchError("recolor: " + std::to_string(n) + " rows exceed 2^32 values");
    need(selected.name(), selected.size(), n);
    need(v.name(), v.size(), n * (size_t)width);
    if (n == 0) return;
    k_mask_.args((uint32_t)n, width, selected, v);
    rt_.launch(k_mask_, Range(round_up(n * (size_t)width, wg_)), Range(wg_));
}

}  // namespace vgr::serve
