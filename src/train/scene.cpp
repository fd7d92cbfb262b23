// Owns: the scene-folder reader of scene.hpp.
#include "train/scene.hpp"

#include <cmath>
#include <cstdio>
#include <filesystem>
#include <fstream>
#include <nlohmann/json.hpp>
#include <opencv2/imgproc.hpp>

#include "host/errors.hpp"
#include "io/image_io.hpp"
#include "io/atomic_file.hpp"
#include "io/checksum.hpp"
#include "io/json_fields.hpp"
#include "io/npy.hpp"

namespace vgr {
namespace fs = std::filesystem;

namespace {
std::string numbered(const fs::path& dir, int i, const char* ext, const char* prefix = "") {
    char b[48];
    std::snprintf(b, sizeof b, "%s%05d%s", prefix, i, ext);
    return (dir / b).string();
}

void check_values(const std::vector<float>& v, const std::string& path) {
    for (size_t i = 0; i < v.size(); ++i)
        if (!std::isfinite(v[i])) throw InputError(path + ": holds NaN or Inf (element " + std::to_string(i) + ")");
}

std::string shape_text(const std::vector<size_t>& s) {
    std::string r = "[";
    for (size_t i = 0; i < s.size(); ++i) r += (i ? "," : "") + std::to_string(s[i]);
    return r + "]";
}

}  // namespace

Scene load_scene(const std::string& dir) {
    Scene s;
    s.dir = dir;
    const fs::path root(dir);
    std::error_code ec;
    if (!fs::is_regular_file(root / "scene.json", ec))
        throw InputError("scene folder " + dir + " has no scene.json (make one with vgr prep)");
    const std::string src = (root / "scene.json").string();
    const nlohmann::json j = io::read_json_file(src);
    if (!j.is_object()) throw InputError(src + ": not a scene manifest (expected a JSON object)");
    if (!j.contains("format") || j["format"] != "vgr-scene")
        throw InputError(src + ": not a vgr scene manifest (no \"format\": \"vgr-scene\")");
    if (!j.contains("version") || !j["version"].is_number_integer() || j["version"] != kSceneVersion)
        throw InputError(src + ": scene format version " + (j.contains("version") ? io::json_excerpt(j["version"]) : "(none)") +
                         " is not one this vgr reads (" + std::to_string(kSceneVersion) + "); prepare the scene again with vgr prep");
    // The CRC-32 of every file prep wrote ('files', {relative path: crc32 hex}; scenes written before it, or by
    // hand, have none and are read as they are): a damaged or missing file is named before anything is read.
    if (j.contains("files")) {
        if (!j["files"].is_object()) throw InputError(src + ": 'files' must be an object of {path: crc32}");
        for (auto it = j["files"].begin(); it != j["files"].end(); ++it) {
            const fs::path rel(it.key());
            bool safe = !rel.empty() && rel.is_relative();
            for (const auto& part : rel) safe = safe && part != ".." && part != ".";
            if (!safe || !it.value().is_string())
                throw InputError(src + ": 'files' entry " + io::json_excerpt(nlohmann::json(it.key())) +
                                 " is not a relative path with a crc32 string");
            const fs::path f = root / rel;
            if (!fs::is_regular_file(f, ec)) throw InputError(f.string() + ": listed in scene.json but missing");
            io::check_crc32(f.string(), io::crc32_of(io::read_file(f.string())), it.value().get<std::string>());
        }
    }
    // Sizes the splatting engine renders; every field checked for its type (io/json_fields).
    s.width = (int)io::json_int(j, "width", 1, 16384, src);
    s.height = (int)io::json_int(j, "height", 1, 16384, src);
    s.frames = (int)io::json_int(j, "frames", 1, 1 << 20, src);
    s.fps = io::json_number(j, "fps", 0.0, src);
    if (s.fps < 0) throw InputError(src + ": 'fps' must be >= 0 (0: unknown) (is " + io::json_excerpt(j["fps"]) + ")");
    const size_t hw = (size_t)s.width * s.height;
    for (int t = 0; t < s.frames; ++t) {
        const auto path = numbered(root / "frames", t, ".png");
        auto img = io::read_image(path);
        if (img.width != s.width || img.height != s.height || img.channels < 3)
            throw InputError(path + ": expected a " + std::to_string(s.width) + "x" + std::to_string(s.height) + " RGB frame");
        if (img.channels > 3) {
            io::Image rgb = img;
            rgb.channels = 3;
            rgb.data.resize(hw * 3);
            for (size_t k = 0; k < hw; ++k)
                for (int c = 0; c < 3; ++c) rgb.data[3 * k + c] = img.data[k * img.channels + c];
            img = std::move(rgb);
        }
        s.images.push_back(io::to_planar(img));
    }
    const nlohmann::json priors = j.contains("priors") ? j["priors"] : nlohmann::json::object();
    if (!priors.is_object()) throw InputError(src + ": 'priors' must be an object");
    for (const auto& [name, p] : priors.items())
        if (!p.is_object()) throw InputError(src + ": prior '" + name + "' must be an object");
    if (priors.contains("depth")) {
        for (int t = 0; t < s.frames; ++t) {
            const auto path = numbered(root / "depth", t, ".npy");
            auto a = io::read_npy(path);
            if (a.shape != std::vector<size_t>{(size_t)s.height, (size_t)s.width})
                throw InputError(path + ": expected [" + std::to_string(s.height) + "," + std::to_string(s.width) + "], found " +
                                 shape_text(a.shape));
            check_values(a.data, path);
            s.depth.push_back(std::move(a.data));
        }
    }
    if (priors.contains("masks")) {
        // Object ids are 8-bit (label_ids).
        s.objects = (int)io::json_int(priors["masks"], "objects", 0, 255, 0, src + " priors.masks");
        for (int t = 0; t < s.frames && s.objects > 0; ++t) {
            const auto path = numbered(root / "masks", t, ".png");
            auto m = io::read_image(path, true);
            if (m.width != s.width || m.height != s.height || m.channels != 1)
                throw InputError(path + ": expected a single-channel " + std::to_string(s.width) + "x" + std::to_string(s.height) + " mask");
            std::vector<uint8_t> ids(hw, 0);
            for (size_t p = 0; p < hw; ++p) {
                const int id = (int)m.data[p];
                if (id > 0 && id <= s.objects) ids[p] = (uint8_t)id;
            }
            s.label_ids.push_back(std::move(ids));
        }
    }
    if (priors.contains("features")) {
        s.feature_channels = (int)io::json_int(priors["features"], "channels", 1, 256, src + " priors.features");
        if (s.objects + s.feature_channels > kMaxSceneChannels)
            throw InputError(src + ": " + std::to_string(s.objects) + " mask objects and " + std::to_string(s.feature_channels) +
                             " feature channels are more than the " + std::to_string(kMaxSceneChannels) +
                             " attribute channels a model renders");
        for (int t = 0; t < s.frames; ++t) {
            const auto path = numbered(root / "features", t, ".npy");
            auto a = io::read_npy(path);
            if (a.shape.size() != 3 || a.shape[0] < 1 || a.shape[1] < 1 || a.shape[0] > (size_t)s.height ||
                a.shape[1] > (size_t)s.width || a.shape[2] != (size_t)s.feature_channels)
                throw InputError(path + ": expected [h,w," + std::to_string(s.feature_channels) + "] with h <= " +
                                 std::to_string(s.height) + ", w <= " + std::to_string(s.width));
            if (t == 0) s.feature_height = (int)a.shape[0], s.feature_width = (int)a.shape[1];
            if (a.shape[0] != (size_t)s.feature_height || a.shape[1] != (size_t)s.feature_width)
                throw InputError(path + ": the feature maps differ in size from frame to frame");
            check_values(a.data, path);
            const size_t fhw = (size_t)s.feature_width * s.feature_height;
            std::vector<float> planes((size_t)s.feature_channels * fhw);
            for (size_t p = 0; p < fhw; ++p)
                for (int c = 0; c < s.feature_channels; ++c) planes[(size_t)c * fhw + p] = a.data[p * s.feature_channels + c];
            s.features.push_back(std::move(planes));
        }
    }
    if (priors.contains("tracks")) {
        // Row q of a query frame's [T,N,4] array holds its queries (the trainer reads it): q within the clip,
        // the same N >= 1 in every file (a first file of N = 0 once let a later one set N, leaving it short).
        const auto& tp = priors["tracks"];
        const nlohmann::json qs = tp.contains("query_frames") ? tp["query_frames"] : nlohmann::json::array();
        if (!qs.is_array()) throw InputError(src + ": priors.tracks 'query_frames' must be an array of frames");
        for (size_t i = 0; i < qs.size(); ++i) {
            const int q = (int)io::json_int_value(qs[i], 0, s.frames - 1, "priors.tracks 'query_frames' entry " + std::to_string(i), src);
            const auto path = numbered(root / "tracks", q, ".npy", "q");
            auto a = io::read_npy(path);
            if (a.shape.size() != 3 || a.shape[0] != (size_t)s.frames || a.shape[2] != 4)
                throw InputError(path + ": expected [" + std::to_string(s.frames) + ",N,4]");
            if (a.shape[1] < 1) throw InputError(path + ": holds no track points (N = 0)");
            if (s.track_points == 0) s.track_points = (int)a.shape[1];
            if ((int)a.shape[1] != s.track_points) throw InputError(path + ": holds another number of tracks");
            // x, y (pixels), visible (0 or 1), confidence in [0, 1]
            for (size_t i = 0; i < a.data.size(); i += 4) {
                const float* r = &a.data[i];
                const size_t t = i / 4 / (size_t)s.track_points, n = i / 4 % (size_t)s.track_points;
                for (int k = 0; k < 4; ++k)
                    if (!std::isfinite(r[k]))
                        throw InputError(path + ": holds NaN or Inf (track " + std::to_string(n) + " at frame " + std::to_string(t) + ")");
                if (!(std::abs(r[0]) <= kMaxTrackPixels && std::abs(r[1]) <= kMaxTrackPixels && (r[2] == 0.f || r[2] == 1.f) &&
                      r[3] >= 0.f && r[3] <= 1.f))
                    throw InputError(path + ": track " + std::to_string(n) + " at frame " + std::to_string(t) +
                                     " is not x, y (within 1e6 px), visible (0 or 1), confidence (0..1)");
            }
            s.tracks[q] = std::move(a.data);
        }
        // Optional: [objects] arrays of T - 1 entries, each null or [dx, dy] (pixels).
        if (tp.contains("object_registration") && tp["object_registration"].is_object() &&
            tp["object_registration"].contains("motion")) {
            const auto& mo = tp["object_registration"]["motion"];
            const std::string what = "priors.tracks.object_registration 'motion'";
            if (!mo.is_array() || (!mo.empty() && (int)mo.size() != s.objects))
                throw InputError(src + ": " + what + " must be an array of one array per mask object (" + std::to_string(s.objects) + ")");
            for (size_t k = 0; k < mo.size(); ++k) {
                if (!mo[k].is_array() || (int)mo[k].size() != s.frames - 1)
                    throw InputError(src + ": " + what + " entry " + std::to_string(k) + " must hold one entry per frame pair (" +
                                     std::to_string(s.frames - 1) + ")");
                std::vector<std::array<float, 3>> per(s.frames - 1, {0.f, 0.f, 0.f});
                for (size_t t = 0; t < mo[k].size(); ++t) {
                    const auto& e = mo[k][t];
                    if (e.is_null()) continue;
                    if (!e.is_array() || e.size() != 2 || !e[0].is_number() || !e[1].is_number() ||
                        !(std::abs(e[0].get<double>()) <= kMaxTrackPixels) || !(std::abs(e[1].get<double>()) <= kMaxTrackPixels))
                        throw InputError(src + ": " + what + " of object " + std::to_string(k + 1) + " at pair " + std::to_string(t) +
                                         " is not null or [dx, dy] (pixels, within 1e6)");
                    per[t] = {e[0].get<float>(), e[1].get<float>(), 1.f};
                }
                s.object_motion.push_back(std::move(per));
            }
        }
    }
    if (priors.contains("order")) {
        // [P,5] float32: t, x, y behind, x, y in front; whole pixels inside the image, each pixel of a frame in at
        // most one pair (OrderLoss writes both ends' gradients without atomics).
        const auto path = (root / "order" / "pairs.npy").string();
        auto a = io::read_npy(path);
        if (a.shape.size() != 2 || a.shape[1] != 5) throw InputError(path + ": expected [P,5] (t, behind x, y, front x, y)");
        std::vector<std::vector<uint8_t>> used;
        for (size_t i = 0; i < a.shape[0]; ++i) {
            const float* r = &a.data[5 * i];
            const bool whole = std::isfinite(r[0]) && std::isfinite(r[1]) && std::isfinite(r[2]) && std::isfinite(r[3]) &&
                               std::isfinite(r[4]) && r[0] == std::floor(r[0]) && r[1] == std::floor(r[1]) &&
                               r[2] == std::floor(r[2]) && r[3] == std::floor(r[3]) && r[4] == std::floor(r[4]);
            if (!whole || r[0] < 0 || r[0] >= s.frames || r[1] < 0 || r[3] < 0 || r[1] >= s.width || r[3] >= s.width ||
                r[2] < 0 || r[4] < 0 || r[2] >= s.height || r[4] >= s.height)
                throw InputError(path + ": pair " + std::to_string(i) + " is not a frame and two pixels inside the " +
                                 std::to_string(s.frames) + " frames of " + std::to_string(s.width) + "x" + std::to_string(s.height));
            if (used.empty()) used.assign(s.frames, std::vector<uint8_t>());
            auto& u = used[(size_t)r[0]];
            if (u.empty()) u.assign((size_t)s.width * s.height, 0);
            for (int e : {0, 1}) {
                uint8_t& m = u[(size_t)r[2 + 2 * e] * s.width + (size_t)r[1 + 2 * e]];
                if (m) throw InputError(path + ": pair " + std::to_string(i) + " uses a pixel of frame " + std::to_string((int)r[0]) +
                                        " that another pair uses");
                m = 1;
            }
        }
        s.order_pairs = std::move(a.data);
    }
    return s;
}

std::vector<std::vector<uint8_t>> mask_occluders(const Scene& s) {
    const int T = s.frames, W = s.width, H = s.height;
    const size_t hw = (size_t)W * H;
    std::vector<std::vector<uint8_t>> occ((size_t)T, std::vector<uint8_t>(hw, 0));
    if ((int)s.label_ids.size() != T) return occ;
    std::vector<uint8_t> before(hw), after(hw), cand(hw);
    for (int k = 1; k <= s.objects; ++k) {
        // The object's place in each frame: its centroid, and its offset from frame 0 along the pair motions
        // (the registered translation where prep kept one, else the centroid's shift; 0 across frames
        // without the mask).
        std::vector<double> cx((size_t)T, 0), cy((size_t)T, 0), cnt((size_t)T, 0);
        for (int t = 0; t < T; ++t)
            for (size_t p = 0; p < hw; ++p)
                if (s.label_ids[t][p] == k) cx[t] += (double)(p % W), cy[t] += (double)(p / W), cnt[t] += 1;
        for (int t = 0; t < T; ++t)
            if (cnt[t] > 0) cx[t] /= cnt[t], cy[t] /= cnt[t];
        std::vector<double> ox((size_t)T, 0), oy((size_t)T, 0);
        const auto* reg = (size_t)k <= s.object_motion.size() ? &s.object_motion[(size_t)k - 1] : nullptr;
        for (int t = 0; t + 1 < T; ++t) {
            double dx = 0, dy = 0;
            if (reg && (*reg)[(size_t)t][2] > 0.5f) dx = (*reg)[(size_t)t][0], dy = (*reg)[(size_t)t][1];
            else if (cnt[t] > 0 && cnt[t + 1] > 0) dx = cx[t + 1] - cx[t], dy = cy[t + 1] - cy[t];
            ox[t + 1] = ox[t] + dx, oy[t + 1] = oy[t] + dy;
        }
        for (int t = 0; t < T; ++t) {
            if (cnt[t] == 0) continue;
            std::fill(before.begin(), before.end(), 0);
            std::fill(after.begin(), after.end(), 0);
            for (int u = std::max(0, t - kOccluderWindow); u <= std::min(T - 1, t + kOccluderWindow); ++u) {
                if (u == t || cnt[u] == 0) continue;
                auto& votes = u < t ? before : after;
                const double fx = ox[t] - ox[u], fy = oy[t] - oy[u];
                if (!(std::abs(fx) < W && std::abs(fy) < H)) continue;  // moved out of the image (or not finite)
                const int sx = (int)std::lround(fx), sy = (int)std::lround(fy);
                for (size_t p = 0; p < hw; ++p) {
                    if (s.label_ids[u][p] != k) continue;
                    const int x = (int)(p % W) + sx, y = (int)(p / W) + sy;
                    if (x >= 0 && y >= 0 && x < W && y < H) votes[(size_t)y * W + x] += 1;
                }
            }
            const auto& ids = s.label_ids[t];
            for (int y = 0; y < H; ++y)
                for (int x = 0; x < W; ++x) {
                    const size_t p = (size_t)y * W + x;
                    bool ok = ids[p] == 0 && before[p] >= kOccluderVotes && after[p] >= kOccluderVotes;
                    for (int dy = -1; ok && dy <= 1; ++dy)
                        for (int dx = -1; ok && dx <= 1; ++dx) {
                            const int xx = x + dx, yy = y + dy;
                            if (xx >= 0 && yy >= 0 && xx < W && yy < H && ids[(size_t)yy * W + xx] == k) ok = false;
                        }
                    cand[p] = ok ? 1 : 0;
                }
            // Pieces (4-connected) of at least kOccluderMinArea pixels.
            cv::Mat labels, stats, centroids;
            const cv::Mat cm(H, W, CV_8U, cand.data());
            cv::connectedComponentsWithStats(cm, labels, stats, centroids, 4, CV_32S);
            for (int y = 0; y < H; ++y)
                for (int x = 0; x < W; ++x) {
                    const int c = labels.at<int>(y, x);
                    if (c > 0 && stats.at<int>(c, cv::CC_STAT_AREA) >= kOccluderMinArea) occ[(size_t)t][(size_t)y * W + x] = 1;
                }
        }
    }
    return occ;
}

bool layered_depth_from_masks(Scene& s, bool occluders) {
    if (s.has_depth() || s.objects == 0) return false;
    const size_t hw = (size_t)s.width * s.height;
    const auto occ = occluders ? mask_occluders(s) : std::vector<std::vector<uint8_t>>{};
    s.depth.assign(s.frames, std::vector<float>(hw, kLayerBackground));
    for (int t = 0; t < s.frames; ++t)
        for (size_t p = 0; p < hw; ++p) {
            if (s.label_ids[t][p] > 0) s.depth[t][p] = kLayerObject;
            else if (!occ.empty() && occ[(size_t)t][p]) s.depth[t][p] = kLayerOccluder;
        }
    s.depth_source = "masks";
    return true;
}

}  // namespace vgr
