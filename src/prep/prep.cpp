// Owns: the prep pipeline of prep.hpp — input discovery, frame selection and resizing, prior import and
// validation, the computed flow/track prior, and the atomic scene write.
#include "prep/prep.hpp"

#include <algorithm>
#include <atomic>
#include <chrono>
#include <cmath>
#include <cstdio>
#include <exception>
#include <filesystem>
#include <nlohmann/json.hpp>
#include <opencv2/imgproc.hpp>
#include <random>
#include <functional>
#include <map>
#include <mutex>
#include <set>
#include <thread>
#include <unistd.h>

#include "host/errors.hpp"
#include "host/interrupt.hpp"
#include "io/image_io.hpp"
#include "io/atomic_file.hpp"
#include "io/checksum.hpp"
#include "io/npy.hpp"
#include "io/paths.hpp"
#include "io/video.hpp"
#include "prep/flow.hpp"
#include "train/scene.hpp"

namespace vgr::prep {
namespace fs = std::filesystem;

namespace {

// The smallest working size prep writes (the track grid, the losses' 11x11 windows and the fit need some
// pixels; a 1x1 "video" is a mistake).
constexpr int kMinWorkingSide = 8;

// Between the steps of a prep: a SIGINT / SIGTERM (host/interrupt.hpp) stops it, and the staging folder goes
// with the unwinding (io::StagedFolder).
void check_interrupt() { throw_if_interrupted("vgr: interrupted while preparing the scene; nothing was written"); }

bool is_image_ext(const std::string& e) {
    static const std::set<std::string> ok = {".png", ".jpg", ".jpeg", ".exr", ".tif", ".tiff", ".bmp", ".webp"};
    return ok.count(e) != 0;
}

std::vector<fs::path> sorted_files(const fs::path& dir, const std::function<bool(const fs::path&)>& keep) {
    std::vector<fs::path> v;
    std::error_code ec;
    for (const auto& e : fs::directory_iterator(dir, ec))
        if (e.is_regular_file() && keep(e.path())) v.push_back(e.path());
    if (ec) throw InputError("cannot list " + dir.string() + ": " + ec.message());
    std::sort(v.begin(), v.end());
    return v;
}

struct Range {
    int first = 0, last = -1, step = 1;  // last inclusive, -1 = end
};

Range parse_range(const std::string& s) {
    Range r;
    if (s.empty()) return r;
    int a = 0, b = -1, c = 1;
    char tail = 0;
    int n = std::sscanf(s.c_str(), "%d:%d:%d%c", &a, &b, &c, &tail);
    if (n < 2) {
        // "A:" (to the end) or "A::S"
        n = std::sscanf(s.c_str(), "%d::%d%c", &a, &c, &tail);
        if (n == 2) b = -1;
        else if (std::sscanf(s.c_str(), "%d:%c", &a, &tail) == 1 && s.back() == ':') b = -1, c = 1;
        else throw InputError("--frames '" + s + "' is not A:B or A:B:S");
    } else if (n == 4) {
        throw InputError("--frames '" + s + "' is not A:B or A:B:S");
    } else if (b < 0) {
        throw InputError("--frames '" + s + "' is not a valid range (frame numbers from 0; 'A:' runs to the end)");
    }
    if (a < 0 || c < 1 || (b >= 0 && b < a)) throw InputError("--frames '" + s + "' is not a valid range");
    r.first = a;
    r.last = b;
    r.step = c;
    return r;
}

std::vector<int> select_indices(const Range& r, int total, const std::string& what) {
    if (r.first >= total)
        throw InputError("--frames starts at " + std::to_string(r.first) + " but " + what + " has " +
                         std::to_string(total) + " frames (0.." + std::to_string(total - 1) + ")");
    if (r.last >= total)
        throw InputError("--frames ends at " + std::to_string(r.last) + " but " + what + " has " + std::to_string(total) +
                         " frames (0.." + std::to_string(total - 1) + ")");
    std::vector<int> idx;
    const int last = r.last < 0 ? total - 1 : r.last;
    for (int i = r.first; i <= last; i += r.step) idx.push_back(i);
    return idx;
}

std::string number_text(double v) {
    char b[32];
    std::snprintf(b, sizeof b, "%g", v);
    return b;
}

void check_finite(const std::vector<float>& v, const std::string& path) {
    for (size_t i = 0; i < v.size(); ++i)
        if (!std::isfinite(v[i])) throw InputError(path + ": holds NaN or Inf (element " + std::to_string(i) + ")");
}

// Priors are matched to frames by sorted order: either one per selected frame, or one per source frame
// (then the same selection applies).
std::vector<fs::path> match_priors(const std::vector<fs::path>& files, const std::vector<int>& sel, int source_frames,
                                   const std::string& what, const std::string& dir) {
    if (files.size() == sel.size()) return files;
    if ((int)files.size() == source_frames) {
        std::vector<fs::path> out;
        for (int i : sel) out.push_back(files[i]);
        return out;
    }
    if ((int)sel.size() == source_frames)
        throw InputError(what + " folder " + dir + " holds " + std::to_string(files.size()) + " files, expected " +
                         std::to_string(sel.size()) + " (one per frame)");
    throw InputError(what + " folder " + dir + " holds " + std::to_string(files.size()) + " files, expected " +
                     std::to_string(sel.size()) + " (one per selected frame) or " + std::to_string(source_frames) +
                     " (one per source frame)");
}

io::Image load_depth(const fs::path& p) {
    const std::string e = io::lower_extension(p);
    io::Image img;
    if (e == ".npy") {
        auto a = io::read_npy(p.string());
        if (a.shape.size() == 3 && a.shape[0] == 1) a.shape.erase(a.shape.begin());
        if (a.shape.size() == 3 && a.shape[2] == 1) a.shape.pop_back();
        if (a.shape.size() != 2) throw InputError(p.string() + ": depth must be a 2-D array [H,W]");
        img.height = (int)a.shape[0];
        img.width = (int)a.shape[1];
        img.channels = 1;
        img.data = std::move(a.data);
    } else if (e == ".png" || e == ".exr" || e == ".tif" || e == ".tiff") {
        img = io::read_image(p.string(), true);
        if (img.channels != 1) throw InputError(p.string() + ": depth image must be single-channel, it has " + std::to_string(img.channels));
        if (e == ".png" && io::image_bits(p.string()) != 16)
            throw InputError(p.string() + ": depth PNGs must be 16-bit");
    } else {
        throw InputError(p.string() + ": unsupported depth format (use .npy, .exr, .tif or 16-bit .png)");
    }
    check_finite(img.data, p.string());
    return img;
}

// A prior of another aspect ratio than the frames cannot be matched to them by resampling.
void check_aspect(int w, int h, int W, int H, const std::string& path) {
    const double a = (double)w / h, b = (double)W / H;
    if (std::abs(a - b) > 0.02 * b)
        throw InputError(path + ": is " + std::to_string(w) + "x" + std::to_string(h) + ", which does not match the " +
                         std::to_string(W) + "x" + std::to_string(H) + " frames' aspect ratio");
}

struct SourceFrames {
    std::vector<io::Image> frames;
    std::vector<std::string> names;  // source file per frame, or video#index
    int source_count = 0;
    double fps = 0;
    std::string kind;  // video | images | vgr-layout
};

SourceFrames load_frames(const fs::path& input, const Range& r) {
    SourceFrames s;
    std::error_code ec;
    if (fs::is_regular_file(input, ec)) {
        s.kind = "video";
        const auto info = io::probe_video(input.string());
        if (info.frames > 0) select_indices(r, info.frames, input.string());  // range check up front
        io::VideoInfo got;
        s.frames = io::decode_video(input.string(), r.first, r.last, r.step, &got);
        s.source_count = got.frames;
        s.fps = got.fps;
        if (s.frames.empty())
            throw InputError("--frames selects no frame of " + input.string() + " (" + std::to_string(got.frames) + " frames)");
        if (r.last >= got.frames)
            throw InputError("--frames ends at " + std::to_string(r.last) + " but " + input.string() + " has " +
                             std::to_string(got.frames) + " frames");
        for (size_t i = 0; i < s.frames.size(); ++i)
            s.names.push_back(input.filename().string() + "#" + std::to_string(r.first + (int)i * r.step));
        return s;
    }
    if (!fs::is_directory(input, ec)) throw InputError("input " + input.string() + " does not exist");
    fs::path dir = input;
    s.kind = "images";
    if (fs::is_directory(input / "images", ec)) {
        dir = input / "images";
        s.kind = "vgr-layout";
    }
    const auto files = sorted_files(dir, [](const fs::path& p) { return is_image_ext(io::lower_extension(p)); });
    if (files.empty()) throw InputError("folder " + dir.string() + " holds no images (png, jpg, exr, tif)");
    s.source_count = (int)files.size();
    const auto sel = select_indices(r, s.source_count, dir.string());
    for (int i : sel) {
        check_interrupt();
        auto img = io::read_image(files[i].string());
        if (img.channels == 1) {  // grey -> RGB
            io::Image rgb;
            rgb.width = img.width;
            rgb.height = img.height;
            rgb.channels = 3;
            rgb.data.resize((size_t)img.width * img.height * 3);
            for (size_t k = 0; k < img.data.size(); ++k) rgb.data[3 * k] = rgb.data[3 * k + 1] = rgb.data[3 * k + 2] = img.data[k];
            img = std::move(rgb);
        } else if (img.channels >= 3) {
            if (img.channels > 3) {
                io::Image rgb;
                rgb.width = img.width;
                rgb.height = img.height;
                rgb.channels = 3;
                rgb.data.resize((size_t)img.width * img.height * 3);
                for (size_t k = 0; k < (size_t)img.width * img.height; ++k)
                    for (int c = 0; c < 3; ++c) rgb.data[3 * k + c] = img.data[k * img.channels + c];
                img = std::move(rgb);
            }
        } else {
            throw InputError(files[i].string() + ": frames must be grey or RGB, it has " + std::to_string(img.channels) + " channels");
        }
        check_finite(img.data, files[i].string());
        if (!s.frames.empty() && (img.width != s.frames[0].width || img.height != s.frames[0].height))
            throw InputError(files[i].string() + ": frame is " + std::to_string(img.width) + "x" + std::to_string(img.height) +
                             ", the first frame " + s.names[0] + " is " + std::to_string(s.frames[0].width) + "x" +
                             std::to_string(s.frames[0].height));
        s.frames.push_back(std::move(img));
        s.names.push_back(files[i].string());
    }
    return s;
}

cv::Mat to_rgb8(const io::Image& img) {
    cv::Mat m(img.height, img.width, CV_8UC3);
    for (size_t i = 0; i < (size_t)img.width * img.height; ++i)
        for (int c = 0; c < 3; ++c)
            m.data[3 * i + c] = (uint8_t)std::lround(std::clamp(img.data[3 * i + c], 0.f, 1.f) * 255.f);
    return m;
}

// BootsTAPIR layout: DIR/{q}_{t}.npy, [N,4] = x, y, occlusion logit, expected-distance logit, in the source
// resolution. Returns one QueryTracks per query frame found, in our layout at the working size.
std::vector<QueryTracks> import_bootstapir(const fs::path& dir, const std::vector<int>& sel, int source_count,
                                           double sx, double sy) {
    std::map<int, std::map<int, fs::path>> pairs;
    for (const auto& p : sorted_files(dir, [](const fs::path& f) { return io::lower_extension(f) == ".npy"; })) {
        int q = -1, t = -1;
        char tail = 0;
        if (std::sscanf(p.stem().string().c_str(), "%d_%d%c", &q, &t, &tail) != 2)
            throw InputError(p.string() + ": track files must be named {query}_{target}.npy (BootsTAPIR layout)");
        pairs[q][t] = p;
    }
    if (pairs.empty()) throw InputError("tracks folder " + dir.string() + " holds no {query}_{target}.npy files");
    // Frame numbering: source frame indices (when they cover the source) or selected-frame indices.
    const int maxq = pairs.rbegin()->first;
    const bool source_numbering = maxq >= (int)sel.size() || (int)pairs.size() == source_count;
    std::map<int, int> to_local;  // file frame number -> local frame index
    for (size_t i = 0; i < sel.size(); ++i) to_local[source_numbering ? sel[i] : (int)i] = (int)i;
    std::vector<QueryTracks> out;
    auto sigmoid = [](float x) { return 1.f / (1.f + std::exp(-x)); };
    for (const auto& [q, targets] : pairs) {
        auto lq = to_local.find(q);
        if (lq == to_local.end()) continue;
        QueryTracks tr;
        tr.query_frame = lq->second;
        tr.frames = (int)sel.size();
        for (size_t i = 0; i < sel.size(); ++i) {
            const int file_t = source_numbering ? sel[i] : (int)i;
            auto it = targets.find(file_t);
            if (it == targets.end())
                throw InputError("tracks folder " + dir.string() + " lacks " + std::to_string(q) + "_" + std::to_string(file_t) + ".npy");
            auto a = io::read_npy(it->second.string());
            if (a.shape.size() != 2 || a.shape[1] != 4)
                throw InputError(it->second.string() + ": BootsTAPIR tracks must be [N,4], got a " + std::to_string(a.shape.size()) + "-D array");
            check_finite(a.data, it->second.string());
            if (a.shape[0] == 0) throw InputError(it->second.string() + ": holds no track ([0,4])");
            if (tr.points == 0) {
                tr.points = (int)a.shape[0];
                tr.data.assign((size_t)tr.frames * tr.points * 4, 0.f);
            } else if ((int)a.shape[0] != tr.points) {
                throw InputError(it->second.string() + ": holds " + std::to_string(a.shape[0]) + " tracks, " +
                                 std::to_string(q) + "_*.npy before it hold " + std::to_string(tr.points));
            }
            for (int k = 0; k < tr.points; ++k) {
                const float* s = &a.data[(size_t)k * 4];
                float* d = &tr.data[((size_t)i * tr.points + k) * 4];
                // Pixel coordinates at the source size (pixel centres at integers) -> working size.
                const double x = (s[0] + 0.5) * sx - 0.5, y = (s[1] + 0.5) * sy - 0.5;
                if (!(std::abs(x) <= kMaxTrackPixels && std::abs(y) <= kMaxTrackPixels))
                    throw InputError(it->second.string() + ": track " + std::to_string(k) + " at (" + number_text(s[0]) + ", " +
                                     number_text(s[1]) + ") lies more than 1e6 px outside the frame");
                d[0] = (float)x;
                d[1] = (float)y;
                const float vis = 1.f - sigmoid(s[2]), conf = 1.f - sigmoid(s[3]);
                d[2] = vis * conf > 0.5f ? 1.f : 0.f;
                d[3] = d[2] > 0 ? conf : 0.f;
            }
        }
        out.push_back(std::move(tr));
    }
    if (out.empty()) throw InputError("tracks folder " + dir.string() + ": no query frame matches the selected frames");
    return out;
}


}  // namespace

bool is_scene_dir(const std::string& path) {
    std::error_code ec;
    return fs::is_regular_file(fs::path(path) / "scene.json", ec);
}

void run_prep(const PrepOptions& o) {
    using clock = std::chrono::steady_clock;
    const auto t0 = clock::now();
    auto say = [&](const std::string& s) {
        if (!o.quiet) std::fprintf(stderr, "prep: %s\n", s.c_str());
    };
    if (o.output.empty()) throw InputError("prep needs an output folder (-o SCENE_DIR)");
    const fs::path out = fs::absolute(o.output);
    std::error_code ec;
    const bool replace = io::check_output_folder(out, o.force, {"scene.json"}, "output folder", "a scene folder");
    if (o.grid < 1 || o.grid > 256) throw InputError("--grid must be in 1..256");
    if (o.query_every < 0) throw InputError("--query-every must be >= 1");
    if (o.max_query_frames < 1 || o.max_query_frames > 100000) throw InputError("--max-query-frames must be in 1..100000");
    const FlowMethod method = flow_method_from_name(o.flow_method);
    const Range range = parse_range(o.frames);

    // Validate the prior folders before the (slow) decoding.
    for (const auto& [dir, what] : {std::pair{o.depth_dir, "--depth"}, std::pair{o.masks_dir, "--masks"},
                                    std::pair{o.features_dir, "--features"}, std::pair{o.tracks_dir, "--tracks"}})
        if (!dir.empty() && !fs::is_directory(dir, ec))
            throw InputError(std::string(what) + " folder " + dir + " does not exist");

    int W = 0, H = 0;  // --size, checked before the decoding
    if (!o.size.empty()) {
        char tail = 0;
        if (std::sscanf(o.size.c_str(), "%dx%d%c", &W, &H, &tail) != 2 || W <= 0 || H <= 0 || W > 16384 || H > 16384)
            throw InputError("--size '" + o.size + "' is not a size WxH");
    } else if (!(o.scale >= 0) || !std::isfinite(o.scale)) {
        throw InputError("--scale must be a positive number");
    }

    SourceFrames src = load_frames(o.input, range);
    check_interrupt();
    const int T = (int)src.frames.size();
    if (T < 2)
        throw InputError((o.frames.empty() ? o.input + " holds " : "--frames '" + o.frames + "' selects ") + std::to_string(T) +
                         " frame: a clip needs at least 2 frames");
    const int sw = src.frames[0].width, sh = src.frames[0].height;
    if (o.size.empty()) {
        W = sw, H = sh;
        if (o.scale > 0) {
            W = (int)std::min(1e9, std::round(sw * o.scale));
            H = (int)std::min(1e9, std::round(sh * o.scale));
        }
    }
    if (W < kMinWorkingSide || H < kMinWorkingSide || W > kMaxSceneSide || H > kMaxSceneSide) {
        const std::string how = !o.size.empty() ? "--size '" + o.size + "' makes" : o.scale > 0 ? "--scale makes" : "the frames give";
        throw InputError(how + " a " + std::to_string(W) + "x" + std::to_string(H) + " working size; it must lie within " +
                         std::to_string(kMinWorkingSide) + "x" + std::to_string(kMinWorkingSide) + ".." + std::to_string(kMaxSceneSide) +
                         "x" + std::to_string(kMaxSceneSide) + (o.size.empty() && o.scale <= 0 ? " (give --size)" : ""));
    }
    const bool computed_tracks = o.tracks_dir.empty() && o.compute_tracks &&
                                 !(src.kind == "vgr-layout" && fs::is_directory(fs::path(o.input) / "bootstapir", ec));
    if (computed_tracks && (o.grid / 2 >= W || o.grid / 2 >= H))
        throw InputError("--grid " + std::to_string(o.grid) + " leaves no query point in a " + std::to_string(W) + "x" +
                         std::to_string(H) + " frame (the points sit at grid/2, grid/2 + grid, ...)");
    if (computed_tracks) require_flow_size(method, W, H, "--flow", ": use another --flow or a larger --size");
    const std::vector<int> sel = [&] {
        if (src.kind == "video") {
            std::vector<int> v;
            for (int i = 0; i < T; ++i) v.push_back(range.first + i * range.step);
            return v;
        }
        return select_indices(range, src.source_count, o.input);
    }();
    say(std::to_string(T) + " frames of " + o.input + " (" + std::to_string(sw) + "x" + std::to_string(sh) + ") at " +
        std::to_string(W) + "x" + std::to_string(H));

    // Everything goes into a temporary sibling folder first.
    io::StagedFolder staged(out);
    const fs::path& tmp = staged.path();
    fs::create_directories(tmp / "frames", ec);
    if (ec) throw InputError("cannot create " + tmp.string() + ": " + ec.message());

    nlohmann::json manifest;
    manifest["format"] = "vgr-scene";
    manifest["version"] = 1;
    manifest["width"] = W;
    manifest["height"] = H;
    manifest["frames"] = T;
    manifest["fps"] = src.fps > 0 ? src.fps : 0.0;
    manifest["source"] = {{"path", fs::absolute(o.input).string()}, {"kind", src.kind}, {"width", sw},
                          {"height", sh}, {"frames", src.source_count}, {"selection", sel}};
    nlohmann::json priors = nlohmann::json::object();

    std::vector<io::Image> frames;
    for (int i = 0; i < T; ++i) {
        check_interrupt();
        frames.push_back(io::resize(src.frames[i], W, H));
        io::write_png((tmp / "frames" / io::frame_file_name(i, ".png")).string(), frames.back());
    }
    src.frames.clear();
    const double sx = (double)W / sw, sy = (double)H / sh;

    // --- depth ---
    std::string depth_dir = o.depth_dir;
    if (depth_dir.empty() && src.kind == "vgr-layout" && fs::is_directory(fs::path(o.input) / "marigold" / "depth_npy", ec))
        depth_dir = (fs::path(o.input) / "marigold" / "depth_npy").string();
    if (!depth_dir.empty()) {
        const auto files = match_priors(
            sorted_files(depth_dir, [](const fs::path& p) {
                const auto e = io::lower_extension(p);
                return e == ".npy" || e == ".exr" || e == ".png" || e == ".tif" || e == ".tiff";
            }),
            sel, src.source_count, "depth", depth_dir);
        fs::create_directories(tmp / "depth", ec);
        for (int i = 0; i < T; ++i) {
            check_interrupt();
            auto raw = load_depth(files[i]);
            check_aspect(raw.width, raw.height, W, H, files[i].string());
            auto d = io::resize(raw, W, H);
            if (o.depth_is_disparity)
                for (auto& v : d.data) v = -v;  // larger = farther, as rendered depth
            io::write_npy((tmp / "depth" / io::frame_file_name(i, ".npy")).string(), {(size_t)H, (size_t)W}, d.data.data());
        }
        priors["depth"] = {{"path", "depth"}, {"format", "npy float32 [H,W], larger = farther, affine-invariant"},
                           {"source", fs::absolute(depth_dir).string()}, {"negated_disparity", o.depth_is_disparity}};
    }

    // --- masks ---
    std::vector<cv::Mat> mask_ids;  // [T] CV_8U, for the computed tracks
    std::string masks_dir = o.masks_dir;
    if (masks_dir.empty() && src.kind == "vgr-layout" && fs::is_directory(fs::path(o.input) / "masks", ec))
        masks_dir = (fs::path(o.input) / "masks").string();
    if (!masks_dir.empty()) {
        const auto files = match_priors(
            sorted_files(masks_dir, [](const fs::path& p) { return io::lower_extension(p) == ".png"; }), sel,
            src.source_count, "masks", masks_dir);
        fs::create_directories(tmp / "masks", ec);
        std::vector<io::Image> ms;
        bool binary = true;
        int max_id = 0;
        for (int i = 0; i < T; ++i) {
            check_interrupt();
            auto m = io::read_image(files[i].string(), true);
            if (m.channels != 1)
                throw InputError(files[i].string() + ": masks must be single-channel PNGs, it has " +
                                 std::to_string(m.channels) + " channels");
            check_aspect(m.width, m.height, W, H, files[i].string());
            for (float v : m.data) {
                if (v != 0.f && v != 255.f) binary = false;
                max_id = std::max(max_id, (int)v);
            }
            ms.push_back(io::resize_labels(m, W, H));
        }
        if (binary) max_id = max_id > 0 ? 1 : 0;
        if (max_id > 255) throw InputError("masks in " + masks_dir + " use ids above 255");
        // Masks given with --masks must mark an object; all-background masks found in a VGR layout are kept
        // as they are (vgr synth pan writes them; the scene then has 0 objects).
        if (max_id == 0 && !o.masks_dir.empty())
            throw InputError("--masks " + masks_dir + " marks no object (every pixel is 0): give masks with objects, or none");
        for (int i = 0; i < T; ++i) {
            std::vector<uint8_t> ids(ms[i].data.size());
            for (size_t k = 0; k < ids.size(); ++k) ids[k] = (uint8_t)(binary ? (ms[i].data[k] > 127.f ? 1 : 0) : (int)ms[i].data[k]);
            io::write_png_u8((tmp / "masks" / io::frame_file_name(i, ".png")).string(), W, H, 1, ids.data());
            mask_ids.push_back(cv::Mat(H, W, CV_8U, ids.data()).clone());
        }
        priors["masks"] = {{"path", "masks"}, {"format", "png uint8 [H,W], 0 = background, k = object k"},
                           {"objects", max_id}, {"binary_source", binary}, {"source", fs::absolute(masks_dir).string()}};
    }

    // --- features ---
    if (!o.features_dir.empty()) {
        const auto files = match_priors(
            sorted_files(o.features_dir, [](const fs::path& p) { return io::lower_extension(p) == ".npy"; }), sel,
            src.source_count, "features", o.features_dir);
        fs::create_directories(tmp / "features", ec);
        size_t D = 0;
        int fw = 0, fh = 0;
        for (int i = 0; i < T; ++i) {
            check_interrupt();
            auto a = io::read_npy(files[i].string());
            if (a.shape.size() != 3) throw InputError(files[i].string() + ": features must be [H,W,D]");
            const size_t labels = priors.contains("masks") ? priors["masks"]["objects"].get<size_t>() : 0;
            if (a.shape[2] < 1 || a.shape[2] + labels > (size_t)kMaxSceneChannels)
                throw InputError(files[i].string() + ": has " + std::to_string(a.shape[2]) + " feature channels; with " +
                                 std::to_string(labels) + " mask objects a scene holds 1.." +
                                 std::to_string(kMaxSceneChannels - (int)labels) + " (the model renders " +
                                 std::to_string(kMaxSceneChannels) + " attribute channels)");
            if (a.shape[0] < 1 || a.shape[1] < 1) throw InputError(files[i].string() + ": the feature map is empty");
            if (D == 0) D = a.shape[2];
            if (a.shape[2] != D)
                throw InputError(files[i].string() + ": has " + std::to_string(a.shape[2]) + " feature channels, the first file " + std::to_string(D));
            check_finite(a.data, files[i].string());
            io::Image f;
            f.height = (int)a.shape[0];
            f.width = (int)a.shape[1];
            f.channels = (int)D;
            f.data = std::move(a.data);
            check_aspect(f.width, f.height, W, H, files[i].string());
            // Kept at their own size when no larger than the working size (feature extractors work at a
            // fraction of the image: the fit samples them bilinearly), else brought down to it.
            if (i == 0) fw = std::min(f.width, W), fh = std::min(f.height, H);
            if (f.width != fw || f.height != fh) f = io::resize(f, fw, fh);
            io::write_npy((tmp / "features" / io::frame_file_name(i, ".npy")).string(), {(size_t)fh, (size_t)fw, D},
                          f.data.data());
        }
        priors["features"] = {{"path", "features"}, {"format", "npy float32 [h,w,D]"}, {"channels", D},
                              {"width", fw}, {"height", fh}, {"source", fs::absolute(o.features_dir).string()}};
    }

    // --- tracks: imported, or computed from optical flow ---
    std::string tracks_dir = o.tracks_dir;
    if (tracks_dir.empty() && src.kind == "vgr-layout" && fs::is_directory(fs::path(o.input) / "bootstapir", ec))
        tracks_dir = (fs::path(o.input) / "bootstapir").string();
    std::vector<QueryTracks> tracks;
    std::vector<OrderPair> order_pairs;
    nlohmann::json track_info;
    if (!tracks_dir.empty()) {
        tracks = import_bootstapir(tracks_dir, sel, src.source_count, sx, sy);
        track_info = {{"source", fs::absolute(tracks_dir).string()}, {"kind", "bootstapir"}};
    } else if (o.compute_tracks && T >= 2) {
        const auto tf = clock::now();
        std::vector<cv::Mat> rgb, fwd(T - 1), bwd(T - 1);
        std::vector<cv::Mat> grey(T);  // for the objects' own flows and the registration
        for (const auto& f : frames) {
            rgb.push_back(to_rgb8(f));
            cv::cvtColor(rgb.back(), grey[rgb.size() - 1], cv::COLOR_RGB2GRAY);
        }
        std::vector<Consistency> cf(T - 1), cb(T - 1);
        // The 2 (T - 1) flows are independent: one worker per core takes the next one (most of the methods
        // run on one core); the first error or an interrupt stops the others and is rethrown here.
        // With masks, the objects' own flows (object_flows) are 2 (T - 1) more jobs.
        const bool own_flows = o.object_flow && (int)mask_ids.size() == T;
        std::vector<std::vector<ObjectFlow>> own_fwd(T - 1), own_bwd(T - 1);
        const int dense_jobs = 2 * (T - 1), jobs = dense_jobs * (own_flows ? 2 : 1);
        std::atomic<int> next{0};
        std::atomic<bool> failed{false};
        std::exception_ptr error;
        std::mutex error_mutex;
        auto worker = [&] {
            for (int j; !failed && (j = next++) < jobs;) {
                try {
                    check_interrupt();
                    const int t = (j % dense_jobs) / 2;
                    const bool forward = j % 2 == 0;
                    if (j >= dense_jobs && forward) own_fwd[t] = object_flows(grey[t], grey[t + 1], mask_ids[t], mask_ids[t + 1], method);
                    else if (j >= dense_jobs) own_bwd[t] = object_flows(grey[t + 1], grey[t], mask_ids[t + 1], mask_ids[t], method);
                    else if (forward) fwd[t] = compute_flow(rgb[t], rgb[t + 1], method);
                    else bwd[t] = compute_flow(rgb[t + 1], rgb[t], method);
                } catch (...) {
                    std::lock_guard<std::mutex> lock(error_mutex);
                    if (!error) error = std::current_exception();
                    failed = true;
                }
            }
        };
        const int workers = std::clamp((int)std::thread::hardware_concurrency(), 1, std::min(jobs, 16));
        std::vector<std::thread> pool;
        for (int w = 1; w < workers; ++w) pool.emplace_back(worker);
        worker();
        for (auto& th : pool) th.join();
        if (error) std::rethrow_exception(error);
        int own_seen = 0, own_used = 0;
        if (own_flows) {
            for (int t = 0; t + 1 < T; ++t) {
                own_seen += (int)own_fwd[t].size();
                own_used += apply_object_flows(fwd[t], bwd[t], own_fwd[t], own_bwd[t], mask_ids[t], mask_ids[t + 1]);
            }
            say("objects' own flow used in " + std::to_string(own_used) + " of " + std::to_string(own_seen) +
                " (object, frame pair)s");
        }
        const bool registering = o.register_objects && (int)mask_ids.size() == T;
        int seen = 0, reg = 0;
        // [object id - 1][pair t]: the registered translation t -> t + 1, or null (init_mask_carry reads it).
        nlohmann::json motion = nlohmann::json::array();
        if (registering) {
            const int objects = priors["masks"]["objects"].get<int>();
            for (int k = 0; k < objects; ++k) motion.push_back(nlohmann::json::array());
            for (int t = 0; t + 1 < T; ++t) {
                const auto a = register_objects(fwd[t], bwd[t], grey[t], grey[t + 1], mask_ids[t], mask_ids[t + 1]);
                seen += a.objects, reg += a.registered;
                for (auto& m : motion) m.push_back(nullptr);
                for (const auto& [k, d] : a.motion)
                    if (k >= 1 && k <= objects) motion[k - 1][t] = {std::round(d.x * 1e4) / 1e4, std::round(d.y * 1e4) / 1e4};
            }
            say("objects' motion registered in " + std::to_string(reg) + " of " + std::to_string(seen) +
                " (object, frame pair)s");
        }
        for (int t = 0; t + 1 < T; ++t) {
            ConsistencyParams cp;
            cp.motion_boundary = o.motion_boundary;
            cf[t] = forward_backward(fwd[t], bwd[t], cp);
            cb[t] = forward_backward(bwd[t], fwd[t], cp);
        }
        if (o.occlusion_order) order_pairs = occlusion_order_pairs(fwd, bwd, cf, cb);  // their plain checks
        const double flow_s = std::chrono::duration<double>(clock::now() - tf).count();
        const bool by_masks = o.mask_occlusion && (int)mask_ids.size() == T;
        const std::vector<cv::Mat> lab = o.max_colour_jump > 0 ? lab_frames(rgb) : std::vector<cv::Mat>();
        const int every = o.query_every > 0 ? o.query_every : (T + o.max_query_frames - 1) / o.max_query_frames;
        for (int q = 0; q < T; q += every) {
            check_interrupt();
            tracks.push_back(chain_tracks(q, o.grid, fwd, bwd, cf, cb, by_masks ? &mask_ids : nullptr,
                                          o.max_colour_jump > 0 ? &lab : nullptr, o.max_colour_jump,
                                          o.lk_refine ? &grey : nullptr));
        }
        double occl = 0;
        for (const auto& c : cf) occl += cv::mean(c.occluded)[0];
        track_info = {{"kind", "computed"}, {"flow_method", flow_method_name(method)}, {"grid", o.grid},
                      {"query_every", every}, {"flow_seconds", flow_s},
                      {"mean_occluded_fraction", T > 1 ? occl / (T - 1) : 0.0},
                      {"consistency", {{"alpha", 0.01}, {"beta", 0.5}, {"sigma", 1.0}}},
                      {"mask_occlusion", by_masks}, {"motion_boundary", o.motion_boundary}, {"lk_refine", o.lk_refine}, {"max_colour_jump", o.max_colour_jump},
                      {"object_flow", {{"on", own_flows}, {"pairs", own_seen}, {"used", own_used}}},
                      {"object_registration", {{"on", registering}, {"pairs", seen}, {"registered", reg}, {"motion", motion}}}};
        say("flow (" + flow_method_name(method) + ") for " + std::to_string(T - 1) + " frame pairs in " +
            std::to_string((int)std::lround(flow_s)) + " s");
    }
    if (!tracks.empty()) {
        fs::create_directories(tmp / "tracks", ec);
        std::vector<int> qs;
        for (const auto& tr : tracks) {
            io::write_npy((tmp / "tracks" / ("q" + io::frame_file_name(tr.query_frame, ".npy"))).string(),
                          {(size_t)tr.frames, (size_t)tr.points, 4}, tr.data.data());
            qs.push_back(tr.query_frame);
        }
        track_info["path"] = "tracks";
        track_info["format"] = "npy float32 [T,N,4] per query frame: x, y (pixels), visible (0/1), confidence";
        track_info["query_frames"] = qs;
        track_info["points"] = tracks[0].points;
        priors["tracks"] = track_info;
    }
    if (o.occlusion_order && !tracks.empty() && track_info.value("kind", "") == "computed") {
        fs::create_directories(tmp / "order", ec);
        std::vector<float> rows;
        rows.reserve(order_pairs.size() * 5);
        std::set<int> frames_with;
        for (const auto& p : order_pairs) {
            rows.insert(rows.end(), {(float)p.t, (float)p.bx, (float)p.by, (float)p.fx, (float)p.fy});
            frames_with.insert(p.t);
        }
        io::write_npy((tmp / "order" / "pairs.npy").string(), {order_pairs.size(), 5}, rows.data());
        priors["order"] = {{"path", "order/pairs.npy"}, {"kind", "occlusion"},
                           {"format", "npy float32 [P,5]: t, x, y of the pixel behind, x, y of the pixel in front"},
                           {"pairs", order_pairs.size()}, {"frames", frames_with.size()}};
        say("occlusion order: " + std::to_string(order_pairs.size()) + " pairs on " + std::to_string(frames_with.size()) +
            " frames");
    }
    check_interrupt();
    manifest["priors"] = priors;
    {  // the CRC-32 of every file written, verified by load_scene
        nlohmann::json files = nlohmann::json::object();
        std::vector<fs::path> all;
        for (const auto& e : fs::recursive_directory_iterator(tmp))
            if (e.is_regular_file()) all.push_back(e.path());
        std::sort(all.begin(), all.end());
        for (const auto& f : all)
            files[f.lexically_relative(tmp).generic_string()] = io::crc32_hex(io::crc32_of(io::read_file(f.string())));
        manifest["files"] = files;
    }
    manifest["prep_seconds"] = std::chrono::duration<double>(clock::now() - t0).count();
    io::write_file_atomic((tmp / "scene.json").string(), manifest.dump(2) + "\n");
    staged.commit("scene", replace);
    say("wrote " + out.string());
}

}  // namespace vgr::prep
