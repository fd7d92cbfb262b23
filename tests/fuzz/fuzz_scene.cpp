// Owns: the libFuzzer target of the scene-folder reader (load_scene and layered_depth_from_masks in
// src/train/scene.cpp, layered_depth_from_occlusions in src/train/occlusion_depth.cpp): a bundle (fuzz_files.hpp) becomes scene.json plus the prior arrays it names
// (depth/, features/, tracks/ .npy files); the frames and masks PNGs are synthesised at the size scene.json
// declares (up to 48x48, 6 frames) so that the fuzzer reaches the priors. The reader either refuses the
// folder with an InputError or returns a scene whose arrays the trainer can index as scene.hpp describes.
#include <cstdint>
#include <cstdio>
#include <map>
#include <tuple>
#include <string>
#include <utility>
#include <vector>

#include <nlohmann/json.hpp>

#include "fuzz_files.hpp"
#include "io/atomic_file.hpp"
#include "io/image_io.hpp"
#include "train/occlusion_depth.hpp"
#include "train/scene.hpp"

using namespace vgr;

namespace {

// PNG bytes of a w x h image with `channels` channels (a frame: a gradient; a mask: ids 0..6, some above
// the scene's object count), made once per size.
const std::string& png(int w, int h, int channels) {
    static std::map<std::tuple<int, int, int>, std::string> made;
    auto& bytes = made[{w, h, channels}];
    if (bytes.empty()) {
        std::vector<uint8_t> px((size_t)w * h * channels);
        for (int y = 0; y < h; ++y)
            for (int x = 0; x < w; ++x)
                for (int c = 0; c < channels; ++c)
                    px[((size_t)y * w + x) * channels + c] =
                        channels == 1 ? (uint8_t)((x + 2 * y) % 7) : (uint8_t)(40 * c + 5 * x + 3 * y);
        const auto f = fuzz::fs::temp_directory_path() / ("vgr-fuzz-png-" + std::to_string(::getpid()) + ".png");
        io::write_png_u8(f.string(), w, h, channels, px.data());
        bytes = io::read_file(f.string());
        fuzz::fs::remove(f);
    }
    return bytes;
}

int small_int(const nlohmann::json& j, const char* key, int hi) {
    if (!j.is_object() || !j.contains(key) || !j[key].is_number_integer()) return 0;
    const auto v = j[key].get<long long>();
    return v >= 1 && v <= hi ? (int)v : 0;
}

// The frames (and masks, when scene.json has a masks prior) at the declared size, when it is small.
void synthesise_images(const std::string& manifest, const fuzz::fs::path& dir) {
    const auto j = nlohmann::json::parse(manifest, nullptr, false);
    const int w = small_int(j, "width", 48), h = small_int(j, "height", 48), t = small_int(j, "frames", 6);
    if (!w || !h || !t) return;
    const bool masks = j.contains("priors") && j["priors"].is_object() && j["priors"].contains("masks");
    char name[32];
    for (int i = 0; i < t; ++i) {
        std::snprintf(name, sizeof name, "%05d.png", i);
        fuzz::put_file(dir / "frames" / name, png(w, h, 3));
        if (masks) fuzz::put_file(dir / "masks" / name, png(w, h, 1));
    }
}

}  // namespace

extern "C" int LLVMFuzzerTestOneInput(const uint8_t* data, size_t size) {
    const fuzz::Bundle b = fuzz::split_bundle(data, size);
    const auto& dir = fuzz::scratch();
    synthesise_images(b.manifest, dir);
    fuzz::write_bundle(b, dir, "scene.json");
    Scene s;
    if (!fuzz::refuses_cleanly([&] { s = load_scene(dir.string()); })) return 0;
    VGR_FUZZ_REQUIRE(s.width >= 1 && s.height >= 1 && s.frames >= 1, "a size and frames");
    const size_t hw = (size_t)s.width * s.height, T = (size_t)s.frames;
    VGR_FUZZ_REQUIRE(s.images.size() == T, "one image per frame");
    for (const auto& im : s.images) VGR_FUZZ_REQUIRE(im.size() == 3 * hw, "[3,H,W] frames");
    VGR_FUZZ_REQUIRE(s.depth.empty() || s.depth.size() == T, "depth for every frame or none");
    for (const auto& d : s.depth) VGR_FUZZ_REQUIRE(d.size() == hw, "[H,W] depth");
    VGR_FUZZ_REQUIRE(s.objects >= 0 && s.objects <= 255, "0..255 objects (8-bit ids)");
    VGR_FUZZ_REQUIRE(s.objects == 0 ? s.label_ids.empty() : s.label_ids.size() == T, "masks for every frame");
    for (const auto& ids : s.label_ids) {
        VGR_FUZZ_REQUIRE(ids.size() == hw, "[H,W] ids");
        for (uint8_t id : ids) VGR_FUZZ_REQUIRE(id <= s.objects, "ids within the objects");
    }
    VGR_FUZZ_REQUIRE(s.feature_channels >= 0, "feature channels >= 0");
    if (!s.features.empty()) {
        VGR_FUZZ_REQUIRE(s.features.size() == T, "features for every frame");
        VGR_FUZZ_REQUIRE(s.feature_channels >= 1, "feature maps with channels");
        VGR_FUZZ_REQUIRE(s.feature_width >= 1 && s.feature_width <= s.width && s.feature_height >= 1 &&
                             s.feature_height <= s.height,
                         "feature maps no larger than the frames");
        for (const auto& f : s.features)
            VGR_FUZZ_REQUIRE(f.size() == (size_t)s.feature_channels * s.feature_width * s.feature_height,
                             "[D,fh,fw] features");
    }
    VGR_FUZZ_REQUIRE(s.tracks.empty() || s.track_points >= 1, "track priors hold points");
    for (const auto& [q, tr] : s.tracks) {
        VGR_FUZZ_REQUIRE(q >= 0 && q < s.frames, "query frames within the clip");
        VGR_FUZZ_REQUIRE(tr.size() == T * (size_t)s.track_points * 4, "[T,N,4] tracks");
    }
    const bool had_depth = s.has_depth();
    if (layered_depth_from_masks(s, true)) {  // with the occluders (the masks moved by object_motion)
        VGR_FUZZ_REQUIRE(!had_depth && s.depth.size() == T, "a layered depth for every frame");
        for (const auto& d : s.depth) VGR_FUZZ_REQUIRE(d.size() == hw, "[H,W] layered depth");
    } else if (layered_depth_from_occlusions(s)) {  // neither depth nor masks: the tracks' occlusions
        VGR_FUZZ_REQUIRE(!had_depth && s.objects == 0 && s.depth.size() == T, "an occlusion depth for every frame");
        for (const auto& d : s.depth) {
            VGR_FUZZ_REQUIRE(d.size() == hw, "[H,W] occlusion depth");
            for (float v : d) VGR_FUZZ_REQUIRE(v >= kLayerObject && v <= kLayerBackground, "occlusion depth within its levels");
        }
    }
    return 0;
}
