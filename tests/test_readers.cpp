// Owns: regression tests of the file readers for what fuzzing them found (tests/fuzz, docs/reliability.md):
// every case is an input that once crashed a reader, made it allocate without bound, read out of bounds,
// threw something other than InputError or returned data its callers index out of range; each is now
// refused with one InputError line naming the file and what is wrong.
#include <cmath>
#include <cstdint>
#include <cstdio>
#include <filesystem>
#include <fstream>
#include <functional>
#include <string>
#include <vector>

#include <nlohmann/json.hpp>

#include "doctest/doctest.h"
#include "host/errors.hpp"
#include "io/atomic_file.hpp"
#include "io/image_io.hpp"
#include "io/npy.hpp"
#include "io/npz.hpp"
#include "model/model.hpp"
#include "scratch_dir.hpp"
#include "train/checkpoint.hpp"
#include "train/config.hpp"
#include "train/scene.hpp"

using namespace vgr;
namespace fs = std::filesystem;
using nlohmann::json;

namespace {

// An InputError (not another exception, not success) of one line holding every needle.
void expect_refused(const std::function<void()>& f, const std::vector<std::string>& needles) {
    try {
        f();
        FAIL_CHECK("expected an InputError holding " << needles.front());
    } catch (const InputError& e) {
        const std::string msg = e.what();
        INFO("message: " << msg);
        for (const auto& n : needles) CHECK(msg.find(n) != std::string::npos);
        CHECK(msg.find('\n') == std::string::npos);
    } catch (const std::exception& e) {
        FAIL_CHECK("expected an InputError, got: " << std::string(e.what()));
    }
}

void put_bytes(const fs::path& f, const std::string& b) {
    std::ofstream out(f, std::ios::binary | std::ios::trunc);
    out.write(b.data(), (std::streamsize)b.size());
}
void put_u16(std::string& b, size_t at, uint16_t v) { b[at] = (char)(v & 0xff), b[at + 1] = (char)(v >> 8); }
void put_u32(std::string& b, size_t at, uint32_t v) { put_u16(b, at, (uint16_t)(v & 0xffff)), put_u16(b, at + 2, (uint16_t)(v >> 16)); }

json read_json(const fs::path& f) { return json::parse(io::read_file(f.string())); }
void write_json(const fs::path& f, const json& j) { std::ofstream(f, std::ios::trunc) << j.dump(); }

HostModel small_model() {
    HostModel m;
    m.config.width = 8, m.config.height = 6, m.config.frames = 3;
    m.config.P = 1, m.config.L = 1, m.config.labels = 1;
    m.resize(2);
    for (const auto& g : param_groups(m.config)) {
        auto& v = group_vector(m, g.group);
        for (size_t i = 0; i < v.size(); ++i) v[i] = 0.1f * (float)i;
    }
    return m;
}

}  // namespace

TEST_CASE("readers: model.json with a field of the wrong type or out of range is refused naming the field") {
    const fs::path d = test::scratch_dir("readers-model");
    save_model(d.string(), small_model());
    const json good = read_json(d / "model.json");
    REQUIRE(load_model(d.string()).count == 2);
    auto with = [&](const std::function<void(json&)>& edit, const std::vector<std::string>& needles) {
        json j = good;
        edit(j);
        write_json(d / "model.json", j);
        expect_refused([&] { (void)load_model(d.string()); }, needles);
    };
    // A format of another type threw nlohmann's type_error out of the reader.
    with([](json& j) { j["format"] = 3; }, {"model.json", "not a vgr model"});
    // A float too large for an int: an undefined conversion inside get<int>().
    with([](json& j) { j["width"] = 1e300; }, {"model.json", "'width'", "1..16384"});
    with([](json& j) { j["frames"] = -4; }, {"'frames'"});
    with([](json& j) { j["gaussians"] = -1; }, {"'gaussians'"});
    with([](json& j) { j["gaussians"] = "2"; }, {"'gaussians'"});
    // Trajectory degrees and channels the engine and trajectory_basis refuse or overflow on (P + 2L in int).
    with([](json& j) { j["P"] = 2000000000; }, {"'P'", "0..64"});
    with([](json& j) { j["L"] = 32; }, {"P + 2L"});
    with([](json& j) { j["L_rot"] = 2; }, {"'L_rot'", "0..1"});
    // rot_coefs hold P + 2 L_rot basis values a Gaussian: the small model's 3 are not L_rot 0's 1.
    with([](json& j) { j["L_rot"] = 0; }, {"rot_coefs.npy", "expected [2,4]"});
    with([](json& j) { j["labels"] = -3; }, {"'labels'"});
    with([](json& j) { j["labels"] = 200, j["features"] = 100; }, {"labels + features"});
    with([](json& j) { j["background"] = {0, 0}; }, {"'background'"});
    with([](json& j) { j["background"] = {0, "x", 0}; }, {"'background'"});
    with([](json& j) { j["background_depth"] = 1e300; }, {"'background_depth'"});
    write_json(d / "model.json", good);
    CHECK(load_model(d.string()).count == 2);
    CHECK(load_model(d.string()).config.rot_terms() == 1);
    {  // a model from before L_rot: the rotation had L terms
        json j = good;
        j.erase("L_rot");
        write_json(d / "model.json", j);
        CHECK(load_model(d.string()).config.rot_terms() == 1);
    }
    {  // a model with L_rot 0 saves and reads back with its shorter rotation rows
        HostModel m = small_model();
        m.config.Lr = 0;
        m.resize(2);
        save_model(d.string(), m);
        CHECK(read_json(d / "model.json")["L_rot"] == 0);
        const HostModel back = load_model(d.string());
        CHECK(back.config.rot_terms() == 0);
        CHECK(back.rot_coefs.size() == 2 * 4);
    }
    fs::remove_all(d);
}

TEST_CASE("readers: an npz member stating more bytes than its deflate data can hold is refused before allocating them") {
    const fs::path d = test::scratch_dir("readers-npz");
    const fs::path f = d / "a.npz";
    io::write_npz(f.string(), {{"tracks", {2, 2}, {1, 2, 3, 4}}});
    std::string b = io::read_file(f.string());
    // The member as deflated and 4 GB uncompressed in the central directory (which the reader follows): the
    // reader allocated the stated size before inflating, so a 300-byte file took 4 GB (fuzz_npz).
    const size_t cd = b.find("PK\x01\x02");
    REQUIRE(cd != std::string::npos);
    put_u16(b, cd + 10, 8);
    put_u32(b, cd + 24, 0xF0000000u);
    put_bytes(f, b);
    expect_refused([&] { (void)io::read_npz(f.string()); }, {"a.npz", "member 'tracks.npy'", "4026531840 bytes", "corrupt"});
    fs::remove_all(d);
}

namespace {

// A scene folder of `frames` w x h frames (scene.json as given, priors' files added by the caller).
void write_scene(const fs::path& d, const json& manifest, int w = 8, int h = 6, int frames = 3) {
    fs::create_directories(d / "frames");
    std::vector<uint8_t> px((size_t)w * h * 3, 100);
    char name[32];
    for (int t = 0; t < frames; ++t) {
        std::snprintf(name, sizeof name, "%05d.png", t);
        io::write_png_u8((d / "frames" / name).string(), w, h, 3, px.data());
    }
    write_json(d / "scene.json", manifest);
}

json scene_manifest(const json& priors = json::object()) {
    return {{"format", "vgr-scene"}, {"version", 1}, {"width", 8}, {"height", 6}, {"frames", 3}, {"fps", 10.0},
            {"priors", priors}};
}

void write_tracks(const fs::path& d, int q, size_t points, int frames = 3) {
    fs::create_directories(d / "tracks");
    std::vector<float> v((size_t)frames * points * 4, 1.0f);
    char name[32];
    std::snprintf(name, sizeof name, "q%05d.npy", q);
    io::write_npy((d / "tracks" / name).string(), {(size_t)frames, points, 4}, v.data());
}

}  // namespace

TEST_CASE("readers: scene.json with a field of the wrong type or out of range is refused naming the field") {
    const fs::path d = test::scratch_dir("readers-scene");
    write_scene(d, scene_manifest());
    REQUIRE(load_scene(d.string()).frames == 3);
    auto with = [&](const json& manifest, const std::vector<std::string>& needles) {
        write_json(d / "scene.json", manifest);
        expect_refused([&] { (void)load_scene(d.string()); }, needles);
    };
    json m = scene_manifest();
    m["width"] = 1e300;  // an undefined float-to-int conversion inside get<int>()
    with(m, {"scene.json", "'width'", "1..16384"});
    m = scene_manifest();
    m["frames"] = "3";
    with(m, {"'frames'"});
    m = scene_manifest();
    m["fps"] = "fast";  // threw nlohmann's type_error
    with(m, {"'fps'"});
    with(scene_manifest(json::array()), {"'priors'"});
    // A prior that is no object threw type_error from value().
    with(scene_manifest({{"masks", 3}}), {"prior 'masks'"});
    // A negative object count left label_ids empty with objects != 0: layered_depth_from_masks indexed them.
    with(scene_manifest({{"masks", {{"objects", -2}}}}), {"'objects'", "0..255"});
    with(scene_manifest({{"masks", {{"objects", 300}}}}), {"'objects'", "0..255"});
    with(scene_manifest({{"features", {{"channels", 0}}}}), {"'channels'"});
    write_tracks(d, 0, 5);
    with(scene_manifest({{"tracks", {{"query_frames", "0"}}}}), {"'query_frames'"});
    with(scene_manifest({{"tracks", {{"query_frames", {0, 1.5}}}}}), {"'query_frames' entry 1"});
    // A query frame past the clip was read when its file existed: the trainer then read row q of a [T,N,4]
    // array with q >= T (init.cpp), out of bounds.
    write_tracks(d, 5, 5);
    with(scene_manifest({{"tracks", {{"query_frames", {0, 5}}}}}), {"'query_frames' entry 1", "0..2"});
    with(scene_manifest({{"tracks", {{"query_frames", {-1}}}}}), {"'query_frames' entry 0"});
    write_json(d / "scene.json", scene_manifest({{"tracks", {{"query_frames", {0}}}}}));
    CHECK(load_scene(d.string()).track_points == 5);
    fs::remove_all(d);
}

TEST_CASE("readers: scene track files without points, or with differing point counts, are refused") {
    const fs::path d = test::scratch_dir("readers-tracks");
    write_scene(d, scene_manifest());
    // q2 holds no points, q0 five: the first file read left N unset, the second set it to 5, and the scene
    // came back with tracks[2] empty although the trainer reads T x 5 x 4 values from it.
    write_tracks(d, 2, 0);
    write_tracks(d, 0, 5);
    write_json(d / "scene.json", scene_manifest({{"tracks", {{"query_frames", {2, 0}}}}}));
    expect_refused([&] { (void)load_scene(d.string()); }, {"q00002.npy", "no track points"});
    write_json(d / "scene.json", scene_manifest({{"tracks", {{"query_frames", {0, 2}}}}}));
    expect_refused([&] { (void)load_scene(d.string()); }, {"q00002.npy"});
    write_tracks(d, 2, 4);
    expect_refused([&] { (void)load_scene(d.string()); }, {"q00002.npy", "another number of tracks"});
    write_tracks(d, 2, 5);
    const Scene s = load_scene(d.string());
    CHECK(s.track_points == 5);
    CHECK(s.tracks.at(2).size() == 3 * 5 * 4);
    fs::remove_all(d);
}

namespace {

// A state.json as write_checkpoint makes it (docs/formats.md), for the parsing checks.
json checkpoint_state() {
    TrainConfig cfg;
    return {{"format", "vgr-checkpoint"}, {"version", kCheckpointVersion}, {"step", 40}, {"rng", "1 2 3"},
            {"order", {2, 0, 1}}, {"gaussians", 2}, {"config", cfg.to_json()}, {"init", "random"}, {"seconds", 1.5},
            {"scene", {{"width", 8}, {"height", 6}, {"frames", 3}, {"scene_json_crc32", "00000000"}}},
            {"files", {{"model/model.json", "00000000"}}},
            {"arap", {{"nodes", {0, 1}}, {"neighbours", {1, 0}}}}};
}

}  // namespace

TEST_CASE("readers: checkpoint state.json numbers of the wrong type or out of range are refused naming the field") {
    const fs::path d = test::scratch_dir("readers-state");
    write_json(d / "state.json", checkpoint_state());
    REQUIRE(read_checkpoint_state(d).at("step") == 40);
    auto with = [&](const std::function<void(json&)>& edit, const std::vector<std::string>& needles) {
        json s = checkpoint_state();
        edit(s);
        write_json(d / "state.json", s);
        expect_refused([&] { (void)read_checkpoint_state(d); }, needles);
    };
    // Floats too large for the ints read from them later (an undefined conversion in get<int>()), negative
    // counts that wrapped around in get<size_t>() and get<uint32_t>().
    with([](json& s) { s["step"] = 1e300; }, {"state.json", "'step'"});
    with([](json& s) { s["step"] = -1; }, {"'step'"});
    with([](json& s) { s["gaussians"] = -1; }, {"'gaussians'"});
    with([](json& s) { s["order"] = {0, 1e300, 2}; }, {"'order' entry 1"});
    with([](json& s) { s["scene"]["frames"] = 1e300; }, {"'frames'"});
    with([](json& s) { s["seconds"] = "long"; }, {"'seconds'"});
    with([](json& s) { s["files"] = {"x"}; }, {"'files'"});
    // The ARAP entry was parsed only on the device side of a resume, its values converted unchecked.
    with([](json& s) { s["arap"]["nodes"] = {0, -1}; }, {"'arap' node 1"});
    with([](json& s) { s["arap"]["neighbours"] = {1e300}; }, {"'arap' neighbour 0"});
    with([](json& s) { s["arap"] = 3; }, {"'arap'"});
    fs::remove_all(d);
}

TEST_CASE("readers: fit options out of their type's range are refused naming the option") {
    auto refused = [](const json& j, const std::string& key) {
        TrainConfig c;
        expect_refused([&] { c.apply_json(j, "fit.json"); }, {"fit.json", "'" + key + "'"});
    };
    refused({{"iters", 1e300}}, "iters");           // an undefined float-to-int conversion
    refused({{"max_gaussians", -1}}, "max_gaussians");  // wrapped to 2^64 - 1
    refused({{"seed", -1}}, "seed");                // wrapped to 2^32 - 1
    refused({{"arap_nodes", 2.5}}, "arap_nodes");   // truncated to 2
    refused({{"P", true}}, "P");                    // a bool taken as 1
    refused({{"w_depth", 1e300}}, "w_depth");       // infinity as a float
    refused({{"background", {0, 0}}}, "background");
    TrainConfig c;
    c.apply_json({{"iters", 12}, {"seed", 4000000000u}, {"w_depth", 0.5}, {"arap_nodes", 64.0}}, "fit.json");
    CHECK(c.iters == 12);
    CHECK(c.seed == 4000000000u);
    CHECK(c.w_depth == 0.5f);
    CHECK(c.arap_nodes == 64);
}

TEST_CASE("readers: npz zip64 offsets near 2^64 are refused, not wrapped past the bounds check") {
    const fs::path d = test::scratch_dir("readers-zip64");
    const fs::path f = d / "a.npz";
    io::write_npz(f.string(), {{"query_points", {1, 3}, {0, 1, 2}}});
    std::string b = io::read_file(f.string());
    // The member's local-header offset moved into a zip64 extra field holding 2^64 - 16: offset + 30 wrapped
    // to 14, passed the check, and the reader read the header 16 bytes before the file's buffer (fuzz_npz).
    const size_t cd = b.find("PK\x01\x02"), eocd = b.find("PK\x05\x06");
    REQUIRE(cd != std::string::npos);
    REQUIRE(eocd != std::string::npos);
    const size_t nlen = (unsigned char)b[cd + 28] | ((unsigned char)b[cd + 29] << 8);
    put_u32(b, cd + 42, 0xffffffffu);
    put_u16(b, cd + 30, 12);
    std::string extra(12, '\0');
    put_u16(extra, 0, 1), put_u16(extra, 2, 8);
    put_u32(extra, 4, 0xfffffff0u), put_u32(extra, 8, 0xffffffffu);
    b.insert(cd + 46 + nlen, extra);
    const size_t cd_size = (unsigned char)b[eocd + 12 + 12] | ((unsigned char)b[eocd + 13 + 12] << 8);
    put_u32(b, eocd + 12 + 12, (uint32_t)(cd_size + 12));
    put_bytes(f, b);
    expect_refused([&] { (void)io::read_npz(f.string()); }, {"a.npz", "corrupt local header"});
    fs::remove_all(d);
}
