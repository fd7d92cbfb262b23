// Owns: the fit loop of trainer.hpp — the checks before anything is written, initialisation or resume, the
// steps with their cadence (logging, densification, opacity resets, checkpoints by steps and by wall time),
// stopping at a signal, and the final evaluation and files.
// The pieces live beside it: fit_state (the device state and one step), the loss terms, densify,
// checkpoint and report.
#include "train/trainer.hpp"

#include <chrono>
#include <cstdlib>
#include <cstdio>
#include <filesystem>
#include <random>
#include <tuple>

#include "host/errors.hpp"
#include "host/memory_check.hpp"
#include "host/interrupt.hpp"
#include "io/atomic_file.hpp"
#include "train/checkpoint.hpp"
#include "train/fit_state.hpp"
#include "train/image_loss.hpp"
#include "train/occlusion_depth.hpp"
#include "train/report.hpp"

namespace vgr {
namespace fs = std::filesystem;

// What makes a folder a fit's output (one of these is there from the first step on), for --force.
constexpr const char* kFitFolderMarkers[] = {"log.jsonl", "model", "checkpoint", "checkpoint.old", "summary.json"};

bool output_folder_free(const std::string& dir, const std::string& scene_dir) {
    std::error_code ec;
    if (!fs::exists(dir, ec)) return true;
    if (!fs::is_directory(dir, ec)) return false;
    for (const auto& e : fs::directory_iterator(dir, ec)) {
        std::error_code eq;
        if (scene_dir.empty() || !fs::equivalent(e.path(), scene_dir, eq)) return false;
    }
    return !ec;
}

namespace {

// What a fit killed while writing its outputs may leave in its folder: the staged final model
// (.model.tmp-PID) and the temporaries of the files written through a rename (NAME.tmp...). A resumed fit
// removes them (another process id would not reuse them).
void remove_leftovers(const fs::path& out) {
    std::error_code ec;
    std::vector<fs::path> gone;
    for (const auto& e : fs::directory_iterator(out, ec)) {
        const std::string n = e.path().filename().string();
        bool left = n.rfind(".model.tmp-", 0) == 0;
        for (const char* f : {"log.jsonl.tmp", "loss.png.tmp", "render_mid.png.tmp", "summary.json.tmp"})
            left = left || n.rfind(f, 0) == 0;
        if (left) gone.push_back(e.path());
    }
    for (const auto& p : gone) fs::remove_all(p, ec);
}

}  // namespace

bool check_fit_output(const std::string& dir, const std::string& scene_dir, bool resume, bool force) {
    const fs::path out = fs::absolute(dir);
    std::error_code ec;
    if (resume && force)
        throw InputError("--force and --resume do not go together: --resume continues the fit in " + out.string() +
                         ", --force replaces it");
    if (resume || output_folder_free(out.string(), scene_dir)) return false;
    if (!force)
        throw InputError("output folder " + out.string() +
                         " exists and is not empty (use --resume to continue a fit, --force to replace it)");
    bool fit_folder = false;
    for (const char* m : kFitFolderMarkers) fit_folder = fit_folder || fs::exists(out / m, ec);
    if (!fit_folder || !fs::is_directory(out, ec))
        throw InputError("--force replaces only a fit's folder, and " + out.string() +
                         " holds none of log.jsonl, model, checkpoint, checkpoint.old, summary.json");
    return true;
}

FitSummary fit(const FitOptions& o) {
    using clock = std::chrono::steady_clock;
    const auto t_start = clock::now();
    const TrainConfig& cfg = o.config;
    cfg.validate();
    if (o.output_dir.empty()) throw InputError("fit needs an output folder (-o MODEL_DIR)");
    const fs::path out = fs::absolute(o.output_dir);
    std::error_code ec;
    // Everything is checked before the output folder is created or anything computed: the output folder
    // and, on resume, the checkpoint (found, its options compared), then the device and the scene.
    fs::path ckpt_dir;
    std::string resume_note;
    nlohmann::json ckpt_state;
    const bool replace = check_fit_output(out.string(), o.scene_dir, o.resume, o.force);
    if (o.resume) {
        ckpt_dir = find_checkpoint(out, &resume_note);
        ckpt_state = read_checkpoint_state(ckpt_dir);
        check_resume_config(checkpoint_config(ckpt_state, ckpt_dir), cfg);
    }
    if (o.resume && ckpt_state.at("step").get<int>() > cfg.iters)
        throw InputError("--resume: " + (ckpt_dir / "state.json").string() + " is at step " + ckpt_state.at("step").dump() +
                         ", beyond the fit's " + std::to_string(cfg.iters) + " iterations");
    Scene scene = load_scene(o.scene_dir);  // the files first: cheaper than starting the device
    const nlohmann::json scene_id = scene_identity(o.scene_dir, scene);
    Runtime rt(o.device);
    const ModelConfig mc = model_config(scene, cfg);
    {  // the fit's arrays (parameters, gradients, two Adam moments, the engine's per-Gaussian scratch) must fit
        const double per = 4.0 * (14 + 3 * mc.nb() + 4 * mc.nb_rot() + mc.attributes()) * 4 + 128;
        const double n = o.resume ? ckpt_state.at("gaussians").get<double>() : (double)cfg.init_gaussians;
        const std::string what = o.resume ? "--resume with " + std::to_string((long long)n) + " Gaussians"
                                          : "--init-gaussians " + std::to_string(cfg.init_gaussians);
        check_device_memory(rt.device(), n * per, what);
        check_host_memory(n * per / 4, what);
    }
    Checkpoint resume_from;
    if (o.resume) {
        check_resume_scene(ckpt_state, scene_id, o.scene_dir);
        resume_from = read_checkpoint(ckpt_dir);
        // The checkpoint's model must be the one its options make (not another fit's).
        const ModelConfig& got = resume_from.model.config;
        const std::tuple<const char*, int, int> fields[] = {
            {"P", got.P, mc.P}, {"L", got.L, mc.L}, {"L_rot", got.rot_terms(), mc.rot_terms()},
            {"labels", got.labels, mc.labels}, {"features", got.features, mc.features}};
        for (const auto& [k, a, b] : fields)
            if (a != b)
                throw InputError("--resume: the checkpoint's model has " + std::string(k) + "=" + std::to_string(a) +
                                 ", its options and the scene make " + k + "=" + std::to_string(b) +
                                 ": the checkpoint does not belong together");
    }
    auto say = [&](const std::string& s) {
        if (!o.quiet) std::fprintf(stderr, "fit: %s\n", s.c_str());
    };
    say("scene " + o.scene_dir + ": " + std::to_string(scene.frames) + " frames at " + std::to_string(scene.width) + "x" +
        std::to_string(scene.height) + " on " + rt.device().label());
    if (cfg.labels_attached && cfg.use_labels && mc.labels > kMaxAttached)
        say("note: " + std::to_string(mc.labels) + " objects, more than the " + std::to_string(kMaxAttached) +
            " label channels the engine blends with opacity attached: the label loss moves label values only");
    if (cfg.use_depth && cfg.depth_from_masks && layered_depth_from_masks(scene, cfg.depth_occluders))
        say(std::string("no depth prior: a layered depth from the masks (objects in front of the background") +
            (cfg.depth_occluders ? ", occluders the masks show in front of the objects)" : ")") +
            (cfg.mask_depth_loss ? ""
             : cfg.w_mask_depth > 0 ? "; the rendered depth held at its layers (w_mask_depth)"
                                    : " for the initial depths; no depth loss on it (mask_depth_loss, w_mask_depth)"));
    else if (OcclusionDepthStats od; cfg.use_depth && cfg.depth_from_occlusions && layered_depth_from_occlusions(scene, &od))
        say("no depth prior and no masks: a layered depth from the motion prior's occlusions for the initial depths (" +
            std::to_string(od.events) + " occlusions of " + std::to_string(od.tracks) + " tracks, " +
            std::to_string(od.ordered) + " tracks ordered; of " + std::to_string(od.pairs) + " pairs " +
            std::to_string(od.kept) + " kept, " + std::to_string(od.contradicted) + " contradicted; links " +
            std::to_string(od.links) + ")");
    else if (!scene.has_depth() || !cfg.use_depth)
        say("warning: no depth term (no depth prior and no masks, or --no-depth): which surface is in front is learned "
            "from the frames alone");

    std::mt19937 rng(cfg.seed);
    std::vector<int> order;
    int start = 0;
    std::string how;
    HostModel init;
    if (o.resume) {
        if (!resume_note.empty()) say(resume_note);
        init = std::move(resume_from.model);
        start = resume_from.step;
        rng = resume_from.rng;
        order = resume_from.order;
        how = resume_from.how;
        say("resuming at step " + std::to_string(start) + " with " + std::to_string(init.count) + " Gaussians");
    } else {
        init = initialise_model(rt, scene, cfg, &how);
        say("initialised from " + how);
    }
    FitState st(rt, scene, cfg, init);
    // Whichever way fit() leaves (an error such as the numerical guard's, a signal, or the end), the queue is
    // finished before the fit state is destroyed: a transfer still in flight writes into host memory the
    // state owns (the engine's non-blocking read of the intersection count), and the driver's worker thread
    // wrote into the freed engine when the guard stopped a fit (ASan, scripts/sanitize.sh).
    struct FinishQueue {
        Runtime& rt;
        ~FinishQueue() {
            try {
                rt.finish();
            } catch (...) {  // a destructor never throws; the error in flight is the one to report
            }
        }
    } finish_before_state{rt};
    if (o.resume) restore_checkpoint(rt, st, resume_from);

    // The output folder, once everything is checked and initialised. log.jsonl: appended on resume (lines
    // past the checkpoint's step are dropped first). A fit's folder replaced with --force is emptied here,
    // all but the scene being fitted when it lies inside.
    if (replace) {
        std::vector<fs::path> gone;
        for (const auto& e : fs::directory_iterator(out, ec)) {
            std::error_code eq;
            if (o.scene_dir.empty() || !fs::equivalent(e.path(), o.scene_dir, eq)) gone.push_back(e.path());
        }
        for (const auto& p : gone) {
            fs::remove_all(p, ec);
            if (ec) throw InputError("--force: cannot remove " + p.string() + ": " + ec.message());
        }
    }
    fs::create_directories(out, ec);
    if (ec) throw InputError("cannot create " + out.string() + ": " + ec.message());
    if (o.resume) remove_leftovers(out);
    FitLog log(out, o.resume, start);

    const auto t_loop = clock::now();
    const double loop_seconds_before = o.resume ? resume_from.seconds : 0.0;
    auto train_seconds_now = [&] {
        return loop_seconds_before + std::chrono::duration<double>(clock::now() - t_loop).count();
    };
    // Checkpoints every checkpoint_every steps and every checkpoint_minutes of wall time.
    auto last_checkpoint = clock::now();
    // The numerical guard (FitState::numeric_problem): the fit stops on NaN or Inf in a loss term, a gradient
    // or a parameter, before anything it computed since is written; the last checkpoint stays as it was.
    int checkpoint_step = o.resume ? start : -1, good_step = start;
    auto numeric_stop = [&](const std::string& problem, int step) {
        log.close();
        throw NumericalError("fit stopped at step " + std::to_string(step) + ": " + problem +
                             (problem.find("first at step") == std::string::npos
                                  ? " (after step " + std::to_string(good_step) + ")"
                                  : std::string()) +
                             (checkpoint_step >= 0 ? "; the checkpoint of step " + std::to_string(checkpoint_step) +
                                                         " is intact (--resume continues from it)"
                                                   : "; no checkpoint was written") +
                             ". Lower the learning rates or check the priors for NaN/Inf");
    };
    auto save_checkpoint = [&](int step) {
        if (const auto p = st.numeric_problem_now(); !p.empty()) numeric_stop(p, step);
        write_checkpoint(rt, st, out, step, rng, order, cfg, how, train_seconds_now(), scene_id);
        last_checkpoint = clock::now();
        checkpoint_step = step;
    };
    auto checkpoint_due = [&](int done) {
        if (done % cfg.checkpoint_every == 0) return true;
        return cfg.checkpoint_minutes > 0 &&
               std::chrono::duration<double>(clock::now() - last_checkpoint).count() >= 60.0 * cfg.checkpoint_minutes;
    };
    bool progress_shown = false;

    // The loss terms of a logged step are read without waiting: requested after the step, written to the log
    // at the next logged step (or before a checkpoint or the end).
    bool pending = false;
    int pending_step = 0, overflows_told = 0;
    auto flush_losses = [&](bool print) {
        if (!pending) return;
        const auto v = st.losses();
        pending = false;
        if (const auto p = st.numeric_problem(); !p.empty()) numeric_stop(p, pending_step);
        good_step = pending_step;
        // Overflowed renders are logged, not only counted (stderr; the total goes to summary.json).
        if (st.render_overflows() > overflows_told && !o.quiet) {
            if (progress_shown) std::fprintf(stderr, "\n");
            std::fprintf(stderr,
                         "vgr fit: %d render(s) by step %d overflowed the intersection buffers (some Gaussian-tile "
                         "entries of those steps dropped); the capacity has grown\n",
                         st.render_overflows() - overflows_told, pending_step);
        }
        overflows_told = st.render_overflows();
        log.add(pending_step, v, st.count(), train_seconds_now());
        if (print && !o.quiet) {
            const double done = pending_step - start;
            const double rate = done / std::max(1e-9, std::chrono::duration<double>(clock::now() - t_loop).count());
            print_progress(pending_step, cfg.iters, rate, v, st.count());
            progress_shown = true;
        }
    };

    // Test hook of the numerical guard: VGR_TEST_NAN_AT_STEP=S makes a colour NaN after step S.
    const char* nan_env = std::getenv("VGR_TEST_NAN_AT_STEP");
    const int nan_at = nan_env ? std::atoi(nan_env) : -1;
    for (int it = start; it < cfg.iters; ++it) {
        st.step(it, rng, order);
        const int done = it + 1;
        if (done == nan_at) st.poison(Group::Colors);
        if (done % cfg.log_every == 0 || done == cfg.iters) {
            flush_losses(done % cfg.progress_every < cfg.log_every);
            st.request_losses();
            pending = true;
            pending_step = done;
        }
        if (done >= cfg.densify_from && done < st.densify_until() && done % cfg.densify_every == 0) st.densify(done);
        if (cfg.opacity_reset_every > 0 && done % cfg.opacity_reset_every == 0 && done < st.densify_until())
            st.reset_opacity(done);
        if (done == cfg.iters) break;
        bool saved = false;
        if (checkpoint_due(done)) {
            flush_losses(false);
            save_checkpoint(done);
            saved = true;
        }
        // Stopped by a signal (the handler only sets the flag) or the caller: a checkpoint of this step, and
        // nothing else written.
        const int sig = interrupt_signal();
        if (sig != 0 || (o.stop && o.stop(done))) {
            if (!saved) {
                flush_losses(false);
                save_checkpoint(done);
            }
            log.close();
            if (progress_shown) std::fprintf(stderr, "\n");
            throw Interrupted("vgr fit: interrupted at step " + std::to_string(done) +
                                  "; checkpoint written, resume with --resume",
                              sig);
        }
    }
    flush_losses(true);
    if (const auto p = st.numeric_problem_now(); !p.empty()) numeric_stop(p, cfg.iters);
    if (!o.quiet) std::fprintf(stderr, "\n");
    log.close();
    const double train_seconds = train_seconds_now();

    std::vector<double> per_frame;
    const auto [psnr, ssim] = st.evaluate(&per_frame);
    const HostModel final_model = download_model(rt, st.params(), st.model_config());
    nlohmann::json fitinfo = {{"iterations", cfg.iters}, {"init", how}, {"config", cfg.to_json()}};
    {  // the final model: staged beside model/ and renamed (a resumed finished fit replaces its model)
        io::StagedFolder staged(out / "model");
        save_model(staged.path().string(), final_model, &fitinfo);
        fs::remove_all(out / "model", ec);
        staged.commit("model");
    }
    save_checkpoint(cfg.iters);
    write_curve(out / "loss.png", log.curve());
    write_preview(out / "render_mid.png", st.render(scene.frames / 2), scene.width, scene.height);  // the middle frame
    FitSummary sum;
    sum.psnr = psnr;
    sum.ssim = ssim;
    sum.seconds = std::chrono::duration<double>(clock::now() - t_start).count();
    sum.iterations = cfg.iters;
    sum.gaussians = st.count();
    sum.device = rt.device().name;
    sum.render_overflows = st.render_overflows();
    write_summary(out, sum, train_seconds, rt.device(), o.scene_dir, scene, how, per_frame, cfg);
    say("PSNR " + fmt("%.2f", psnr) + " dB, SSIM " + fmt("%.4f", ssim) + ", " + std::to_string(sum.gaussians) +
        " Gaussians, " + duration(sum.seconds) + "; wrote " + out.string());
    return sum;
}

}  // namespace vgr
