// Owns: the model folder format and the host/device copies of model.hpp.
#include "model/model.hpp"

#include <algorithm>
#include <filesystem>
#include <cmath>
#include <fstream>
#include <limits>
#include <nlohmann/json.hpp>

#include "host/errors.hpp"
#include "io/atomic_file.hpp"
#include "io/checksum.hpp"
#include "io/json_fields.hpp"
#include "io/npy.hpp"

namespace vgr {
namespace fs = std::filesystem;

void HostModel::resize(size_t n) {
    count = n;
    for (const auto& g : param_groups(config)) group_vector(*this, g.group).resize(n * (size_t)g.width);
}

std::vector<ParamGroup> param_groups(const ModelConfig& c) {
    return {{Group::Means, "means", 3},
            {Group::Quats, "quats", 4},
            {Group::LogScales, "log_scales", 3},
            {Group::Opacity, "opacity_logits", 1},
            {Group::Colors, "colors", 3},
            {Group::PosCoefs, "pos_coefs", 3 * c.nb()},
            {Group::RotCoefs, "rot_coefs", 4 * c.nb_rot()},
            {Group::Attributes, "attributes", c.attributes()}};
}
Buffer<float>& group_buffer(GaussianBuffers& g, Group group) {
    switch (group) {
        case Group::Means: return g.means;
        case Group::Quats: return g.quats;
        case Group::LogScales: return g.log_scales;
        case Group::Opacity: return g.opacity_logits;
        case Group::Colors: return g.colors;
        case Group::PosCoefs: return g.pos_coefs;
        case Group::RotCoefs: return g.rot_coefs;
        case Group::Attributes: return g.extras;
    }
    return g.extras;
}
const Buffer<float>& group_buffer(const GaussianBuffers& g, Group group) {
    return group_buffer(const_cast<GaussianBuffers&>(g), group);
}
std::vector<float>& group_vector(HostModel& m, Group group) {
    switch (group) {
        case Group::Means: return m.means;
        case Group::Quats: return m.quats;
        case Group::LogScales: return m.log_scales;
        case Group::Opacity: return m.opacity_logits;
        case Group::Colors: return m.colors;
        case Group::PosCoefs: return m.pos_coefs;
        case Group::RotCoefs: return m.rot_coefs;
        case Group::Attributes: return m.attributes;
    }
    return m.attributes;
}
const std::vector<float>& group_vector(const HostModel& m, Group group) {
    return group_vector(const_cast<HostModel&>(m), group);
}

void position_at(const HostModel& m, size_t i, const std::vector<double>& basis, double mu[3]) {
    const int NB = m.config.nb();
    for (int k = 0; k < 3; ++k) {
        double v = m.means[3 * i + k];
        for (int j = 0; j < NB; ++j) v += basis[j] * m.pos_coefs[(i * NB + j) * 3 + k];
        mu[k] = v;
    }
}

std::vector<double> sampled_depths(const HostModel& m) {
    const ModelConfig& c = m.config;
    std::vector<double> z;
    const size_t step = std::max<size_t>(1, m.count / 4000);
    const int tstep = std::max(1, c.frames / 8);
    double mu[3];
    for (int t = 0; t < std::max(1, c.frames); t += tstep) {
        const auto b = trajectory_basis(c.P, c.L, c.tau(t));
        for (size_t i = 0; i < m.count; i += step) {
            position_at(m, i, b, mu);
            z.push_back(mu[2]);
        }
    }
    std::sort(z.begin(), z.end());
    return z;
}

GaussianPose pose_at(const HostModel& m, size_t i, const std::vector<double>& basis) {
    GaussianPose p;
    position_at(m, i, basis, p.mu);
    const int NB = m.config.nb_rot();  // the rotation's basis: the first NB of `basis`
    double n2 = 0;
    for (int k = 0; k < 4; ++k) {
        double v = m.quats[4 * i + k];
        for (int j = 0; j < NB; ++j) v += basis[j] * m.rot_coefs[(i * NB + j) * 4 + k];
        p.q[k] = v;
        n2 += v * v;
    }
    const double n = std::sqrt(n2);
    for (int k = 0; k < 4; ++k) p.q[k] = n > 0 ? p.q[k] / n : (k == 0 ? 1.0 : 0.0);
    return p;
}

void save_model(const std::string& dir, const HostModel& m, const nlohmann::json* extra, bool durable) {
    std::error_code ec;
    fs::create_directories(dir, ec);
    if (ec) throw InputError("cannot create model folder " + dir + ": " + ec.message());
    const auto& c = m.config;
    nlohmann::json j;
    j["format"] = "vgr-model";
    j["version"] = kModelVersion;
    j["width"] = c.width;
    j["height"] = c.height;
    j["frames"] = c.frames;
    j["P"] = c.P;
    j["L"] = c.L;
    j["L_rot"] = c.rot_terms();
    j["labels"] = c.labels;
    j["features"] = c.features;
    j["background"] = {c.background[0], c.background[1], c.background[2]};
    j["background_depth"] = c.background_depth;
    j["gaussians"] = m.count;
    j["arrays"] = nlohmann::json::object();
    for (const auto& g : param_groups(c)) {
        const auto& v = group_vector(m, g.group);
        const std::string file = std::string(g.name) + ".npy";
        const std::string bytes = io::npy_bytes("<f4", {m.count, (size_t)g.width}, v.data(), v.size() * sizeof(float));
        io::write_file_atomic((fs::path(dir) / file).string(), bytes, durable);
        j["arrays"][g.name] = {{"file", file}, {"shape", {m.count, g.width}}, {"crc32", io::crc32_hex(io::crc32_of(bytes))}};
    }
    if (extra) j["fit"] = *extra;
    // model.json last: a folder whose model.json is there holds every array it lists.
    io::write_file_atomic((fs::path(dir) / "model.json").string(), j.dump(2) + "\n", durable);
}

HostModel load_model(const std::string& dir) {
    const fs::path mj = fs::path(dir) / "model.json";
    std::ifstream in(mj);
    if (!in) throw InputError("model folder " + dir + " has no model.json");
    nlohmann::json j;
    try {
        j = nlohmann::json::parse(in);
    } catch (const std::exception& e) {
        throw InputError(mj.string() + ": not valid JSON");
    }
    if (!j.is_object() || !j.contains("format") || j["format"] != "vgr-model") throw InputError(mj.string() + ": not a vgr model");
    // Version 1 (before checksums) is read as it is; version 2 records every array's CRC-32.
    const nlohmann::json version = j.contains("version") ? j["version"] : nlohmann::json(1);
    if (!version.is_number_integer() || version < 1 || version > kModelVersion)
        throw InputError(mj.string() + ": model format version " + version.dump() + " is not one this vgr reads (1.." +
                         std::to_string(kModelVersion) + ")");
    const bool checksums = version >= 2;
    HostModel m;
    auto& c = m.config;
    // The ranges the splatting engine and the host-side poses accept (SplatEngine, trajectory_basis).
    const std::string src = mj.string();
    c.width = (int)io::json_int(j, "width", 1, 16384, src);
    c.height = (int)io::json_int(j, "height", 1, 16384, src);
    c.frames = (int)io::json_int(j, "frames", 1, 1 << 24, src);
    c.P = (int)io::json_int(j, "P", 0, 64, src);
    c.L = (int)io::json_int(j, "L", 0, 32, src);
    if (c.nb() > 64) throw InputError(src + ": trajectory degrees P + 2L must be <= 64 (P " + std::to_string(c.P) + ", L " + std::to_string(c.L) + ")");
    c.Lr = (int)io::json_int(j, "L_rot", 0, c.L, c.L, src);  // absent (models before it): the rotation had L terms
    c.labels = (int)io::json_int(j, "labels", 0, 256, 0, src);
    c.features = (int)io::json_int(j, "features", 0, 256, 0, src);
    if (c.attributes() > 256) throw InputError(src + ": labels + features must be <= 256");
    auto finite_float = [](const nlohmann::json& v) {
        return v.is_number() && std::fabs(v.get<double>()) <= std::numeric_limits<float>::max();
    };
    if (!j.contains("background") || !j["background"].is_array() || j["background"].size() != 3 ||
        !finite_float(j["background"][0]) || !finite_float(j["background"][1]) || !finite_float(j["background"][2]))
        throw InputError(src + ": 'background' must be an array of 3 finite numbers");
    for (int k = 0; k < 3; ++k) c.background[k] = (float)j["background"][k].get<double>();
    if (j.contains("background_depth") && !finite_float(j["background_depth"]))
        throw InputError(src + ": 'background_depth' must be a finite number");
    c.background_depth = j.contains("background_depth") ? (float)j["background_depth"].get<double>() : 1.0f;
    m.count = (size_t)io::json_int(j, "gaussians", 0, (long long)1 << 32, src);
    for (const auto& g : param_groups(c)) {
        const fs::path f = fs::path(dir) / (std::string(g.name) + ".npy");
        std::string recorded;
        if (checksums) {
            const auto& arrays = j.contains("arrays") ? j["arrays"] : nlohmann::json();
            if (!arrays.is_object() || !arrays.contains(g.name) || !arrays[g.name].is_object() ||
                !arrays[g.name].contains("crc32") || !arrays[g.name]["crc32"].is_string())
                throw InputError(mj.string() + ": no crc32 for array '" + g.name + "'");
            recorded = arrays[g.name]["crc32"].get<std::string>();
        }
        uint32_t crc = 0;
        auto a = io::read_npy(f.string(), &crc);
        if (a.shape.size() != 2 || a.shape[0] != m.count || a.shape[1] != (size_t)g.width)
            throw InputError(f.string() + ": expected [" + std::to_string(m.count) + "," + std::to_string(g.width) + "]");
        for (float v : a.data)
            if (!std::isfinite(v)) throw InputError(f.string() + ": holds NaN or Inf");
        if (checksums) io::check_crc32(f.string(), crc, recorded);
        group_vector(m, g.group) = std::move(a.data);
    }
    return m;
}

GaussianBuffers upload_model(Runtime& rt, const HostModel& m, size_t capacity) {
    SplatConfig sc;
    use_basis(sc, m.config);
    sc.C = m.config.attributes();
    auto g = GaussianBuffers::allocate(rt, sc, std::max(capacity, m.count), "model");
    g.count = m.count;
    for (const auto& grp : param_groups(m.config)) {
        const auto& v = group_vector(m, grp.group);
        if (!v.empty()) rt.write(group_buffer(g, grp.group), v);
    }
    return g;
}

HostModel download_model(Runtime& rt, const GaussianBuffers& g, const ModelConfig& c) {
    HostModel m;
    m.config = c;
    m.count = g.count;
    for (const auto& grp : param_groups(c))
        group_vector(m, grp.group) = rt.read(group_buffer(g, grp.group), g.count * (size_t)grp.width);
    return m;
}

std::string model_folder(const std::string& path) {
    std::error_code ec;
    if (fs::is_regular_file(fs::path(path) / "model" / "model.json", ec)) return (fs::path(path) / "model").string();
    if (fs::is_regular_file(fs::path(path) / "model.json", ec)) return path;
    if (!fs::exists(path, ec)) throw InputError("model " + path + " does not exist");
    throw InputError(path + " holds no model (expected a fit folder with model/model.json, or a model folder)");
}

namespace {
// The scene a model.json records as fit.scene (an edited model, docs/formats.md), or "".
std::string recorded_scene(const fs::path& model_json) {
    std::ifstream in(model_json);
    try {
        const auto j = nlohmann::json::parse(in);
        if (j.contains("fit") && j["fit"].is_object()) return j["fit"].value("scene", std::string());
    } catch (const std::exception&) {
    }
    return {};
}
}  // namespace

std::string fitted_scene_folder(const std::string& path, const std::string& explicit_scene) {
    std::error_code ec;
    auto is_scene = [&](const fs::path& p) { return fs::is_regular_file(p / "scene.json", ec); };
    if (!explicit_scene.empty()) {
        if (!is_scene(explicit_scene)) throw InputError("--scene " + explicit_scene + " is not a scene folder (no scene.json)");
        return explicit_scene;
    }
    fs::path root = path;
    if (fs::is_regular_file(root / "model.json", ec)) {
        const std::string recorded = recorded_scene(root / "model.json");
        if (!recorded.empty() && is_scene(recorded)) return recorded;
    }
    if (fs::is_regular_file(root / "model.json", ec) && root.has_parent_path()) root = root.parent_path();
    if (is_scene(root / "scene")) return (root / "scene").string();
    std::ifstream in(root / "summary.json");
    if (in) {
        try {
            const auto j = nlohmann::json::parse(in);
            const std::string s = j.value("scene", std::string());
            if (!s.empty() && is_scene(s)) return s;
        } catch (const std::exception&) {
        }
    }
    return {};
}

}  // namespace vgr
