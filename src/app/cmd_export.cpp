// Owns: `vgr export MODEL --ply OUT.ply [--time T]` and `vgr export MODEL --ply-sequence DIR [--times A:B:STEP]`
// — the command-line face of src/serve/ply_export.hpp (host only, no device).
#include <cstdio>

#include "app/cli_util.hpp"
#include "app/commands.hpp"
#include "host/errors.hpp"
#include "io/paths.hpp"
#include "model/model.hpp"
#include "serve/ply_export.hpp"

namespace vgr::app {

namespace {

struct ExportArgs {
    std::string model, ply, time = "0", sequence, times;
    double box_scale = 1.0;
    bool force = false, quiet = false;
    CLI::Option *time_opt = nullptr, *times_opt = nullptr;
};

// Exactly one output, each with its own time option.
void check_outputs(const ExportArgs& a) {
    if (a.ply.empty() == a.sequence.empty()) throw InputError("give exactly one of --ply FILE and --ply-sequence DIR");
    if (!a.ply.empty() && io::lower_extension(a.ply) != ".ply") throw InputError("--ply " + a.ply + ": use a .ply file name");
    if (!a.ply.empty() && a.times_opt->count()) throw InputError("--times goes with --ply-sequence; use --time T with --ply");
    if (!a.sequence.empty() && a.time_opt->count()) throw InputError("--time goes with --ply; use --times A:B:STEP with --ply-sequence");
    if (!(a.box_scale > 0 && a.box_scale <= 1e6)) throw InputError("--box-scale must be a positive number, at most 1e6");
}

// The one frame time of --time (a number within the clip; no range).
double single_time(const std::string& text, int frames) {
    if (text.find(':') != std::string::npos) throw InputError("--time '" + text + "' takes one frame number (use --ply-sequence for a range)");
    return parse_times(text, "--time", frames).front();
}

int export_one(const ExportArgs& a, const HostModel& m) {
    const double t = single_time(a.time, m.config.frames);
    serve::write_ply(a.ply, m, t, a.box_scale);
    if (!a.quiet)
        std::fprintf(stderr, "export: %zu Gaussians at frame %g (tau %.4f) -> %s\n", m.count, t, m.config.tau(t), a.ply.c_str());
    return 0;
}

int export_sequence(const ExportArgs& a, const HostModel& m) {
    const std::vector<double> times = parse_times(a.times, "--times", m.config.frames);
    serve::write_ply_sequence(a.sequence, m, times, a.box_scale, a.force);
    if (!a.quiet)
        std::fprintf(stderr, "export: %zu PLY files (frames %g to %g), %zu Gaussians each -> %s\n", times.size(), times.front(),
                     times.back(), m.count, a.sequence.c_str());
    return 0;
}

}  // namespace

void add_export_command(CLI::App& app, Action& action) {
    auto* cmd = app.add_subcommand("export", "Standard 3DGS PLY files of a fitted model at a time (host only)");
    static ExportArgs a;
    cmd->add_option("model", a.model, "Fit folder (MODEL_DIR) or its model/ folder")->required();
    cmd->add_option("--ply", a.ply, "PLY file to write: the Gaussians at --time");
    a.time_opt = cmd->add_option("--time", a.time, "Frame time of --ply, fractional allowed, 0..frames-1")->capture_default_str();
    cmd->add_option("--ply-sequence", a.sequence, "Folder to create with one PLY per time of --times, and times.json");
    a.times_opt = cmd->add_option("--times", a.times, "Times of --ply-sequence: A:B:STEP, A:B or A (default: every frame)");
    cmd->add_option("--box-scale", a.box_scale, "Multiply positions and scales of the metric box by this")->capture_default_str();
    cmd->add_flag("--force", a.force, "Replace a --ply-sequence folder that exists and is not empty");
    cmd->add_flag("-q,--quiet", a.quiet, "No summary line");
    cmd->callback([&action] {
        action = [] {
            check_outputs(a);
            const HostModel m = load_model(model_folder(a.model));
            if (m.count == 0) throw InputError("the model holds no Gaussian to export");
            return a.ply.empty() ? export_sequence(a, m) : export_one(a, m);
        };
    });
}

}  // namespace vgr::app
