// Owns: `vgr track MODEL -o TRACKS` — the command-line face of src/eval/track_model.hpp: queries from a CSV,
// a TAP-Vid .npz or a dense grid, tracks to CSV or .npz, optionally a video of the tracks.
#include <chrono>
#include <cmath>
#include <cstdio>
#include <filesystem>

#include "app/cli_util.hpp"
#include "app/commands.hpp"
#include "eval/track_model.hpp"
#include "eval/track_viz.hpp"
#include "host/errors.hpp"
#include "host/runtime.hpp"
#include "io/paths.hpp"
#include "io/video_writer.hpp"
#include "model/model.hpp"

namespace vgr::app {


eval::OcclusionRule parse_occlusion_rule(const std::string& s) {
    if (s == "alpha") return eval::OcclusionRule::Alpha;
    if (s == "background") return eval::OcclusionRule::Background;
    if (s == "median") return eval::OcclusionRule::Median;
    throw InputError("--occlusion '" + s + "': use alpha, background or median");
}

eval::Blend parse_blend(const std::string& s) {
    if (s == "mean") return eval::Blend::Mean;
    if (s == "median") return eval::Blend::Median;
    if (s == "trimmed") return eval::Blend::Trimmed;
    throw InputError("--blend '" + s + "': use trimmed, median or mean");
}

void add_readout_options(CLI::App* cmd, eval::TrackOptions& o, std::string& occlusion, std::string& blend) {
    occlusion = eval::occlusion_rule_name(o.rule);
    blend = eval::blend_name(o.blend);
    cmd->add_option("--occlusion", occlusion, "Occlusion rule: alpha (depth of what is drawn), background, or median (depth where half the weight is drawn)")->capture_default_str();
    cmd->add_option("--margin", o.margin, "Occluded when behind the rendered depth by more than this fraction of the depth span")
        ->capture_default_str();
    cmd->add_option("--min-share", o.min_share,
                    "Also occluded where less than this share of the weight drawn at the tracked position is the query's own "
                    "Gaussians (0: off)")
        ->capture_default_str();
    cmd->add_option("--min-surface-share", o.min_surface_share,
                    "Also occluded where less than this share of the weight drawn at the tracked position belongs to the "
                    "object (or background) the labels showed at the query (0: off)")
        ->capture_default_str();
    cmd->add_flag_function("--no-label-surface", [&o](int64_t) { o.label_surface = false; },
                  "Choose the surface a query pixel shows by depth alone, not by the model's label channels");
    cmd->add_option("--gate", o.gate,
                    "Average only the Gaussians within this fraction of the depth span of the surface a query pixel shows (< 0: all)")
        ->capture_default_str();
    cmd->add_option("--blend", blend,
                    "How the kept Gaussians' motions become the point's: trimmed (mean of those near their weighted median), "
                    "median, or mean (the paper's)")
        ->capture_default_str();
    cmd->add_option("--trim", o.trim,
                    "trimmed blend: average the motions within this fraction of the image's shorter side of their median")
        ->capture_default_str();
}

void check_readout_options(const std::string& occlusion, const std::string& blend, eval::TrackOptions& o) {
    o.rule = parse_occlusion_rule(occlusion);
    o.blend = parse_blend(blend);
    if (!(o.margin >= 0)) throw InputError("--margin must be >= 0");
    if (!(o.min_share >= 0 && o.min_share <= 1)) throw InputError("--min-share must be in [0, 1]");
    if (!(o.min_surface_share >= 0 && o.min_surface_share <= 1)) throw InputError("--min-surface-share must be in [0, 1]");
    if (!std::isfinite(o.gate)) throw InputError("--gate must be a number (< 0: all Gaussians)");
    if (!(o.trim > 0 && o.trim <= 1)) throw InputError("--trim must be in (0, 1] (a fraction of the image's shorter side)");
}

void add_track_command(CLI::App& app, Action& action) {
    auto* cmd = app.add_subcommand("track", "Dense point tracks read out of a fitted model");
    static std::string model, queries, output, size, viz, details, device, occlusion, blend;
    static eval::TrackOptions to;
    static int grid = 0, grid_frame = 0;
    static bool quiet = false;
    cmd->add_option("model", model, "Fit folder (MODEL_DIR) or its model/ folder")->required();
    cmd->add_option("--queries", queries, "Queries: CSV with header t,x,y, or a TAP-Vid .npz (query_points t,y,x)");
    cmd->add_option("--grid", grid, "Dense queries every N pixels of frame --grid-frame (instead of --queries)");
    cmd->add_option("--grid-frame", grid_frame, "Query frame of --grid")->capture_default_str();
    cmd->add_option("-o,--output", output, "Tracks to write: .csv (query,t,x,y,occluded) or .npz (TAP-Vid)")->required();
    cmd->add_option("--size", size, "Queries and tracks in this pixel size WxH instead of the model's working size");
    cmd->add_option("--viz", viz, "Also write a video of the tracks (.mp4, .avi, .mkv)");
    cmd->add_option("--details", details,
                    "Also write the evidence of every occlusion flag to this .csv: query,t,z,depth,behind,share,surface_share");
    add_readout_options(cmd, to, occlusion, blend);
    cmd->add_flag("-q,--quiet", quiet, "No progress output");
    add_device_option(cmd, device);
    cmd->callback([&action] {
        action = [] {
            const std::string oext = io::lower_extension(output);
            if (oext != ".csv" && oext != ".npz") throw InputError("-o " + output + ": use a .csv or .npz file name");
            if (queries.empty() == (grid <= 0)) throw InputError("give exactly one of --queries FILE and --grid N");
            check_readout_options(occlusion, blend, to);
            if (!details.empty() && io::lower_extension(details) != ".csv")
                throw InputError("--details " + details + ": use a .csv file name");
            if (!details.empty() && (details == output || details == viz))
                throw InputError("--details " + details + ": the same file as another output");
            if (!viz.empty() && !io::is_video_path(viz)) throw InputError("--viz " + viz + ": use a .mp4, .mov, .m4v, .avi or .mkv file name");
            const HostModel m = load_model(model_folder(model));
            const int W = m.config.width, H = m.config.height, T = m.config.frames;
            int qw = W, qh = H;
            if (!size.empty()) parse_size(size, "--size", qw, qh);
            eval::TrackSet q;
            if (!queries.empty()) {
                const std::string qext = io::lower_extension(queries);
                if (qext == ".csv") q = eval::read_queries_csv(queries);
                else if (qext == ".npz") q = eval::read_tracks_npz(queries, T);
                else throw InputError("--queries " + queries + ": use a .csv or .npz file");
                q.xy.clear();
                q.occluded.clear();
            } else {
                if (grid_frame < 0 || grid_frame >= T)
                    throw InputError("--grid-frame " + std::to_string(grid_frame) + " is outside the clip (0.." + std::to_string(T - 1) + ")");
                for (int y = grid / 2; y < qh; y += grid)
                    for (int x = grid / 2; x < qw; x += grid) q.queries.insert(q.queries.end(), {(float)grid_frame, (float)x, (float)y});
            }
            q.frames = T;
            q.width = qw;
            q.height = qh;
            if (q.size() == 0)
                throw InputError(queries.empty() ? "--grid " + std::to_string(grid) + " leaves no query point in a " + std::to_string(qw) +
                                                       "x" + std::to_string(qh) + " image"
                                                 : "--queries " + queries + " holds no query");
            eval::check_queries(q, T, qw, qh, queries.empty() ? "--grid" : queries);
            const eval::TrackSet qm = (qw == W && qh == H) ? q : q.scaled(W, H);
            Runtime rt(device);
            if (!quiet)
                std::fprintf(stderr, "track: %zu queries, %d frames at %dx%d, %zu Gaussians on %s\n", q.size(), T, W, H, m.count,
                             rt.device().label().c_str());
            std::vector<std::vector<float>> frames;
            const auto t0 = std::chrono::steady_clock::now();
            auto r = eval::track_model(rt, m, qm, to, viz.empty() ? nullptr : &frames);
            const double secs = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
            if (!viz.empty()) eval::write_track_video(viz, frames, W, H, r.tracks);
            if (!details.empty()) eval::write_readout_details_csv(details, r, to.rule);
            eval::TrackSet out = (qw == W && qh == H) ? r.tracks : r.tracks.scaled(qw, qh);
            out.queries = q.queries;  // exactly as given
            if (oext == ".csv") eval::write_tracks_csv(output, out);
            else eval::write_tracks_npz(output, out);
            if (!quiet) std::fprintf(stderr, "track: %zu tracks in %.2f s; wrote %s\n", out.size(), secs, output.c_str());
            return 0;
        };
    });
}

}  // namespace vgr::app
