// Owns: the seed corpus of the fuzz targets (tests/fuzz/corpus/<target>/), written with the library's own
// writers (npy_bytes, write_npz, save_model, TrainConfig::to_json) so that the seeds are the files vgr
// really writes, plus a few near-valid variants. Run it again when a format changes:
//   build-fuzz/tests/fuzz/fuzz_make_corpus tests/fuzz/corpus
#include <zlib.h>

#include <cstdio>
#include <cstring>
#include <limits>
#include <filesystem>
#include <random>
#include <sstream>
#include <string>
#include <vector>

#include <nlohmann/json.hpp>

#include "fuzz_files.hpp"
#include "io/atomic_file.hpp"
#include "io/checksum.hpp"
#include "io/npy.hpp"
#include "io/npz.hpp"
#include "model/model.hpp"
#include "train/config.hpp"

using namespace vgr;
namespace fs = std::filesystem;
using nlohmann::json;

namespace {

fs::path root;

void seed(const std::string& target, const std::string& name, const std::string& bytes) {
    fuzz::put_file(root / target / name, bytes);
}

std::string f32(const std::vector<size_t>& shape, const std::vector<float>& v) {
    return io::npy_bytes("<f4", shape, v.data(), v.size() * 4);
}

std::vector<float> ramp(size_t n, float from, float step) {
    std::vector<float> v(n);
    for (size_t i = 0; i < n; ++i) v[i] = from + step * (float)i;
    return v;
}

void le16(std::string& b, uint32_t v) { b += (char)(v & 0xff), b += (char)((v >> 8) & 0xff); }
void le32(std::string& b, uint32_t v) { le16(b, v & 0xffff), le16(b, v >> 16); }

// --- npy ------------------------------------------------------------------------------------------------
void npy_seeds() {
    seed("npy", "f4-2x3.npy", f32({2, 3}, ramp(6, -1.f, 0.5f)));
    const uint8_t u8[4] = {0, 1, 254, 255};
    seed("npy", "u1-4.npy", io::npy_bytes("|u1", {4}, u8, 4));
    const uint8_t b1[4] = {0, 1, 1, 0};
    seed("npy", "b1-2x2.npy", io::npy_bytes("|b1", {2, 2}, b1, 4));
    const int32_t i4[3] = {-7, 0, 1 << 30};
    seed("npy", "i4-3.npy", io::npy_bytes("<i4", {3}, i4, sizeof i4));
    const double f8[4] = {0.25, -1e300, 3.5, 1e-310};
    seed("npy", "f8-1x2x2.npy", io::npy_bytes("<f8", {1, 2, 2}, f8, sizeof f8));
    const uint16_t f2[4] = {0x3c00, 0x8001, 0x7c00, 0x7e00};  // 1, the smallest negative subnormal, inf, NaN
    seed("npy", "f2-4.npy", io::npy_bytes("<f2", {4}, f2, sizeof f2));
    const int64_t i8[2] = {-(int64_t(1) << 62), 5};
    seed("npy", "i8-2.npy", io::npy_bytes("<i8", {2}, i8, sizeof i8));
    const float one = 1.f;
    seed("npy", "scalar.npy", io::npy_bytes("<f4", {}, &one, 4));
    seed("npy", "empty-0x3.npy", io::npy_bytes("<f4", {0, 3}, nullptr, 0));
    // Format 2.0: a 4-byte header length.
    std::string header = "{'descr': '<f4', 'fortran_order': False, 'shape': (3,), }";
    header += std::string((64 - (12 + header.size() + 1) % 64) % 64, ' ') + "\n";
    std::string v2("\x93NUMPY\x02\x00", 8);
    le32(v2, (uint32_t)header.size());
    const float three[3] = {1, 2, 3};
    v2 += header + std::string(reinterpret_cast<const char*>(three), sizeof three);
    seed("npy", "f4-v2.npy", v2);
    // Near-valid: refused.
    const float be[2] = {1, 2};
    seed("npy", "big-endian.npy", io::npy_bytes(">f4", {2}, be, sizeof be));
    std::string fortran = f32({2, 2}, {1, 2, 3, 4});
    fortran.replace(fortran.find("False"), 5, "True ");
    seed("npy", "fortran.npy", fortran);
    const std::string whole = f32({4, 4}, ramp(16, 0, 1));
    seed("npy", "truncated.npy", whole.substr(0, whole.size() - 5));
}

// --- npz ------------------------------------------------------------------------------------------------

// A zip of one deflated member, as numpy.savez_compressed writes it.
std::string deflated_zip(const std::string& name, const std::string& bytes) {
    z_stream z{};
    deflateInit2(&z, 9, Z_DEFLATED, -15, 8, Z_DEFAULT_STRATEGY);
    std::string packed(deflateBound(&z, bytes.size()), '\0');
    z.next_in = reinterpret_cast<Bytef*>(const_cast<char*>(bytes.data()));
    z.avail_in = (uInt)bytes.size();
    z.next_out = reinterpret_cast<Bytef*>(packed.data());
    z.avail_out = (uInt)packed.size();
    deflate(&z, Z_FINISH);
    packed.resize(z.total_out);
    deflateEnd(&z);
    const uint32_t crc = io::crc32_of(bytes);
    std::string zip, central;
    auto common = [&](std::string& b) {
        le16(b, 20), le16(b, 0), le16(b, 8), le16(b, 0), le16(b, 0x21);
        le32(b, crc), le32(b, (uint32_t)packed.size()), le32(b, (uint32_t)bytes.size()), le16(b, (uint32_t)name.size());
    };
    le32(zip, 0x04034b50);
    common(zip);
    le16(zip, 0);
    zip += name + packed;
    le32(central, 0x02014b50);
    le16(central, 20);
    common(central);
    le16(central, 0), le16(central, 0), le16(central, 0), le16(central, 0), le32(central, 0), le32(central, 0);
    central += name;
    const uint32_t cd_at = (uint32_t)zip.size();
    zip += central;
    le32(zip, 0x06054b50), le16(zip, 0), le16(zip, 0), le16(zip, 1), le16(zip, 1);
    le32(zip, (uint32_t)central.size()), le32(zip, cd_at), le16(zip, 0);
    return zip;
}

void npz_seeds() {
    const fs::path tmp = root / ".tmp.npz";
    io::write_npz(tmp.string(), {{"query_points", {2, 3}, {0, 4, 5, 2, 1, 1}},
                                 {"tracks", {2, 3, 2}, ramp(12, 0, 0.5f)},
                                 {"occluded", {2, 3}, {0, 1, 0, 0, 0, 1}, "b1"},
                                 {"size", {2}, {8, 6}, "i4"}});
    seed("npz", "tracks.npz", io::read_file(tmp.string()));
    io::write_npz(tmp.string(), {{"query_points", {1, 3}, {0, 1, 2}}});
    seed("npz", "queries.npz", io::read_file(tmp.string()));
    fs::remove(tmp);
    seed("npz", "deflated.npz", deflated_zip("tracks.npy", f32({2, 2, 2}, ramp(8, 1, 1))));
}

// --- model ----------------------------------------------------------------------------------------------
HostModel small_model(int frames) {
    HostModel m;
    m.config.width = 8, m.config.height = 6, m.config.frames = frames;
    m.config.P = 1, m.config.L = 1, m.config.labels = 1, m.config.features = 1;
    m.config.background[1] = 0.5f;
    m.resize(2);
    for (const auto& g : param_groups(m.config)) {
        auto& v = group_vector(m, g.group);
        v = ramp(v.size(), -0.5f, 0.125f);
    }
    m.quats[0] = 1, m.quats[4] = 1;
    return m;
}

// The model folder `dir` as a bundle (model.json first, then each array).
fuzz::Bundle model_bundle(const fs::path& dir, const std::string& prefix = "") {
    fuzz::Bundle b;
    b.manifest = io::read_file((dir / "model.json").string());
    for (const auto& g : param_groups(small_model(3).config)) {
        const std::string f = std::string(g.name) + ".npy";
        b.files.emplace_back(prefix + f, io::read_file((dir / f).string()));
    }
    return b;
}

void model_seeds() {
    const fs::path dir = root / ".tmp-model";
    const json fit = {{"init", "random"}, {"scene", "scene"}};
    save_model(dir.string(), small_model(3), &fit);
    const fuzz::Bundle v2 = model_bundle(dir);
    seed("model", "v2.bundle", fuzz::join_bundle(v2));
    // Version 1: no checksums.
    fuzz::Bundle v1 = v2;
    json j = json::parse(v1.manifest);
    j["version"] = 1;
    j.erase("arrays");
    j.erase("fit");
    v1.manifest = j.dump();
    seed("model", "v1.bundle", fuzz::join_bundle(v1));
    // Integers written as floats (accepted when whole): the fuzzer reaches the float conversions from here.
    fuzz::Bundle floats = v1;
    j = json::parse(v1.manifest);
    j["width"] = 8.0, j["frames"] = 3.0, j["gaussians"] = 2.0, j["background_depth"] = 1.5;
    floats.manifest = j.dump();
    seed("model", "v1-floats.bundle", fuzz::join_bundle(floats));
    // No Gaussians, one frame.
    HostModel none = small_model(1);
    none.resize(0);
    save_model(dir.string(), none);
    seed("model", "empty.bundle", fuzz::join_bundle(model_bundle(dir)));
    // Near-valid: a damaged array (checksum), a NaN in a version-1 folder.
    fuzz::Bundle damaged = v2;
    damaged.files[4].second.back() ^= 0x40;
    seed("model", "damaged.bundle", fuzz::join_bundle(damaged));
    fuzz::Bundle nan = v1;
    const float q = std::numeric_limits<float>::quiet_NaN();
    std::memcpy(nan.files[2].second.data() + nan.files[2].second.size() - 4, &q, 4);
    seed("model", "nan-v1.bundle", fuzz::join_bundle(nan));
    fs::remove_all(dir);
}

// --- checkpoint -----------------------------------------------------------------------------------------
// A checkpoint of the 8x6, 3-frame scene fuzz_checkpoint.cpp resumes against.
fuzz::Bundle checkpoint_bundle(bool arap, const std::vector<int>& order) {
    const fs::path dir = root / ".tmp-ckpt";
    save_model((dir / "model").string(), small_model(3), nullptr);
    fuzz::Bundle b = model_bundle(dir / "model", "model/");
    b.files.insert(b.files.begin(), {"model/model.json", io::read_file((dir / "model" / "model.json").string())});
    fs::remove_all(dir);
    TrainConfig cfg;
    cfg.P = 1, cfg.L = 1, cfg.iters = 50, cfg.init_gaussians = 2, cfg.max_gaussians = 100;
    std::mt19937 rng(7);
    for (int i = 0; i < 5; ++i) (void)rng();
    std::stringstream rs;
    rs << rng;
    json files = json::object();
    files["model/model.json"] = io::crc32_hex(io::crc32_of(b.files[0].second));
    for (const auto& g : param_groups(small_model(3).config))
        for (const char* mv : {"adam_m_", "adam_v_"}) files[std::string(mv) + g.name + ".npy"] = "00000000";
    files["densify_accum.npy"] = "00000000";
    files["densify_denom.npy"] = "00000000";
    json s = {{"format", "vgr-checkpoint"}, {"version", 2}, {"step", 40}, {"rng", rs.str()}, {"order", order},
              {"gaussians", 2}, {"config", cfg.to_json()}, {"init", "random"}, {"seconds", 1.5},
              {"scene", {{"width", 8}, {"height", 6}, {"frames", 3}, {"scene_json_crc32", "00000000"}}},
              {"files", files}};
    if (arap) s["arap"] = {{"nodes", {0, 1}}, {"neighbours", {1, 0, 0, 0, 0, 0, 1, 1, 1, 1}}};
    b.manifest = s.dump(1);
    return b;
}

void checkpoint_seeds() {
    seed("checkpoint", "arap.bundle", fuzz::join_bundle(checkpoint_bundle(true, {2, 0, 1})));
    seed("checkpoint", "no-order.bundle", fuzz::join_bundle(checkpoint_bundle(false, {})));
    // Near-valid: an older format, and a frame order that is no permutation.
    fuzz::Bundle old = checkpoint_bundle(false, {0, 1, 2});
    json s = json::parse(old.manifest);
    s.erase("format");
    s["version"] = 1;
    old.manifest = s.dump();
    seed("checkpoint", "version1.bundle", fuzz::join_bundle(old));
    fuzz::Bundle floats = checkpoint_bundle(false, {2, 1, 0});
    s = json::parse(floats.manifest);
    s["step"] = 40.0, s["gaussians"] = 2.0, s["config"]["iters"] = 50.0, s["scene"]["frames"] = 3.0;
    floats.manifest = s.dump();
    seed("checkpoint", "floats.bundle", fuzz::join_bundle(floats));
    fuzz::Bundle bad = checkpoint_bundle(false, {0, 0, 1});
    seed("checkpoint", "bad-order.bundle", fuzz::join_bundle(bad));
}

// --- scene ----------------------------------------------------------------------------------------------
json scene_json(const json& priors) {
    return {{"format", "vgr-scene"}, {"version", 1}, {"width", 8}, {"height", 6}, {"frames", 3}, {"fps", 10.0},
            {"source", {{"path", "clip"}, {"kind", "images"}, {"width", 8}, {"height", 6}, {"frames", 3},
                        {"selection", {0, 1, 2}}}},
            {"priors", priors}, {"prep_seconds", 0.5}};
}

void scene_seeds() {
    seed("scene", "plain.bundle", scene_json(json::object()).dump(2));
    fuzz::Bundle b;
    const json priors = {
        {"depth", {{"path", "depth"}, {"format", "npy"}, {"source", "marigold"}}},
        {"masks", {{"path", "masks"}, {"format", "png"}, {"source", "masks"}, {"objects", 3}}},
        {"features", {{"path", "features"}, {"format", "npy"}, {"source", "dino"}, {"channels", 2}, {"width", 4}, {"height", 3}}},
        {"tracks", {{"path", "tracks"}, {"format", "npy"}, {"source", "computed"}, {"kind", "computed"},
                    {"query_frames", {0, 2}}, {"points", 5}}}};
    b.manifest = scene_json(priors).dump(2);
    char name[40];
    for (int t = 0; t < 3; ++t) {
        std::snprintf(name, sizeof name, "depth/%05d.npy", t);
        b.files.emplace_back(name, f32({6, 8}, ramp(48, 1.f + t, 0.01f)));
        std::snprintf(name, sizeof name, "features/%05d.npy", t);
        b.files.emplace_back(name, f32({3, 4, 2}, ramp(24, -1.f, 0.1f)));
    }
    for (int q : {0, 2}) {
        std::vector<float> tr(3 * 5 * 4);
        for (size_t i = 0; i < tr.size(); ++i) tr[i] = i % 4 == 2 ? 1.f : i % 4 == 3 ? 0.9f : (float)(i % 7);
        std::snprintf(name, sizeof name, "tracks/q%05d.npy", q);
        b.files.emplace_back(name, f32({3, 5, 4}, tr));
    }
    seed("scene", "priors.bundle", fuzz::join_bundle(b));
    // Near-valid: a query frame past the clip, track files of differing point counts.
    fuzz::Bundle late = b;
    json j = json::parse(late.manifest);
    j["priors"]["tracks"]["query_frames"] = {0, 5};
    late.manifest = j.dump(2);
    late.files.back().first = "tracks/q00005.npy";
    seed("scene", "late-query.bundle", fuzz::join_bundle(late));
    fuzz::Bundle uneven = b;
    uneven.files.back().second = f32({3, 0, 4}, {});
    j = json::parse(uneven.manifest);
    j["priors"]["tracks"]["query_frames"] = {2, 0};
    uneven.manifest = j.dump(2);
    seed("scene", "uneven-tracks.bundle", fuzz::join_bundle(uneven));
}

}  // namespace

int main(int argc, char** argv) {
    root = argc > 1 ? argv[1] : "tests/fuzz/corpus";
    for (const char* t : {"npy", "npz", "model", "checkpoint", "scene"}) {
        fs::remove_all(root / t);
        fs::create_directories(root / t);
    }
    npy_seeds();
    npz_seeds();
    model_seeds();
    checkpoint_seeds();
    scene_seeds();
    std::printf("fuzz_make_corpus: wrote %s\n", root.c_str());
    return 0;
}
