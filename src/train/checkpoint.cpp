// Owns: reading and writing the fit's checkpoint (checkpoint.hpp): the save sequence, the test hooks of its
// stages, finding the checkpoint to resume from, and every check a resumed fit makes.
#include "train/checkpoint.hpp"

#include <chrono>
#include <cmath>
#include <cstdint>
#include <csignal>
#include <cstdlib>
#include <sstream>
#include <thread>

#include "host/errors.hpp"
#include "io/atomic_file.hpp"
#include "io/checksum.hpp"
#include "io/json_fields.hpp"
#include "io/npy.hpp"

namespace vgr {
namespace fs = std::filesystem;

namespace {

std::string adam_file(bool v, const ParamGroup& g) { return std::string("adam_") + (v ? "v_" : "m_") + g.name + ".npy"; }

// A checkpoint folder is whole when its state.json is there: the save writes it last.
bool whole(const fs::path& dir) {
    std::error_code ec;
    return fs::is_regular_file(dir / "state.json", ec);
}

// The test hooks of write_checkpoint's stages (checkpoint.hpp).
void stage_reached(const char* stage, int step) {
    if (const char* p = std::getenv("VGR_TEST_CHECKPOINT_PAUSE_MS"); p && std::atoi(p) > 0)
        std::this_thread::sleep_for(std::chrono::milliseconds(std::atoi(p)));
    if (const char* k = std::getenv("VGR_TEST_CHECKPOINT_KILL");
        k && std::string(k) == std::string(stage) + "@" + std::to_string(step))
        std::raise(SIGKILL);
}

// An array of the checkpoint, its bytes checked against the CRC-32 state.json records.
io::NpyArray read_checked(const Checkpoint& c, const std::string& name) {
    const fs::path f = c.dir / name;
    const auto& files = c.state.at("files");
    if (!files.contains(name) || !files[name].is_string())
        throw InputError((c.dir / "state.json").string() + ": records no checksum for " + name);
    uint32_t crc = 0;
    auto a = io::read_npy(f.string(), &crc);
    for (float v : a.data)
        if (!std::isfinite(v)) throw InputError(f.string() + ": holds NaN or Inf");
    io::check_crc32(f.string(), crc, files[name].get<std::string>());
    return a;
}

void write_array(const fs::path& dir, const std::string& name, const std::vector<size_t>& shape,
                 const std::vector<float>& v, nlohmann::json& files) {
    const std::string bytes = io::npy_bytes("<f4", shape, v.data(), v.size() * sizeof(float));
    io::write_file_atomic((dir / name).string(), bytes, true);
    files[name] = io::crc32_hex(io::crc32_of(bytes));
}

}  // namespace

fs::path find_checkpoint(const fs::path& out, std::string* note) {
    const fs::path ckpt = out / "checkpoint", old = out / "checkpoint.old";
    std::error_code ec;
    if (whole(ckpt)) return ckpt;
    if (whole(old)) {
        if (note)
            *note = fs::exists(ckpt, ec) ? "checkpoint/ is incomplete: resuming from checkpoint.old/, the checkpoint before it"
                                         : "the last checkpoint save was cut off: resuming from checkpoint.old/, the "
                                           "checkpoint before it";
        return old;
    }
    if (fs::exists(ckpt, ec))
        throw InputError("--resume: " + ckpt.string() + " is incomplete (no state.json) and there is no checkpoint.old");
    const bool started = fs::exists(out / "log.jsonl", ec) || fs::exists(out / "checkpoint.tmp", ec);
    throw InputError("--resume: " + out.string() + " holds no checkpoint (checkpoint/state.json)" +
                     (started ? "; the fit there stopped before its first checkpoint: remove the folder to start afresh" : ""));
}

nlohmann::json read_checkpoint_state(const fs::path& dir) {
    const fs::path f = dir / "state.json";
    const std::string name = f.string();
    nlohmann::json s;
    try {
        s = nlohmann::json::parse(io::read_file(name));
    } catch (const InputError&) {
        throw;
    } catch (const std::exception&) {
        throw InputError(name + ": not valid JSON");
    }
    if (!s.is_object()) throw InputError(name + ": not a checkpoint manifest");
    if (!s.contains("format") && s.contains("step"))
        throw InputError(name + ": a checkpoint of an older vgr (format version 1, without checksums), which this one "
                                "does not resume; start the fit afresh in another folder");
    if (!s.contains("format") || s["format"] != "vgr-checkpoint") throw InputError(name + ": not a vgr checkpoint manifest");
    const nlohmann::json version = s.contains("version") ? s["version"] : nlohmann::json();
    if (!version.is_number_integer() || version != kCheckpointVersion)
        throw InputError(name + ": checkpoint format version " + version.dump() + " is not the one this vgr resumes (" +
                         std::to_string(kCheckpointVersion) + ")");
    // Every field's type and range, so that what reads them later converts nothing out of range (a float
    // too large for an int is undefined in nlohmann's get<int>()).
    (void)io::json_int(s, "step", 0, INT32_MAX, name);
    if (!s.contains("rng") || !s["rng"].is_string()) throw InputError(name + ": 'rng' is not a generator state");
    if (!s.contains("order") || !s["order"].is_array()) throw InputError(name + ": 'order' must be an array of frames");
    for (size_t i = 0; i < s["order"].size(); ++i)
        (void)io::json_int_value(s["order"][i], 0, INT32_MAX, "'order' entry " + std::to_string(i), name);
    (void)io::json_int(s, "gaussians", 0, (long long)1 << 32, name);
    if (!s.contains("config") || !s["config"].is_object()) throw InputError(name + ": 'config' is not an object");
    if (!s.contains("init") || !s["init"].is_string()) throw InputError(name + ": 'init' must be a string");
    if (!s.contains("seconds")) throw InputError(name + ": no 'seconds'");
    if (io::json_number(s, "seconds", 0, name) < 0) throw InputError(name + ": 'seconds' must be >= 0");
    if (!s.contains("scene") || !s["scene"].is_object()) throw InputError(name + ": 'scene' must be an object");
    for (const char* k : {"width", "height", "frames"}) (void)io::json_int(s["scene"], k, 0, INT32_MAX, name + " scene");
    if (!s["scene"].contains("scene_json_crc32") || !s["scene"]["scene_json_crc32"].is_string())
        throw InputError(name + ": scene 'scene_json_crc32' must be a string");
    if (!s.contains("files") || !s["files"].is_object()) throw InputError(name + ": 'files' must be an object");
    for (const auto& [k, v] : s["files"].items())
        if (!v.is_string()) throw InputError(name + ": 'files' entry '" + k + "' must be a CRC-32 string");
    if (s.contains("arap")) {  // the ARAP nodes and neighbours restore_checkpoint hands to ArapTerm::restore
        const auto& a = s["arap"];
        if (!a.is_object() || !a.contains("nodes") || !a["nodes"].is_array() || !a.contains("neighbours") ||
            !a["neighbours"].is_array())
            throw InputError(name + ": malformed 'arap' entry");
        for (size_t i = 0; i < a["nodes"].size(); ++i)
            (void)io::json_int_value(a["nodes"][i], 0, UINT32_MAX, "'arap' node " + std::to_string(i), name);
        for (size_t i = 0; i < a["neighbours"].size(); ++i)
            (void)io::json_int_value(a["neighbours"][i], INT32_MIN, INT32_MAX, "'arap' neighbour " + std::to_string(i), name);
    }
    return s;
}

TrainConfig checkpoint_config(const nlohmann::json& state, const fs::path& dir) {
    TrainConfig c;
    // A checkpoint from before L_rot: its rotation had L Fourier terms (the default then), not today's 0.
    if (state.at("config").is_object() && !state.at("config").contains("L_rot")) c.L_rot = -1;
    c.apply_json(state.at("config"), (dir / "state.json").string());
    return c;
}

nlohmann::json scene_identity(const std::string& scene_dir, const Scene& s) {
    const std::string bytes = io::read_file((fs::path(scene_dir) / "scene.json").string());
    return {{"width", s.width}, {"height", s.height}, {"frames", s.frames},
            {"scene_json_crc32", io::crc32_hex(io::crc32_of(bytes))}};
}

void check_resume_config(const TrainConfig& was, const TrainConfig& now) {
    for (const auto& k : TrainConfig::keys()) {
        if (TrainConfig::may_change_on_resume(k)) continue;
        const std::string a = was.value_text(k), b = now.value_text(k);
        if (a != b)
            throw InputError("--resume: the checkpoint was made with " + k + "=" + a + ", this command asks for " + k + "=" + b);
    }
}

void check_resume_scene(const nlohmann::json& state, const nlohmann::json& id, const std::string& scene_dir) {
    const auto& was = state.at("scene");
    for (const char* k : {"width", "height", "frames"})
        if (was.at(k) != id.at(k))
            throw InputError("--resume: the checkpoint was made on a scene with " + std::string(k) + "=" + was.at(k).dump() +
                             ", " + scene_dir + " has " + k + "=" + id.at(k).dump());
    if (was.at("scene_json_crc32") != id.at("scene_json_crc32"))
        throw InputError("--resume: the checkpoint was made on another scene (its scene.json had crc32 " +
                         was.at("scene_json_crc32").get<std::string>() + ", " + scene_dir + "/scene.json has " +
                         id.at("scene_json_crc32").get<std::string>() + ")");
}

Checkpoint read_checkpoint(const fs::path& dir) {
    Checkpoint c;
    c.dir = dir;
    c.state = read_checkpoint_state(dir);
    const std::string sj = (dir / "state.json").string();
    {  // model.json's own checksum (it lists those of the arrays)
        const auto& files = c.state.at("files");
        if (!files.contains("model/model.json")) throw InputError(sj + ": records no checksum for model/model.json");
        const fs::path mj = dir / "model" / "model.json";
        io::check_crc32(mj.string(), io::crc32_of(io::read_file(mj.string())), files["model/model.json"].get<std::string>());
    }
    c.model = load_model((dir / "model").string());
    if (c.model.count != c.state.at("gaussians").get<size_t>())
        throw InputError(sj + ": records " + c.state.at("gaussians").dump() + " Gaussians, the model holds " +
                         std::to_string(c.model.count));
    c.step = c.state.at("step");
    {  // the generator's state: 624 words and a position, nothing else
        std::stringstream rs(c.state.at("rng").get<std::string>());
        rs >> c.rng;
        const bool ok = !rs.fail() && (rs >> std::ws).eof();
        if (!ok) throw InputError(sj + ": 'rng' is not a generator state");
    }
    c.order = c.state.at("order").get<std::vector<int>>();
    if (!c.order.empty()) {  // a permutation of the frames
        const int T = c.model.config.frames;
        std::vector<bool> seen((size_t)std::max(T, 0), false);
        bool ok = (int)c.order.size() == T;
        for (int v : c.order) {
            ok = ok && v >= 0 && v < T && !seen[(size_t)v];
            if (ok) seen[(size_t)v] = true;
        }
        if (!ok) throw InputError(sj + ": 'order' is not a permutation of the " + std::to_string(T) + " frames");
    }
    c.how = c.state.at("init").get<std::string>();
    c.seconds = c.state.at("seconds").get<double>();
    return c;
}

void restore_checkpoint(Runtime& rt, FitState& st, const Checkpoint& c) {
    const size_t count = st.count();
    for (const auto& g : param_groups(st.model_config()))
        for (bool v : {false, true}) {
            const std::string name = adam_file(v, g);
            auto a = read_checked(c, name);
            if (a.data.size() != count * (size_t)g.width)
                throw InputError((c.dir / name).string() + ": expected [" + std::to_string(count) + "," +
                                 std::to_string(g.width) + "]");
            if (!a.data.empty()) rt.write(v ? st.moments(g.group).v : st.moments(g.group).m, a.data);
        }
    // The densification statistics (accumulated since the last densification) and the ARAP nodes and
    // neighbours (rebuilt only every arap_every steps, and a rebuild draws from the RNG): without them a fit
    // resumed between densification or ARAP rebuild steps took another course.
    Densifier& d = st.densifier();
    for (auto [name, buf] : {std::pair<const char*, Buffer<float>*>{"densify_accum.npy", &d.accum()},
                             std::pair<const char*, Buffer<float>*>{"densify_denom.npy", &d.denom()}}) {
        auto a = read_checked(c, name);
        if (a.data.size() != count) throw InputError((c.dir / name).string() + ": expected [" + std::to_string(count) + "]");
        if (count > 0) rt.write(*buf, a.data);
    }
    ArapTerm* arap = st.arap();
    if (!arap || !c.state.contains("arap")) return;
    const std::string bad = (c.dir / "state.json").string() + ": malformed 'arap' entry";
    std::vector<uint32_t> nodes;
    std::vector<int32_t> nbr;
    try {
        nodes = c.state.at("arap").at("nodes").get<std::vector<uint32_t>>();
        nbr = c.state.at("arap").at("neighbours").get<std::vector<int32_t>>();
    } catch (const std::exception&) {
        throw InputError(bad);
    }
    if (!arap->restore(nodes, nbr, count)) throw InputError(bad);
}

void write_checkpoint(Runtime& rt, FitState& st, const fs::path& out, int step, const std::mt19937& rng,
                      const std::vector<int>& order, const TrainConfig& cfg, const std::string& how, double seconds,
                      const nlohmann::json& scene) {
    std::error_code ec;
    const fs::path ckpt = out / "checkpoint", tmp = out / "checkpoint.tmp", old = out / "checkpoint.old";
    fs::remove_all(tmp, ec);
    // 1. Everything into checkpoint.tmp, each file flushed to the disk; state.json, the manifest, last.
    const HostModel m = download_model(rt, st.params(), st.model_config());
    save_model((tmp / "model").string(), m, nullptr, true);
    stage_reached("model", step);
    nlohmann::json files = nlohmann::json::object();
    const size_t count = st.count();
    for (const auto& g : param_groups(st.model_config()))
        for (bool v : {false, true})
            write_array(tmp, adam_file(v, g), {count, (size_t)g.width},
                        rt.read(v ? st.moments(g.group).v : st.moments(g.group).m, count * (size_t)g.width), files);
    Densifier& d = st.densifier();
    write_array(tmp, "densify_accum.npy", {count}, rt.read(d.accum(), count), files);
    write_array(tmp, "densify_denom.npy", {count}, rt.read(d.denom(), count), files);
    files["model/model.json"] = io::crc32_hex(io::crc32_of(io::read_file((tmp / "model" / "model.json").string())));
    stage_reached("arrays", step);
    std::stringstream rs;
    rs << rng;
    nlohmann::json s = {{"format", "vgr-checkpoint"}, {"version", kCheckpointVersion}, {"step", step}, {"rng", rs.str()},
                        {"order", order}, {"gaussians", count}, {"config", cfg.to_json()}, {"init", how},
                        {"seconds", seconds}, {"scene", scene}, {"files", files}};
    if (const ArapTerm* arap = st.arap(); arap && arap->has_neighbours())
        s["arap"] = {{"nodes", arap->nodes()}, {"neighbours", arap->neighbours()}};
    io::write_file_atomic((tmp / "state.json").string(), s.dump(2) + "\n", true);
    stage_reached("manifest", step);
    // 2. The current checkpoint becomes checkpoint.old (one that is not whole is dropped; checkpoint.old
    //    then still holds the one before), checkpoint.tmp becomes checkpoint, checkpoint.old goes. At every
    //    moment checkpoint/ or checkpoint.old/ is whole (find_checkpoint).
    if (fs::exists(ckpt, ec)) {
        if (whole(ckpt)) {
            fs::remove_all(old, ec);
            fs::rename(ckpt, old, ec);
            if (ec) throw InputError("cannot move " + ckpt.string() + " to " + old.string() + ": " + ec.message());
        } else {
            fs::remove_all(ckpt, ec);
        }
        io::sync_folder(out);
    }
    stage_reached("rotated", step);
    fs::rename(tmp, ckpt, ec);
    if (ec) throw InputError("cannot write the checkpoint into " + ckpt.string() + ": " + ec.message());
    io::sync_folder(out);
    stage_reached("renamed", step);
    fs::remove_all(old, ec);
}

}  // namespace vgr
