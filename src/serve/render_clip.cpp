// Owns: the implementation of render_clip.hpp — the checks, the plan of times and views, the sinks (video,
// PNG folder, raw folders) and the render loop.
#include "serve/render_clip.hpp"

#include <algorithm>
#include <chrono>
#include <cmath>
#include <cstdio>
#include <cstring>
#include <filesystem>
#include <fstream>
#include <memory>
#include <optional>
#include <unistd.h>

#include <nlohmann/json.hpp>

#include "app/cli_util.hpp"
#include "host/errors.hpp"
#include "host/memory_check.hpp"
#include "host/runtime.hpp"
#include "io/atomic_file.hpp"
#include "io/image_io.hpp"
#include "io/npy.hpp"
#include "io/paths.hpp"
#include "io/video_writer.hpp"
#include "serve/model_render.hpp"
#include "serve/visualize.hpp"

namespace vgr::serve {

namespace fs = std::filesystem;

namespace {

enum class What { Rgb, Depth, Alpha, Label, Feature, Flow };
enum class Kind { Video, Png, Exr, Npy, Flo };

What parse_what(const std::string& s) {
    if (s == "rgb") return What::Rgb;
    if (s == "depth") return What::Depth;
    if (s == "alpha") return What::Alpha;
    if (s == "label") return What::Label;
    if (s == "feature") return What::Feature;
    if (s == "flow") return What::Flow;
    throw InputError("--what '" + s + "': use rgb, depth, alpha, label, feature or flow");
}

Stereo parse_stereo(const std::string& s) {
    if (s.empty()) return Stereo::None;
    if (s == "sbs") return Stereo::SideBySide;
    if (s == "anaglyph") return Stereo::Anaglyph;
    throw InputError("--stereo '" + s + "': use sbs or anaglyph");
}

Kind output_kind(const std::string& output, const std::string& format) {
    if (io::is_video_path(output)) return Kind::Video;
    if (!fs::path(output).extension().empty() && !fs::is_directory(output))
        throw InputError("-o " + output + ": use a video file name (.mp4, .mov, .m4v, .avi, .mkv) or a folder");
    if (format == "png") return Kind::Png;
    if (format == "exr") return Kind::Exr;
    if (format == "npy") return Kind::Npy;
    if (format == "flo") return Kind::Flo;
    throw InputError("--format '" + format + "': use png, exr, npy or flo");
}

// The scene's frame rate, when the model's scene is found and records one.
double scene_fps(const std::string& model) {
    const std::string scene = fitted_scene_folder(model);
    if (scene.empty()) return 0;
    std::ifstream in(fs::path(scene) / "scene.json");
    if (!in) return 0;
    try {
        const auto j = nlohmann::json::parse(in);
        return j.value("fps", 0.0);
    } catch (const std::exception&) {
        return 0;
    }
}

// Everything decided from the options and the model before any work.
struct Plan {
    What what = What::Rgb;
    Kind kind = Kind::Png;
    Stereo stereo = Stereo::None;
    std::vector<double> times;
    double step = 1, fps = 10;
    View view;
    std::optional<ViewPath> path;
    int width = 0, height = 0;
    bool raw() const { return kind == Kind::Exr || kind == Kind::Npy || kind == Kind::Flo; }
};

Plan make_plan(const RenderOptions& o, const HostModel& m) {
    Plan p;
    const ModelConfig& c = m.config;
    if (m.count == 0) throw InputError("the model holds no Gaussian to render");
    p.what = parse_what(o.what);
    p.kind = output_kind(o.output, o.format);
    p.stereo = parse_stereo(o.stereo);
    if (p.kind == Kind::Flo && p.what != What::Flow) throw InputError("--format flo holds flow only: add --what flow");
    if (p.stereo != Stereo::None && p.raw())
        throw InputError("--stereo makes viewable frames: write a video or a PNG folder, not --format " + o.format);
    if (!(o.baseline > 0 && o.baseline <= 30)) throw InputError("--baseline must lie in (0, 30] degrees");
    if (p.what == What::Label && c.labels == 0) throw InputError("--what label: the model has no label channels");
    if (p.what == What::Feature && c.features == 0) throw InputError("--what feature: the model has no feature channels");
    if (!(o.fps >= 0 && o.fps <= 1000)) throw InputError("--fps must lie in (0, 1000]");
    if (!(o.flow_max >= 0)) throw InputError("--flow-max must be >= 0");
    p.times = app::parse_times(o.times, "--times", c.frames);
    p.step = p.times.size() > 1 ? p.times[1] - p.times[0] : 1.0;
    if (!o.view.empty() && !o.view_path.empty()) throw InputError("give one of --view and --view-path, not both");
    if (!o.view.empty()) p.view = parse_view(o.view, "--view");
    if (!o.view_path.empty()) p.path = read_view_path(o.view_path);
    p.width = c.width, p.height = c.height;
    if (!o.size.empty()) app::parse_size(o.size, "--size", p.width, p.height);
    const double src = scene_fps(o.model);
    p.fps = o.fps > 0 ? o.fps : (src > 0 ? src : 10.0) / p.step;
    // The output's place: nothing is replaced without --force.
    std::error_code ec;
    if (fs::exists(o.output, ec) && !o.force) {
        const bool empty_dir = fs::is_directory(o.output, ec) && fs::is_empty(o.output, ec);
        if (!empty_dir) throw InputError("-o " + o.output + " exists: use --force to replace it");
    }
    if (fs::is_directory(o.output, ec) && p.kind == Kind::Video) throw InputError("-o " + o.output + " is a folder");
    if (p.kind != Kind::Video && fs::is_directory(o.output, ec) && !fs::is_empty(o.output, ec) &&
        !fs::exists(fs::path(o.output) / "times.json", ec))  // --force replaces only a render's folder
        throw InputError("--force replaces only a folder of rendered frames, and " + o.output + " holds no times.json");
    return p;
}

const char* frame_ext(Kind k) {
    switch (k) {
        case Kind::Exr: return ".exr";
        case Kind::Npy: return ".npy";
        case Kind::Flo: return ".flo";
        default: return ".png";
    }
}

// Middlebury .flo: the float 202021.25, width and height (int32), then [H,W,2] floats, little-endian.
std::string flo_bytes(int W, int H, const std::vector<float>& uv) {
    std::string b(12 + uv.size() * 4, '\0');
    const float magic = 202021.25f;
    const int32_t w = W, h = H;
    std::memcpy(&b[0], &magic, 4);
    std::memcpy(&b[4], &w, 4);
    std::memcpy(&b[8], &h, 4);
    std::memcpy(&b[12], uv.data(), uv.size() * 4);
    return b;
}

// The raw values of a render, interleaved [H,W,C].
std::vector<float> raw_values(const RenderMaps& r, What what, const ModelConfig& c, int& C) {
    const size_t hw = (size_t)r.width * r.height;
    const std::vector<float>* planes = &r.extras;
    int first = 0;
    switch (what) {
        case What::Rgb: planes = &r.color, C = 3; break;
        case What::Depth: planes = &r.depth, C = 1; break;
        case What::Alpha: planes = &r.alpha, C = 1; break;
        case What::Label: C = c.labels; break;
        case What::Feature: C = c.features, first = c.labels; break;
        case What::Flow: C = 2; break;
    }
    std::vector<float> out(hw * C);
    for (size_t p = 0; p < hw; ++p)
        for (int k = 0; k < C; ++k) out[p * C + k] = (*planes)[(size_t)(first + k) * hw + p];
    return out;
}

// Where the frames go: a video, or a folder staged beside its place.
class Sink {
public:
    Sink(const RenderOptions& o, const Plan& p, int frame_w, int frame_h) : o_(o), p_(p) {
        if (p.kind == Kind::Video) video_ = std::make_unique<io::VideoWriter>(o.output, frame_w, frame_h, p.fps, "-o " + o.output);
        else folder_ = std::make_unique<io::StagedFolder>(o.output);
        if (folder_) fs::create_directories(folder_->path());
    }
    void frame(int i, const Rgb8& f) {
        if (video_) video_->write_rgb(f.data.data());
        else io::write_png_u8(file(i).string(), f.width, f.height, 3, f.data.data());
    }
    void mask(int i, int label, int W, int H, const std::vector<uint8_t>& m) {
        const fs::path dir = folder_->path() / ("label_" + std::to_string(label));
        fs::create_directories(dir);
        io::write_png_u8((dir / io::frame_file_name(i, ".png")).string(), W, H, 1, m.data());
    }
    void raw(int i, int W, int H, int C, const std::vector<float>& v) {
        const std::string f = file(i).string();
        if (p_.kind == Kind::Exr) io::write_exr(f, W, H, C, v.data());
        else if (p_.kind == Kind::Flo) io::write_file_atomic(f, flo_bytes(W, H, v));
        else if (C == 1) io::write_npy(f, {(size_t)H, (size_t)W}, v.data());
        else io::write_npy(f, {(size_t)H, (size_t)W, (size_t)C}, v.data());
    }
    void commit(const nlohmann::json& manifest) {
        if (video_) {
            video_->commit();
            return;
        }
        io::write_file_atomic((folder_->path() / "times.json").string(), manifest.dump(2) + "\n");
        std::error_code ec;
        if (o_.force && fs::is_regular_file(o_.output, ec)) fs::remove(o_.output, ec);
        folder_->commit("rendered frames", o_.force);
    }

private:
    fs::path file(int i) const { return folder_->path() / io::frame_file_name(i, frame_ext(p_.kind)); }
    const RenderOptions& o_;
    const Plan& p_;
    std::unique_ptr<io::VideoWriter> video_;
    std::unique_ptr<io::StagedFolder> folder_;
};

// The 99th percentile of |flow| where something is drawn (at least 1 px).
double flow_scale(const RenderMaps& r) {
    const size_t hw = (size_t)r.width * r.height;
    std::vector<float> mag;
    for (size_t p = 0; p < hw; ++p)
        if (r.alpha[p] > 0.5f) mag.push_back(std::hypot(r.extras[p], r.extras[hw + p]));
    if (mag.empty()) return 1.0;
    std::sort(mag.begin(), mag.end());
    return std::max(1.0, (double)mag[(size_t)(0.99 * (mag.size() - 1))]);
}

Channels channels_of(What w) {
    if (w == What::Label || w == What::Feature) return Channels::Attributes;
    if (w == What::Flow) return Channels::Flow;
    return Channels::None;
}

}  // namespace

RenderSummary render_clip(const RenderOptions& o) {
    using clock = std::chrono::steady_clock;
    const auto t_start = clock::now();
    const HostModel m = load_model(model_folder(o.model));
    const ModelConfig& c = m.config;
    const Plan p = make_plan(o, m);
    Runtime rt(o.device);
    const int fw = p.stereo == Stereo::SideBySide ? 2 * p.width : p.width;
    {  // one render's maps on the device (colour, depth, alpha, extras, transmittance, counts) and on the host
        const double px = (double)p.width * p.height, extra = channels_of(p.what) == Channels::None ? 0 : c.attributes() + 2;
        const double params = (double)m.count * 4 * (14 + 3 * c.nb() + 4 * c.nb_rot() + c.attributes());
        const std::string what = "rendering at " + std::to_string(p.width) + "x" + std::to_string(p.height);
        check_device_memory(rt.device(), params + px * 4 * (7 + extra), what);
        check_host_memory(px * 4 * (5 + extra) * (p.stereo == Stereo::None ? 1 : 2) + (double)fw * p.height * 3, what);
    }
    Sink sink(o, p, fw, p.height);  // before the renderer: a video the encoder refuses costs nothing
    ModelRenderer renderer(rt, m, channels_of(p.what), p.width, p.height);
    const double centre = scene_centre_depth(m);
    double near = 0, far = 1;
    depth_range(m, 0.02, near, far);
    const std::optional<FeatureBasis> fb = p.what == What::Feature ? std::optional<FeatureBasis>(feature_basis(m)) : std::nullopt;
    const bool progress = !o.quiet && ::isatty(2);
    double flow_max = o.flow_max;
    RenderSummary s;
    s.device = rt.device().label();
    s.width = fw;
    s.height = p.height;
    RenderMaps maps, right;
    auto viewable = [&](const RenderMaps& r) {
        switch (p.what) {
            case What::Rgb: return color_frame(r);
            case What::Depth: return depth_frame(r, near, far);
            case What::Alpha: return alpha_frame(r);
            case What::Label: return label_frame(r, c.labels);
            case What::Feature: return feature_frame(r, *fb);
            case What::Flow: return flow_frame(r, flow_max);
        }
        return color_frame(r);
    };
    const double last = c.frames - 1;
    for (size_t i = 0; i < p.times.size(); ++i) {
        const double t = p.times[i];
        // Flow: to the next output time; at the clip's end, the step before it.
        double from = t, to = std::min(last, t + p.step);
        if (to <= t) from = std::max(0.0, t - p.step), to = t;
        const View v = p.path ? p.path->at(t) : p.view;
        const auto t0 = clock::now();
        renderer.render(t, view_camera(c, v, centre), maps, from, to);
        if (p.stereo != Stereo::None) {
            View r = v;
            r.yaw += o.baseline;
            renderer.render(t, view_camera(c, r, centre), right, from, to);
        }
        s.render_seconds += std::chrono::duration<double>(clock::now() - t0).count();
        if (p.what == What::Flow && flow_max <= 0) flow_max = flow_scale(maps);
        if (p.raw()) {
            int C = 0;
            const auto v = raw_values(maps, p.what, c, C);
            sink.raw((int)i, p.width, p.height, C, v);
        } else {
            const Rgb8 f = p.stereo == Stereo::None ? viewable(maps) : compose_stereo(viewable(maps), viewable(right), p.stereo);
            sink.frame((int)i, f);
            if (p.what == What::Label && p.kind == Kind::Png)
                for (int k = 1; k <= c.labels; ++k) sink.mask((int)i, k, p.width, p.height, label_mask(maps, k));
        }
        if (progress) std::fprintf(stderr, "\rrender: %zu/%zu frames", i + 1, p.times.size());
    }
    if (progress) std::fprintf(stderr, "\n");
    nlohmann::json manifest = {{"what", o.what}, {"format", o.format}, {"width", p.width}, {"height", p.height},
                               {"fps", p.fps},   {"times", p.times}};
    if (p.what == What::Depth) manifest["depth_range"] = {near, far};
    if (p.what == What::Flow) manifest["flow_max"] = flow_max;
    sink.commit(manifest);
    s.frames = (int)p.times.size();
    s.total_seconds = std::chrono::duration<double>(clock::now() - t_start).count();
    return s;
}

}  // namespace vgr::serve
