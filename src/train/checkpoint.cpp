// Owns: reading and writing the fit's checkpoint (checkpoint.hpp).
#include "train/checkpoint.hpp"

#include <fstream>
#include <sstream>

#include "host/errors.hpp"
#include "io/npy.hpp"
#include "train/report.hpp"

namespace vgr {
namespace fs = std::filesystem;

namespace {

std::string adam_file(bool v, const ParamGroup& g) { return std::string("adam_") + (v ? "v_" : "m_") + g.name + ".npy"; }

}  // namespace

Checkpoint read_checkpoint(const fs::path& dir) {
    Checkpoint c;
    std::ifstream in(dir / "state.json");
    c.state = nlohmann::json::parse(in);
    c.model = load_model((dir / "model").string());
    c.step = c.state.at("step");
    std::stringstream rs(c.state.at("rng").get<std::string>());
    rs >> c.rng;
    c.order = c.state.at("order").get<std::vector<int>>();
    c.how = c.state.value("init", std::string("checkpoint"));
    c.seconds = c.state.value("seconds", 0.0);
    return c;
}

void restore_checkpoint(Runtime& rt, FitState& st, const fs::path& dir, const nlohmann::json& state) {
    const size_t count = st.count();
    for (const auto& g : param_groups(st.model_config()))
        for (bool v : {false, true}) {
            auto a = io::read_npy((dir / adam_file(v, g)).string());
            if (a.data.size() != count * (size_t)g.width) throw InputError("checkpoint Adam state does not match the model");
            if (!a.data.empty()) rt.write(v ? st.moments(g.group).v : st.moments(g.group).m, a.data);
        }
    // The densification statistics (accumulated since the last densification) and the ARAP nodes and
    // neighbours (rebuilt only every arap_every steps, and a rebuild draws from the RNG): without them a fit
    // resumed between densification or ARAP rebuild steps took another course.
    Densifier& d = st.densifier();
    for (auto [name, buf] : {std::pair<const char*, Buffer<float>*>{"densify_accum.npy", &d.accum()},
                             std::pair<const char*, Buffer<float>*>{"densify_denom.npy", &d.denom()}}) {
        const fs::path f = dir / name;
        std::error_code ec;
        if (!fs::exists(f, ec)) continue;
        auto a = io::read_npy(f.string());
        if (a.data.size() != count) throw InputError(f.string() + ": expected [" + std::to_string(count) + "]");
        if (count > 0) rt.write(*buf, a.data);
    }
    ArapTerm* arap = st.arap();
    if (!arap || !state.contains("arap")) return;
    std::vector<uint32_t> nodes;
    std::vector<int32_t> nbr;
    try {
        nodes = state.at("arap").at("nodes").get<std::vector<uint32_t>>();
        nbr = state.at("arap").at("neighbours").get<std::vector<int32_t>>();
    } catch (const std::exception&) {
        throw InputError((dir / "state.json").string() + ": malformed 'arap' entry");
    }
    arap->restore(nodes, nbr, count);  // another arap_nodes than the checkpoint's: rebuilt as after a densification
}

void write_checkpoint(Runtime& rt, FitState& st, const fs::path& out, int step, const std::mt19937& rng,
                      const std::vector<int>& order, const TrainConfig& cfg, const std::string& how, double seconds) {
    std::error_code ec;
    const fs::path ckpt = out / "checkpoint";
    const fs::path tmp = out / "checkpoint.tmp";
    fs::remove_all(tmp, ec);
    const HostModel m = download_model(rt, st.params(), st.model_config());
    save_model((tmp / "model").string(), m);
    const size_t count = st.count();
    for (const auto& g : param_groups(st.model_config()))
        for (bool v : {false, true}) {
            const auto vals = rt.read(v ? st.moments(g.group).v : st.moments(g.group).m, count * (size_t)g.width);
            io::write_npy((tmp / adam_file(v, g)).string(), {count, (size_t)g.width}, vals.data());
        }
    std::stringstream rs;
    rs << rng;
    nlohmann::json s = {{"step", step}, {"rng", rs.str()}, {"order", order}, {"gaussians", count},
                        {"config", cfg.to_json()}, {"init", how}, {"seconds", seconds}};
    Densifier& d = st.densifier();
    const auto acc = rt.read(d.accum(), count), den = rt.read(d.denom(), count);
    io::write_npy((tmp / "densify_accum.npy").string(), {count}, acc.data());
    io::write_npy((tmp / "densify_denom.npy").string(), {count}, den.data());
    if (const ArapTerm* arap = st.arap(); arap && arap->has_neighbours())
        s["arap"] = {{"nodes", arap->nodes()}, {"neighbours", arap->neighbours()}};
    write_json_atomic(tmp / "state.json", s);
    const fs::path old = out / "checkpoint.old";
    fs::remove_all(old, ec);
    if (fs::exists(ckpt)) fs::rename(ckpt, old, ec);
    fs::rename(tmp, ckpt, ec);
    if (ec) throw InputError("cannot write the checkpoint into " + ckpt.string() + ": " + ec.message());
    fs::remove_all(old, ec);
}

}  // namespace vgr
