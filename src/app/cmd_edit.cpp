// Owns: `vgr edit MODEL -o MODEL2` — the command-line face of src/serve/edit.hpp and appearance.hpp: the
// edits in command-line order, every check before any work, the edits applied in turn, and the edited model
// folder written whole (io::StagedFolder) with its edit record and its scene (docs/formats.md).
#include <cerrno>
#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <filesystem>
#include <fstream>
#include <map>
#include <memory>

#include <nlohmann/json.hpp>

#include "app/commands.hpp"
#include "host/errors.hpp"
#include "host/runtime.hpp"
#include "io/atomic_file.hpp"
#include "model/model.hpp"
#include "serve/appearance.hpp"
#include "serve/edit.hpp"

namespace vgr::app {

namespace {
namespace fs = std::filesystem;

constexpr int kMaxSteps = 100000;
// The largest move (model units) and scale factor of a geometry edit: beyond them a model's numbers overflow.
constexpr double kMaxOffset = 1000, kMaxFactor = 10000;

// The edit options as CLI11 collects them (every occurrence's values, in order) and their Option objects,
// whose parse order gives the edits' order.
struct EditArgs {
    std::string model, output, device;
    bool force = false, quiet = false;
    std::vector<std::string> remove, keep, move, scale, duplicate, appearance, mask, steps;
    std::map<const CLI::Option*, serve::EditKind> kind_of;
    const CLI::Option *mask_opt = nullptr, *steps_opt = nullptr;
};

// An edit's option text for messages: "--move 2 0.1,0,0".
std::string option_text(const std::string& name, const std::vector<std::string>& values) {
    std::string s = "--" + name;
    for (const auto& v : values) s += " " + v;
    return s;
}

long parse_integer(const std::string& text, const std::string& what, const std::string& expected) {
    char* end = nullptr;
    errno = 0;
    const long v = std::strtol(text.c_str(), &end, 10);
    if (text.empty() || end != text.c_str() + text.size() || errno == ERANGE || v < -1000000000L || v > 1000000000L)
        throw InputError(what + ": '" + text + "' is not " + expected);
    return v;
}

double parse_number(const std::string& text, const std::string& what, const std::string& expected) {
    char* end = nullptr;
    const double v = std::strtod(text.c_str(), &end);
    if (text.empty() || end != text.c_str() + text.size() || !std::isfinite(v))
        throw InputError(what + ": '" + text + "' is not " + expected);
    return v;
}

// "dx,dy,dz": exactly three finite numbers.
std::array<double, 3> parse_vector3(const std::string& text, const std::string& what) {
    std::array<double, 3> v{};
    size_t start = 0;
    for (int k = 0; k < 3; ++k) {
        const size_t comma = text.find(',', start);
        if ((k < 2) == (comma == std::string::npos)) throw InputError(what + ": '" + text + "' is not a vector dx,dy,dz");
        v[k] = parse_number(text.substr(start, k < 2 ? comma - start : std::string::npos), what, "a vector dx,dy,dz");
        start = comma + 1;
    }
    return v;
}

serve::Edit geometry_edit(serve::EditKind kind, const std::vector<std::string>& values) {
    const std::string what = option_text(serve::edit_name(kind), values);
    serve::Edit e;
    e.kind = kind;
    e.label = (int)parse_integer(values[0], what, "a label (an object id 1..K)");
    if (kind == serve::EditKind::Move || kind == serve::EditKind::Duplicate) {
        e.offset = parse_vector3(values[1], what);
        for (double d : e.offset)
            if (std::abs(d) > kMaxOffset)
                throw InputError(what + ": offsets must lie within +-" + std::to_string((int)kMaxOffset) +
                                 " model units (the image spans -1..1)");
    }
    if (kind == serve::EditKind::Scale) {
        e.factor = parse_number(values[1], what, "a scale factor");
        if (!(e.factor > 0)) throw InputError(what + ": the scale factor must be > 0");
        if (e.factor < 1 / kMaxFactor || e.factor > kMaxFactor) throw InputError(what + ": the scale factor must lie in [0.0001, 10000]");
    }
    return e;
}

serve::Edit appearance_edit(const std::vector<std::string>& values) {
    serve::Edit e;
    e.kind = serve::EditKind::Appearance;
    e.frame = (int)parse_integer(values[0], option_text("appearance", values), "a frame number");
    e.image = values[1];
    return e;
}

// --mask and --steps set the --appearance just before them.
serve::Edit& last_appearance(std::vector<serve::Edit>& edits, const std::string& what) {
    if (edits.empty() || edits.back().kind != serve::EditKind::Appearance)
        throw InputError(what + " must follow the --appearance FRAME EDITED.png it belongs to");
    return edits.back();
}

// The values of one occurrence of an option: every option here takes a fixed number of values per
// occurrence (CLI11 refuses fewer), and CLI11's parse order lists the option once per value.
size_t values_per_occurrence(const CLI::Option* o) { return (size_t)std::max(1, o->get_type_size_max()); }

// The edits in command-line order.
std::vector<serve::Edit> edits_in_order(const CLI::App* cmd, const EditArgs& a) {
    std::vector<serve::Edit> edits;
    std::map<const CLI::Option*, size_t> taken;  // values of each option seen so far in the parse order
    for (const CLI::Option* o : cmd->parse_order()) {
        const size_t per = values_per_occurrence(o), at = taken[o]++;
        if (at % per != 0) continue;  // a later value of an occurrence already read
        const auto& r = o->results();
        if (at + per > r.size()) throw InputError(o->get_name() + " takes " + std::to_string(per) + " values");
        const std::vector<std::string> values(r.begin() + at, r.begin() + at + per);
        if (o == a.mask_opt) {
            serve::Edit& e = last_appearance(edits, "--mask " + values[0]);
            if (!e.mask.empty()) throw InputError("--mask " + values[0] + ": this --appearance already has a mask");
            e.mask = values[0];
        } else if (o == a.steps_opt) {
            serve::Edit& e = last_appearance(edits, "--steps " + values[0]);
            e.steps = (int)parse_integer(values[0], "--steps", "a number of steps");
            if (e.steps < 1 || e.steps > kMaxSteps) throw InputError("--steps " + values[0] + ": use 1.." + std::to_string(kMaxSteps));
        } else if (const auto it = a.kind_of.find(o); it != a.kind_of.end()) {
            edits.push_back(it->second == serve::EditKind::Appearance ? appearance_edit(values) : geometry_edit(it->second, values));
        }
    }
    if (edits.empty()) throw InputError("no edit given: use --remove, --keep, --move, --scale, --duplicate or --appearance");
    return edits;
}

// MODEL2 may be new or an empty folder; with --force, also a model folder (replaced), nothing else.
bool check_output(const fs::path& out, bool force) {
    return io::check_output_folder(out, force, {"model.json"}, "-o", "a model folder");
}

// An appearance edit's images, read and checked against the model.
serve::AppearanceInput read_appearance(const serve::Edit& e, const ModelConfig& c, const std::string& scene) {
    const std::string what = "--appearance " + std::to_string(e.frame) + " " + e.image;
    if (e.frame < 0 || e.frame >= c.frames)
        throw InputError(what + ": frame " + std::to_string(e.frame) + " is outside the clip (0.." + std::to_string(c.frames - 1) + ")");
    serve::AppearanceInput in;
    in.frame = e.frame;
    in.edited = serve::read_edit_image(e.image, c.width, c.height);
    if (!e.mask.empty()) in.mask = serve::read_edit_mask(e.mask, c.width, c.height);
    else in.scene_frame = serve::read_scene_frame(scene, e.frame, c.width, c.height);
    return in;
}

nlohmann::json source_fit_record(const std::string& model_dir) {
    std::ifstream in(fs::path(model_dir) / "model.json");
    try {
        const auto j = nlohmann::json::parse(in);
        if (j.contains("fit") && j["fit"].is_object()) return j["fit"];
    } catch (const std::exception&) {
    }
    return nlohmann::json::object();
}

std::string absolute_text(const std::string& p) { return fs::absolute(p).lexically_normal().string(); }

nlohmann::json appearance_record(const serve::AppearanceReport& r, bool masked) {
    return {{"region", masked ? "mask" : (r.used_scene ? "differs from render and scene" : "differs from render")},
            {"region_pixels", r.region_pixels},
            {"gaussians", r.selected},
            {"region_rmse_before", r.region_rmse_before},
            {"region_rmse_after", r.region_rmse_after},
            {"outside_rmse_after", r.outside_rmse_after}};
}

// Applies the edits in order; returns their records (the edit, what it touched, the count after it).
nlohmann::json apply_edits(HostModel& m, const std::vector<serve::Edit>& edits,
                           const std::vector<serve::AppearanceInput>& inputs, const EditArgs& a) {
    std::unique_ptr<Runtime> rt;
    nlohmann::json records = nlohmann::json::array();
    for (size_t k = 0; k < edits.size(); ++k) {
        const serve::Edit& e = edits[k];
        nlohmann::json r = e.to_json();
        if (e.is_geometry()) {
            r["gaussians"] = serve::apply_geometry_edit(m, e);
        } else {
            if (!rt) rt = std::make_unique<Runtime>(a.device);
            serve::AppearanceOptions o;
            o.steps = e.steps;
            r.update(appearance_record(serve::edit_appearance(*rt, m, inputs[k], o), !e.mask.empty()));
        }
        r["gaussians_after"] = m.count;
        if (!a.quiet) {
            const std::string what = e.is_geometry() ? "label " + std::to_string(e.label) : "frame " + std::to_string(e.frame);
            std::fprintf(stderr, "edit: %s %s: %zu Gaussians (%zu in the model)\n", serve::edit_name(e.kind), what.c_str(),
                         r["gaussians"].get<size_t>(), m.count);
        }
        records.push_back(r);
    }
    return records;
}

// Writes MODEL2 whole: beside its place, then renamed (a replaced model folder goes just before).
void write_edited_model(const EditArgs& a, const HostModel& m, const nlohmann::json& record) {
    fs::path out = fs::absolute(a.output).lexically_normal();
    if (!out.has_filename()) out = out.parent_path();  // "MODEL2/": the folder itself
    io::StagedFolder staged(out);
    save_model(staged.path().string(), m, &record);
    staged.commit("edited model", check_output(out, a.force));
}

int run_edit(const CLI::App* cmd, const EditArgs& a) {
    const std::vector<serve::Edit> edits = edits_in_order(cmd, a);
    check_output(a.output, a.force);
    const std::string src = model_folder(a.model);
    HostModel m = load_model(src);
    serve::check_edit_labels(m, edits);
    const std::string scene = fitted_scene_folder(a.model);
    std::vector<serve::AppearanceInput> inputs(edits.size());
    for (size_t k = 0; k < edits.size(); ++k)
        if (!edits[k].is_geometry()) inputs[k] = read_appearance(edits[k], m.config, scene);

    nlohmann::json record = source_fit_record(src);
    nlohmann::json all = record.contains("edits") && record["edits"].is_array() ? record["edits"] : nlohmann::json::array();
    for (auto& r : apply_edits(m, edits, inputs, a)) all.push_back(r);
    record["edits"] = all;
    record["edited_from"] = absolute_text(src);
    if (!scene.empty()) record["scene"] = absolute_text(scene);
    else record.erase("scene");
    write_edited_model(a, m, record);
    if (!a.quiet) std::fprintf(stderr, "edit: wrote %s (%zu Gaussians)\n", a.output.c_str(), m.count);
    return 0;
}

CLI::Option* add_edit_option(CLI::App* cmd, EditArgs& a, serve::EditKind kind, std::vector<std::string>& values,
                             int count, const std::string& type, const std::string& help) {
    // `count` strings per occurrence, all required; any number of occurrences.
    CLI::Option* o = cmd->add_option(std::string("--") + serve::edit_name(kind), values, help)->type_size(count)->expected(1);
    o->take_all()->type_name(type);
    a.kind_of[o] = kind;
    return o;
}

}  // namespace

void add_edit_command(CLI::App& app, Action& action) {
    auto* cmd = app.add_subcommand("edit", "Edit a fitted model by label (remove, keep, move, scale, duplicate) or "
                                           "propagate a one-frame appearance edit; writes a new model folder");
    static EditArgs a;
    using serve::EditKind;
    cmd->add_option("model", a.model, "Fit folder (MODEL_DIR) or its model/ folder")->required();
    cmd->add_option("-o,--output", a.output, "The edited model folder to write")->required();
    add_edit_option(cmd, a, EditKind::Remove, a.remove, 1, "L", "Remove object L's Gaussians (L: mask id 1..K)");
    add_edit_option(cmd, a, EditKind::Keep, a.keep, 1, "L", "Keep only object L's Gaussians");
    add_edit_option(cmd, a, EditKind::Move, a.move, 2, "L DX,DY,DZ", "Move object L by DX,DY,DZ (NDC x, y; depth z) at every time");
    add_edit_option(cmd, a, EditKind::Scale, a.scale, 2, "L S", "Scale object L by S > 0 about its centroid at every time");
    add_edit_option(cmd, a, EditKind::Duplicate, a.duplicate, 2, "L DX,DY,DZ", "Append a copy of object L moved by DX,DY,DZ");
    add_edit_option(cmd, a, EditKind::Appearance, a.appearance, 2, "FRAME EDITED.png",
                    "Frame FRAME as repainted (working size); re-fits the colours drawn where it changed");
    a.mask_opt = cmd->add_option("--mask", a.mask, "The edited region of the --appearance before it (non-zero pixels)")
                     ->expected(1)
                     ->take_all()
                     ->type_name("M.png");
    a.steps_opt = cmd->add_option("--steps", a.steps, "Adam steps of the --appearance before it (default 300)")
                      ->expected(1)
                      ->take_all()
                      ->type_name("N");
    cmd->add_flag("--force", a.force, "Replace MODEL2 when it is an existing model folder");
    cmd->add_flag("-q,--quiet", a.quiet, "No progress output");
    add_device_option(cmd, a.device);
    cmd->callback([&action, cmd] {
        action = [cmd] { return run_edit(cmd, a); };
    });
}

}  // namespace vgr::app
