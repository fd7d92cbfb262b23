// Owns: the bad-input table of issue 11 — every subcommand given corrupt, truncated or missing files, broken
// priors, scene folders, model folders and checkpoints, absurd options, an unknown device, a kernel that does
// not build and a request larger than the device: each case a `vgr` process that must end with exit code 1 or
// 2 (not a signal, not a timeout), print exactly one line holding the expected text, and leave its folder as
// it was (no output, no temporary). The cases are one table per subcommand group; docs/bad-input.md is that
// table, checked row by row here (VGR_WRITE_BAD_INPUT_DOC=1 rewrites it from the cases).
#include <algorithm>
#include <chrono>
#include <cstdio>
#include <cstdlib>
#include <filesystem>
#include <functional>
#include <map>
#include <set>
#include <sstream>
#include <string>
#include <sys/wait.h>
#include <vector>

#include <nlohmann/json.hpp>

#include "bad_input_files.hpp"
#include "eval/synth.hpp"
#include "io/npz.hpp"
#include "prep/flow.hpp"
#include "prep/flow_eval.hpp"
#include "prep/prep.hpp"
#include "scratch_dir.hpp"
#include "train/trainer.hpp"

#include "doctest/doctest.h"

using namespace vgr;
using namespace vgr::test;
namespace fs = std::filesystem;
using nlohmann::json;

namespace {

// --- the fixtures ----------------------------------------------------------------------------------

// The valid inputs the broken ones are copied from: a `vgr synth layers` clip of 32x24 and 4 frames (syn/),
// prepared (scene/), and fitted for 5 steps (fit/, with its final checkpoint) when a group needs a model.
struct Fixture {
    fs::path base, syn, scene, fit;
    Fixture(const std::string& tag, bool with_fit) {
        base = scratch_dir("bad-" + tag);
        syn = base / "syn", scene = base / "scene", fit = base / "fit";
        eval::SynthOptions so;
        so.width = 32, so.height = 24, so.frames = 4, so.seed = 1;
        eval::write_synth(so, syn.string());
        prep::PrepOptions po;
        po.input = syn.string();
        po.output = scene.string();
        po.quiet = true;
        prep::run_prep(po);
        if (!with_fit) return;
        FitOptions fo;
        fo.scene_dir = scene.string();
        fo.output_dir = fit.string();
        fo.quiet = true;
        TrainConfig& c = fo.config;
        c.iters = 5, c.P = 1, c.L = 1, c.init_gaussians = 200, c.max_gaussians = 400, c.densify_from = 1000;
        c.arap_nodes = 16, c.log_every = 5, c.checkpoint_every = 1000, c.checkpoint_minutes = 0;
        vgr::fit(fo);
        // Five steps teach no labels: the first half of the Gaussians is made to carry label 1 (for the edits).
        const fs::path attr = fit / "model" / "attributes.npy";
        io::NpyArray a = io::read_npy(attr.string());
        REQUIRE(a.shape.size() == 2);
        for (size_t i = 0; i < a.shape[0] / 2; ++i) a.data[i * a.shape[1]] = 1.f;
        const std::string b = io::npy_bytes("<f4", a.shape, a.data.data(), a.data.size() * 4);
        put_bytes(attr, b);
        edit_json(fit / "model" / "model.json", [&](json& j) { j["arrays"]["attributes"]["crc32"] = io::crc32_hex(io::crc32_of(b)); });
    }
    ~Fixture() {
        std::error_code ec;
        fs::remove_all(base, ec);
    }
};

// Where a case runs: its own empty folder `d` beside the fixtures.
struct Ctx {
    fs::path d, syn, scene, fit, model, src;
};

using Setup = std::function<void(const Ctx&)>;

struct Case {
    std::string input;   // what is wrong (the table's column)
    std::string args;    // after `vgr`; {d} {syn} {scene} {fit} {model} {src} are replaced by the paths
    std::string needle;  // text the one line must hold
    std::string out;     // a path that must not exist afterwards ("" when the command writes nothing)
    Setup setup;         // files to make in {d} first
    std::string env;     // NAME=VALUE ... for the command
};

struct Group {
    std::string name;  // ids are NAME-01, NAME-02, ...
    bool needs_fit;
    std::vector<Case> cases;
};

std::string expand(std::string s, const Ctx& x) {
    const std::vector<std::pair<std::string, std::string>> subs = {
        {"{d}", x.d.string()},         {"{syn}", x.syn.string()},     {"{scene}", x.scene.string()},
        {"{fit}", x.fit.string()},     {"{model}", x.model.string()}, {"{src}", x.src.string()}};
    for (const auto& [k, v] : subs)
        for (size_t at = s.find(k); at != std::string::npos; at = s.find(k, at + v.size())) s.replace(at, k.size(), v);
    return s;
}

// Every path under `dir` with its size (folders with -1): what a refused command must leave as it was.
std::map<std::string, long long> listing(const fs::path& dir) {
    std::map<std::string, long long> m;
    std::error_code ec;
    for (auto it = fs::recursive_directory_iterator(dir, ec); it != fs::recursive_directory_iterator(); it.increment(ec)) {
        const fs::path rel = fs::relative(it->path(), dir, ec);
        m[rel.string()] = it->is_directory(ec) ? -1 : (long long)it->file_size(ec);
    }
    return m;
}

// `vgr ARGS` with ENV, started: at most 60 s and 12 GB of address space, stdout and stderr into the pipe.
// Without Mesa's rusticl device (which tests/main.cpp exposes): no check here depends on which devices there
// are, and starting it costs every command that lists the devices 0.3 s.
// VGR_BAD_INPUT_CLI=PATH runs another vgr binary (e.g. an older build, to see which cases it fails).
// Under AddressSanitizer (scripts/sanitize.sh: the CLI is sanitized too) there is no address-space limit:
// ASan reserves terabytes of shadow memory up front and cannot start within one; its allocator refuses
// impossible sizes itself.
#if defined(__SANITIZE_ADDRESS__)
constexpr const char* kAddressLimit = "";
#else
constexpr const char* kAddressLimit = "ulimit -v 12000000; ";
#endif
FILE* start_vgr(const std::string& env, const std::string& args) {
    const char* cli = std::getenv("VGR_BAD_INPUT_CLI");
    const std::string cmd = std::string(kAddressLimit) + "exec env -u RUSTICL_ENABLE " + env + " timeout -k 5 60 " +
                            std::string(cli && *cli ? cli : VGR_CLI_PATH) + " " + args + " 2>&1 < /dev/null";
    return popen(cmd.c_str(), "r");
}

// Its output to the end, and its exit code (-1: killed by a signal).
std::string finish_vgr(FILE* p, int* code) {
    std::string out;
    char buf[512];
    while (p && fgets(buf, sizeof buf, p)) out += buf;
    const int st = p ? pclose(p) : -1;
    *code = WIFEXITED(st) ? WEXITSTATUS(st) : -1;
    return out;
}

std::string id_of(const Group& g, size_t i) {
    char b[16];
    std::snprintf(b, sizeof b, "%02zu", i + 1);
    return g.name + "-" + b;
}

// Runs the group's cases, VGR_BAD_INPUT_JOBS (default 2) processes at a time; VGR_BAD_INPUT_ONLY=PREFIX
// runs only the cases whose id starts with PREFIX; VGR_BAD_INPUT_TRACE=1 prints every case's output.
void run_group(const Group& g) {
    const auto t0 = std::chrono::steady_clock::now();
    Fixture fx(g.name, g.needs_fit);
    const double fixture_s = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
    Ctx base;
    base.syn = fx.syn, base.scene = fx.scene, base.fit = fx.fit, base.model = fx.fit / "model", base.src = VGR_SOURCE_DIR;
    const char* jobs_env = std::getenv("VGR_BAD_INPUT_JOBS");
    const size_t jobs = (size_t)std::max(1, jobs_env ? std::atoi(jobs_env) : 2);
    const char* only = std::getenv("VGR_BAD_INPUT_ONLY");
    struct Running {
        size_t i;
        Ctx x;
        std::map<std::string, long long> before;
        std::string args;
        FILE* p;
    };
    int failed = 0, ran = 0;
    for (size_t first = 0; first < g.cases.size(); first += jobs) {
        std::vector<Running> batch;
        for (size_t i = first; i < std::min(g.cases.size(), first + jobs); ++i) {
            const Case& c = g.cases[i];
            const std::string id = id_of(g, i);
            if (only && id.rfind(only, 0) != 0) continue;
            Running r{i, base, {}, {}, nullptr};
            r.x.d = fx.base / id;
            fs::create_directories(r.x.d);
            if (c.setup) c.setup(r.x);
            r.before = listing(r.x.d);
            r.args = expand(c.args, r.x);
            r.p = start_vgr(expand(c.env, r.x), r.args);
            batch.push_back(std::move(r));
        }
        for (Running& r : batch) {
            const Case& c = g.cases[r.i];
            int code = 0;
            const std::string o = finish_vgr(r.p, &code);
            ++ran;
            if (std::getenv("VGR_BAD_INPUT_TRACE")) std::fprintf(stderr, "%s [%d] %s", id_of(g, r.i).c_str(), code, o.c_str());
            const bool one_line = std::count(o.begin(), o.end(), '\n') == 1;
            const bool has = o.find(expand(c.needle, r.x)) != std::string::npos;
            const bool no_out = c.out.empty() || !fs::exists(expand(c.out, r.x));
            const bool same = listing(r.x.d) == r.before;
            const bool ok = (code == 1 || code == 2) && one_line && has && no_out && same;
            if (!ok) ++failed;
            std::string why = "exit " + std::to_string(code) + (code == 124 ? " (timed out)" : "");
            if (!one_line) why += ", not one line";
            if (!has) why += ", no '" + c.needle + "'";
            if (!no_out) why += ", output left";
            if (!same) why += ", folder changed";
            INFO(id_of(g, r.i) << " (" << c.input << "): vgr " << r.args << "\n  " << why << "\n  output: " << o);
            CHECK(ok);
            std::error_code ec;
            fs::remove_all(r.x.d, ec);
        }
    }
    MESSAGE(g.name << ": " << ran << " cases, " << failed << " failed, "
                   << std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count() << " s (fixtures "
                   << fixture_s << " s)");
}

Case C(std::string input, std::string args, std::string needle, std::string out = {}, Setup setup = {}, std::string env = {}) {
    return {std::move(input), std::move(args), std::move(needle), std::move(out), std::move(setup), std::move(env)};
}

// --- shared breakages -----------------------------------------------------------------------------

// Copies of the fixtures into the case's folder.
Setup copy_syn(const std::function<void(const fs::path&)>& f = {}) {
    return [f](const Ctx& x) {
        copy_tree(x.syn, x.d / "in");
        if (f) f(x.d / "in");
    };
}
// The cases break a scene's files as a hand edit or another tool would. The CRC-32s prep records ('files' in
// scene.json) would name each such file damaged before its content is read, so the copies drop them (as
// scenes written without them have none), except where a case is about the checksums.
Setup copy_scene(const std::function<void(const fs::path&)>& f, bool keep_checksums = false) {
    return [f, keep_checksums](const Ctx& x) {
        copy_tree(x.scene, x.d / "s");
        if (!keep_checksums) edit_json(x.d / "s" / "scene.json", [](json& j) { j.erase("files"); });
        f(x.d / "s");
    };
}
Setup copy_model(const std::function<void(const fs::path&)>& f) {
    return [f](const Ctx& x) {
        copy_tree(x.model, x.d / "m");
        f(x.d / "m");
    };
}
// A copy of the fit folder without its final outputs (so that a resume would write them).
Setup copy_fit(const std::function<void(const fs::path&)>& f) {
    return [f](const Ctx& x) {
        copy_tree(x.fit, x.d / "f");
        fs::remove_all(x.d / "f" / "model");
        fs::remove(x.d / "f" / "summary.json");
        // a longer fit than the checkpoint's 5 steps: a resume that went ahead would compute
        edit_json(x.d / "f" / "checkpoint" / "state.json", [](json& s) { s["config"]["iters"] = 10; });
        f(x.d / "f" / "checkpoint");
    };
}
void scene_json(const fs::path& s, const std::function<void(json&)>& e) { edit_json(s / "scene.json", e); }
void model_json(const fs::path& m, const std::function<void(json&)>& e) { edit_json(m / "model.json", e); }
// Rewrites a checkpoint file with new bytes and records their CRC-32 in state.json (so that only the
// content is wrong, not the checksum).
void replace_checked(const fs::path& ck, const std::string& name, const std::string& bytes) {
    put_bytes(ck / name, bytes);
    edit_json(ck / "state.json", [&](json& s) { s["files"][name] = io::crc32_hex(io::crc32_of(bytes)); });
}
void state_json(const fs::path& ck, const std::function<void(json&)>& e) { edit_json(ck / "state.json", e); }
// A copy of the kernels with some files made not to compile.
Setup broken_kernels(const std::vector<std::string>& files) {
    return [files](const Ctx& x) {
        copy_tree(x.src / "kernels", x.d / "k");
        for (const auto& file : files) std::ofstream(x.d / "k" / file, std::ios::app) << "\nthis is not OpenCL C;\n";
    };
}
Setup broken_kernels(const std::string& file) { return broken_kernels(std::vector<std::string>{file}); }
// The model's size (from the fixture): 32x24, 4 frames.
const int W = 32, H = 24;

// --- the tables -----------------------------------------------------------------------------------

Group prep_cases() {
    const std::string out = "{d}/out";
    auto P = [&](const std::string& in, const std::string& input_arg, const std::string& needle, Setup s = {},
                 const std::string& more = "") { return C(in, "prep " + input_arg + " -o " + out + " -q" + more, needle, out, s); };
    auto img = [](const std::string& n) { return std::string("{d}/in/images/") + n; };
    Group g{"prep", false, {}};
    auto& v = g.cases;
    // inputs
    v.push_back(P("input path does not exist", "{d}/nothing", "{d}/nothing does not exist"));
    v.push_back(P("empty folder", "{d}/e", "holds no images", [](const Ctx& x) { fs::create_directories(x.d / "e"); }));
    v.push_back(P("truncated PNG frame", "{d}/in", "cannot decode image {d}/in/images/00001.png", copy_syn([](const fs::path& i) { cut_file(i / "images/00001.png", 0.5); })));
    v.push_back(P("PNG frame of random bytes", "{d}/in", "cannot read image {d}/in/images/00002.png",
                  copy_syn([](const fs::path& i) { put_bytes(i / "images/00002.png", std::string(300, '\x5a')); })));
    v.push_back(P("zero-byte PNG frame", "{d}/in", "cannot read image {d}/in/images/00000.png", copy_syn([](const fs::path& i) { put_bytes(i / "images/00000.png", ""); })));
    v.push_back(P("PNG frame with its pixel data zeroed", "{d}/in", "cannot decode image {d}/in/images/00003.png",
                  copy_syn([](const fs::path& i) { smear_file(i / "images/00003.png", 0.3, 2000, 0); })));
    v.push_back(P("one frame of another size", "{d}/in", "frame is 16x12",
                  copy_syn([](const fs::path& i) { write_png(i / "images/00002.png", 16, 12, 3, 128); })));
    v.push_back(P("PNG declaring 30000x30000", "{d}/in", "00001.png: image is 30000x30000, larger than vgr reads",
                  copy_syn([](const fs::path& i) { put_bytes(i / "images/00001.png", png_declaring(30000, 30000)); })));
    v.push_back(P("PNG declaring 0x0", "{d}/in", "cannot read image {d}/in/images/00001.png",
                  copy_syn([](const fs::path& i) { put_bytes(i / "images/00001.png", png_declaring(0, 0)); })));
    v.push_back(P("grey+alpha frame (2 channels)", "{d}/in", "2 channels",
                  copy_syn([](const fs::path& i) { write_png(i / "images/00001.png", W, H, 2, 100); })));
    v.push_back(P("EXR frame holding NaN", "{d}/e", "f1.exr: holds NaN or Inf", [](const Ctx& x) {
        for (int t = 0; t < 3; ++t) write_exr(x.d / "e" / ("f" + std::to_string(t) + ".exr"), W, H, 3, 0.5f, t == 1 ? 7 : -1, NAN);
    }));
    v.push_back(P("EXR frame holding Inf", "{d}/e", "f2.exr: holds NaN or Inf", [](const Ctx& x) {
        for (int t = 0; t < 3; ++t) write_exr(x.d / "e" / ("f" + std::to_string(t) + ".exr"), W, H, 3, 0.5f, t == 2 ? 0 : -1, INFINITY);
    }));
    v.push_back(P("1x1 frames", "{d}/e", "the frames give a 1x1 working size", [](const Ctx& x) {
        for (int t = 0; t < 3; ++t) write_png(x.d / "e" / ("f" + std::to_string(t) + ".png"), 1, 1, 3, 90);
    }));
    v.push_back(P("a single frame", "{d}/e", "{d}/e holds 1 frame: a clip needs at least 2 frames", [](const Ctx& x) { write_png(x.d / "e" / "f.png", W, H, 3, 90); }));
    v.push_back(P("truncated MP4", "{d}/v.mp4", "v.mp4", [](const Ctx& x) {
        write_video(x.d / "v.mp4", 8, W, H);
        cut_file(x.d / "v.mp4", 0.4);
    }));
    v.push_back(P("AVI (MJPG) cut short", "{d}/v.avi", "v.avi", [](const Ctx& x) {
        write_video(x.d / "v.avi", 8, W, H);
        cut_file(x.d / "v.avi", 0.3);
    }));
    v.push_back(P("AVI of random bytes", "{d}/v.avi", "cannot decode video", [](const Ctx& x) { put_bytes(x.d / "v.avi", std::string(4000, '\x11')); }));
    v.push_back(P("zero-byte MP4", "{d}/v.mp4", "cannot decode video", [](const Ctx& x) { put_bytes(x.d / "v.mp4", ""); }));
    v.push_back(P("text file named .mkv", "{d}/v.mkv", "cannot decode video", [](const Ctx& x) { put_bytes(x.d / "v.mkv", "hello\n"); }));
    v.push_back(P("video of one frame", "{d}/v.avi", "{d}/v.avi holds 1 frame: a clip needs at least 2 frames", [](const Ctx& x) { write_video(x.d / "v.avi", 1, W, H); }));
    v.push_back(P("video of 2x2 frames", "{d}/v.avi", "2x2 working size", [](const Ctx& x) { write_video(x.d / "v.avi", 4, 2, 2); }));
    // options
    v.push_back(P("--frames 0:-3 (negative end)", "{syn}", "--frames '0:-3'", {}, " --frames 0:-3"));
    v.push_back(P("--frames 3:1 (reversed)", "{syn}", "--frames '3:1'", {}, " --frames 3:1"));
    v.push_back(P("--frames 0:100 (past the clip)", "{syn}", "--frames ends at 100", {}, " --frames 0:100"));
    v.push_back(P("--frames 10: (start past the clip)", "{syn}", "--frames starts at 10", {}, " --frames 10:"));
    v.push_back(P("--frames 0:3:0 (step 0)", "{syn}", "--frames '0:3:0'", {}, " --frames 0:3:0"));
    v.push_back(P("--frames -1:3", "{syn}", "--frames '-1:3'", {}, " --frames -1:3"));
    v.push_back(P("--frames abc", "{syn}", "--frames 'abc'", {}, " --frames abc"));
    v.push_back(P("--frames 2:2 (one frame)", "{syn}", "--frames '2:2' selects 1 frame: a clip needs at least 2 frames", {}, " --frames 2:2"));
    v.push_back(P("--size 0x0", "{syn}", "--size '0x0'", {}, " --size 0x0"));
    v.push_back(P("--size -32x24", "{syn}", "--size '-32x24'", {}, " --size -32x24"));
    v.push_back(P("--size 99999x99999", "{syn}", "--size '99999x99999'", {}, " --size 99999x99999"));
    v.push_back(P("--size 32", "{syn}", "--size '32'", {}, " --size 32"));
    v.push_back(P("--size 1x1", "{syn}", "--size '1x1' makes a 1x1 working size", {}, " --size 1x1"));
    v.push_back(P("--scale 0", "{syn}", "--scale must be a positive number", {}, " --scale 0"));
    v.push_back(P("--scale -1", "{syn}", "--scale must be a positive number", {}, " --scale -1"));
    v.push_back(P("--scale nan", "{syn}", "--scale must be a positive number", {}, " --scale nan"));
    v.push_back(P("--scale 1000 (32000x24000)", "{syn}", "--scale makes a 32000x24000 working size", {}, " --scale 1000"));
    v.push_back(P("--scale 0.01 (to 0x0)", "{syn}", "--scale makes a 0x0 working size", {}, " --scale 0.01"));
    v.push_back(P("--grid 0", "{syn}", "--grid must be in 1..256", {}, " --grid 0"));
    v.push_back(P("--grid 1000", "{syn}", "--grid must be in 1..256", {}, " --grid 1000"));
    v.push_back(P("--grid 200 (no query point in 32x24)", "{syn}", "--grid 200", {}, " --grid 200"));
    v.push_back(P("--query-every 0", "{syn}", "--query-every", {}, " --query-every 0"));
    v.push_back(P("--max-query-frames 0", "{syn}", "--max-query-frames", {}, " --max-query-frames 0"));
    v.push_back(P("--flow nosuch", "{syn}", "unknown flow method 'nosuch'", {}, " --flow nosuch"));
    // OpenCV's RLOF below about 40 px grew until the process was killed; PCAFlow corrupted the heap at 48x64.
    v.push_back(P("--flow rlof on a 32x24 clip", "{syn}", "--flow rlof needs frames of at least 48x48 px (OpenCV's fails below), not 32x24: use another --flow", {}, " --flow rlof"));
    v.push_back(P("--flow pcaflow on a 32x24 clip", "{syn}", "--flow pcaflow needs frames of at least 64x64", {}, " --flow pcaflow"));
    v.push_back(P("-o exists and is not empty", "{syn}", "not empty", [](const Ctx& x) { put_bytes(x.d / "out" / "x", "x"); }));
    v.back().out = "";
    v.push_back(P("-o is a file", "{syn}", "not a folder", [](const Ctx& x) { put_bytes(x.d / "out", "x"); }));
    v.back().out = "";
    v.push_back(P("--force over a folder that is no scene", "{syn}", "--force replaces only a scene folder",
                  [](const Ctx& x) { put_bytes(x.d / "out" / "x", "x"); }, " --force"));
    v.back().out = "";
    // depth priors
    const std::string dep = "{d}/in/marigold/depth_npy/";
    auto depth = [&](const std::string& in, const std::string& needle, const std::function<void(const fs::path&)>& f) {
        v.push_back(P(in, "{d}/in", needle, copy_syn([f](const fs::path& i) { f(i / "marigold" / "depth_npy"); })));
    };
    depth("depth .npy holding NaN", "00001.npy: holds NaN", [](const fs::path& p) { write_filled(p / "00001.npy", {H, W}, 3.f, 17, NAN); });
    depth("depth .npy holding -Inf", "00002.npy: holds NaN or Inf", [](const fs::path& p) { write_filled(p / "00002.npy", {H, W}, 3.f, 0, -INFINITY); });
    depth("depth .npy of random bytes", "00000.npy: not a .npy file", [](const fs::path& p) { put_bytes(p / "00000.npy", std::string(900, 'q')); });
    depth("depth .npy with its data cut", "00001.npy: truncated .npy data", [](const fs::path& p) { cut_file(p / "00001.npy", 0.6); });
    depth("depth .npy with its header cut", "00001.npy: truncated .npy header", [](const fs::path& p) { cut_file(p / "00001.npy", 0.02); });
    depth("depth .npy of complex dtype", "unsupported dtype '<c8'", [](const fs::path& p) {
        put_bytes(p / "00001.npy", npy_with_header("{'descr': '<c8', 'fortran_order': False, 'shape': (24, 32), }", std::string(24 * 32 * 8, 0)));
    });
    depth("depth .npy of string dtype", "unsupported dtype '|S4'", [](const fs::path& p) {
        put_bytes(p / "00001.npy", npy_with_header("{'descr': '|S4', 'fortran_order': False, 'shape': (24, 32), }", std::string(24 * 32 * 4, 'a')));
    });
    depth("depth .npy whose shape overflows", "00001.npy: array too large", [](const fs::path& p) {
        put_bytes(p / "00001.npy", npy_with_header("{'descr': '<f4', 'fortran_order': False, 'shape': (4294967296, 4294967297), }", std::string(64, 0)));
    });
    depth("depth .npy with shape (0, 32)", "depth_npy/00001.npy: is 32x0", [](const fs::path& p) { write_f32(p / "00001.npy", {0, W}, {}); });
    depth("depth .npy with a negative dimension", "00001.npy: bad shape in .npy header", [](const fs::path& p) {
        put_bytes(p / "00001.npy", npy_with_header("{'descr': '<f4', 'fortran_order': False, 'shape': (-24, 32), }", std::string(64, 0)));
    });
    depth("depth .npy without 'shape'", "has no 'shape'", [](const fs::path& p) {
        put_bytes(p / "00001.npy", npy_with_header("{'descr': '<f4', 'fortran_order': False, }", std::string(64, 0)));
    });
    depth("depth .npy of 3 dimensions [2,24,32]", "depth must be a 2-D array", [](const fs::path& p) { write_filled(p / "00001.npy", {2, H, W}, 1.f); });
    depth("depth of another aspect ratio", "aspect ratio", [](const fs::path& p) { write_filled(p / "00001.npy", {40, 10}, 1.f); });
    depth("depth .npy in Fortran order", "Fortran-order", [](const fs::path& p) {
        put_bytes(p / "00001.npy", npy_with_header("{'descr': '<f4', 'fortran_order': True, 'shape': (24, 32), }", std::string(24 * 32 * 4, 0)));
    });
    depth("depth .npy big-endian", "big-endian", [](const fs::path& p) {
        put_bytes(p / "00001.npy", npy_with_header("{'descr': '>f4', 'fortran_order': False, 'shape': (24, 32), }", std::string(24 * 32 * 4, 0)));
    });
    depth("depth .npy format version 9", "unsupported .npy version 9", [](const fs::path& p) {
        std::string b = file_bytes(p / "00001.npy");
        b[6] = 9;
        put_bytes(p / "00001.npy", b);
    });
    depth("depth folder missing a file", "depth folder {d}/in/marigold/depth_npy holds 3 files, expected 4", [](const fs::path& p) { fs::remove(p / "00003.npy"); });
    depth("8-bit depth PNG", "must be 16-bit", [](const fs::path& p) {
        for (int t = 0; t < 4; ++t) fs::remove(p / ("0000" + std::to_string(t) + ".npy"));
        for (int t = 0; t < 4; ++t) write_png(p / ("0000" + std::to_string(t) + ".png"), W, H, 1, 7);
    });
    depth("RGB depth PNG", "depth image must be single-channel", [](const fs::path& p) {
        for (int t = 0; t < 4; ++t) fs::remove(p / ("0000" + std::to_string(t) + ".npy"));
        for (int t = 0; t < 4; ++t) write_png(p / ("0000" + std::to_string(t) + ".png"), W, H, 3, 7);
    });
    v.push_back(P("--depth folder missing", "{syn}", "--depth folder {d}/nodepth does not exist", {}, " --depth {d}/nodepth"));
    // masks
    auto masks = [&](const std::string& in, const std::string& needle, const std::function<void(const fs::path&)>& f) {
        v.push_back(P(in, "{d}/in", needle, copy_syn([f](const fs::path& i) { f(i / "masks"); })));
    };
    masks("RGB mask", "masks must be single-channel", [](const fs::path& p) { write_png(p / "00001.png", W, H, 3, 1); });
    v.push_back(P("--masks all zero", "{syn}", "--masks {d}/mk marks no object (every pixel is 0)", [](const Ctx& x) {
        for (int t = 0; t < 4; ++t) write_png(x.d / "mk" / ("0000" + std::to_string(t) + ".png"), W, H, 1, 0);
    }, " --masks {d}/mk"));
    masks("zero-byte mask PNG", "cannot read image {d}/in/masks/00001.png", [](const fs::path& p) { put_bytes(p / "00001.png", ""); });
    masks("truncated mask PNG", "cannot decode image {d}/in/masks/00002.png", [](const fs::path& p) { cut_file(p / "00002.png", 0.5); });
    masks("mask of another aspect ratio", "aspect ratio", [](const fs::path& p) { write_png(p / "00000.png", 10, 40, 1, 1); });
    masks("mask folder with an extra file", "masks folder {d}/in/masks holds 5 files, expected 4", [](const fs::path& p) { write_png(p / "00009.png", W, H, 1, 1); });
    masks("16-bit mask with 300 object ids", "ids above 255", [](const fs::path& p) {
        std::vector<uint16_t> px((size_t)W * H);
        for (size_t i = 0; i < px.size(); ++i) px[i] = (uint16_t)(i % 301);
        write_png16(p / "00001.png", W, H, px);
    });
    v.push_back(P("--masks folder missing", "{syn}", "--masks folder", {}, " --masks {d}/nomasks"));
    // features
    auto feats = [&](const std::string& in, const std::string& needle, const std::function<void(const fs::path&)>& f) {
        v.push_back(P(in, "{syn}", needle, [f](const Ctx& x) { f(x.d / "feat"); }, " --features {d}/feat"));
    };
    auto four = [](const fs::path& p, std::vector<size_t> shape, int bad = -1, const std::vector<size_t>& bad_shape = {}) {
        for (int t = 0; t < 4; ++t) write_filled(p / ("0000" + std::to_string(t) + ".npy"), t == bad ? bad_shape : shape, 0.5f);
    };
    feats("2-D feature map", "features must be [H,W,D]", [=](const fs::path& p) { four(p, {H, W}); });
    feats("feature map holding NaN", "feat/00002.npy: holds NaN or Inf", [=](const fs::path& p) {
        four(p, {H, W, 4});
        write_filled(p / "00002.npy", {H, W, 4}, 0.5f, 9, NAN);
    });
    feats("feature channels differ between frames", "has 5 feature channels, the first file 4", [=](const fs::path& p) { four(p, {H, W, 4}, 2, {H, W, 5}); });
    feats("feature map with 0 channels", "has 0 feature channels", [=](const fs::path& p) { four(p, {H, W, 0}); });
    feats("feature map with 600 channels", "has 600 feature channels", [=](const fs::path& p) { four(p, {2 * H, 2 * W, 600}); });
    feats("3 mask objects and 255 feature channels", "with 3 mask objects a scene holds 1..253", [=](const fs::path& p) { four(p, {H / 2, W / 2, 255}); });
    feats("feature folder with 2 files", "holds 2 files", [=](const fs::path& p) {
        write_filled(p / "a.npy", {H, W, 2}, 0.f);
        write_filled(p / "b.npy", {H, W, 2}, 0.f);
    });
    // tracks (BootsTAPIR layout)
    auto tracks = [&](const std::string& in, const std::string& needle, const std::function<void(const fs::path&)>& f) {
        v.push_back(P(in, "{syn}", needle, [f](const Ctx& x) {
            fs::create_directories(x.d / "tr");
            f(x.d / "tr");
        }, " --tracks {d}/tr"));
    };
    auto pairs = [](const fs::path& p, size_t n, float value, int bad_t = -1, float special = 0, size_t cols = 4) {
        for (int t = 0; t < 4; ++t) write_filled(p / ("0_" + std::to_string(t) + ".npy"), {n, cols}, value, t == bad_t ? 5 : -1, special);
    };
    tracks("track file badly named", "must be named {query}_{target}.npy", [=](const fs::path& p) { write_filled(p / "tracks.npy", {5, 4}, 1.f); });
    tracks("empty tracks folder", "holds no {query}_{target}.npy", [](const fs::path&) {});
    tracks("tracks [N,3]", "must be [N,4]", [=](const fs::path& p) { pairs(p, 5, 1.f, -1, 0, 3); });
    tracks("tracks holding NaN", "0_2.npy: holds NaN or Inf", [=](const fs::path& p) { pairs(p, 5, 1.f, 2, NAN); });
    tracks("tracks of 0 points", "holds no track", [=](const fs::path& p) { pairs(p, 0, 1.f); });
    tracks("a target frame missing", "lacks 0_3.npy", [=](const fs::path& p) {
        pairs(p, 5, 1.f);
        fs::remove(p / "0_3.npy");
    });
    tracks("point count differs between files", "holds 6 tracks", [=](const fs::path& p) {
        pairs(p, 5, 1.f);
        write_filled(p / "0_2.npy", {6, 4}, 1.f);
    });
    tracks("a position of 3e38 px (overflow when scaled)", "0_1.npy: track 1 at (1, 3e+38) lies more than 1e6 px outside the frame", [=](const fs::path& p) { pairs(p, 5, 1.f, 1, 3e38f); });
    v.back().args += " --size 64x48";
    tracks("query frame outside the selection", "no query frame matches", [=](const fs::path& p) {
        for (int t = 0; t < 4; ++t) write_filled(p / ("9_" + std::to_string(t) + ".npy"), {5, 4}, 1.f);
    });
    v.back().args += " --frames 0:1";
    return g;
}

Group fit_cases() {
    const std::string out = "{d}/out";
    // --iters 5 unless the case sets it (a fit that wrongly goes ahead stays short)
    auto F = [&](const std::string& in, const std::string& scene, const std::string& needle, Setup s = {},
                 const std::string& more = "") {
        const bool iters = more.find("--iters") != std::string::npos;
        return C(in, "fit " + scene + " -o " + out + " -q" + (iters ? "" : " --iters 5") + more, needle, out, s);
    };
    auto S = [&](const std::string& in, const std::string& needle, const std::function<void(const fs::path&)>& f) {
        return F(in, "{d}/s", needle, copy_scene(f));
    };
    Group g{"fit", true, {}};
    auto& v = g.cases;
    // the scene manifest
    auto Sc = [&](const std::string& in, const std::string& needle, const std::function<void(const fs::path&)>& f) {
        return F(in, "{d}/s", needle, copy_scene(f, true));
    };
    v.push_back(Sc("a frame PNG with one byte changed (its checksum)", "frames/00001.png: checksum mismatch", [](const fs::path& s) {
        std::string b = file_bytes(s / "frames/00001.png");
        b[b.size() / 2] ^= 0x10;
        put_bytes(s / "frames/00001.png", b);
    }));
    v.push_back(Sc("a depth file with one byte changed (its checksum)", "depth/00002.npy: checksum mismatch", [](const fs::path& s) {
        std::string b = file_bytes(s / "depth/00002.npy");
        b[b.size() - 3] ^= 0x01;
        put_bytes(s / "depth/00002.npy", b);
    }));
    v.push_back(Sc("a file listed in scene.json missing", "depth/00003.npy: listed in scene.json but missing",
                   [](const fs::path& s) { fs::remove(s / "depth/00003.npy"); }));
    v.push_back(Sc("a 'files' entry outside the folder", "is not a relative path with a crc32 string",
                   [](const fs::path& s) { scene_json(s, [](json& j) { j["files"]["../x.npy"] = "00000000"; }); }));
    v.push_back(Sc("'files' not an object", "'files' must be an object", [](const fs::path& s) { scene_json(s, [](json& j) { j["files"] = 3; }); }));
    v.push_back(S("scene.json not JSON", "scene.json: not valid JSON", [](const fs::path& s) { put_bytes(s / "scene.json", "{ width: 3"); }));
    v.push_back(S("scene.json cut in half", "scene.json: not valid JSON", [](const fs::path& s) { cut_file(s / "scene.json", 0.5); }));
    v.push_back(S("scene.json empty", "scene.json: not valid JSON", [](const fs::path& s) { put_bytes(s / "scene.json", ""); }));
    v.push_back(S("scene.json an array", "scene.json: not a scene manifest (expected a JSON object)", [](const fs::path& s) { put_bytes(s / "scene.json", "[1, 2]"); }));
    v.push_back(S("scene.json version 99", "scene.json: scene format version 99", [](const fs::path& s) { scene_json(s, [](json& j) { j["version"] = 99; }); }));
    v.push_back(S("scene.json version \"1\"", "scene format version \"1\"", [](const fs::path& s) { scene_json(s, [](json& j) { j["version"] = "1"; }); }));
    v.push_back(S("scene.json format of a model", "not a vgr scene", [](const fs::path& s) { scene_json(s, [](json& j) { j["format"] = "vgr-model"; }); }));
    v.push_back(S("scene.json without width", "scene.json: no 'width'", [](const fs::path& s) { scene_json(s, [](json& j) { j.erase("width"); }); }));
    v.push_back(S("width 0", "scene.json: 'width' must be an integer in 1..16384 (is 0)", [](const fs::path& s) { scene_json(s, [](json& j) { j["width"] = 0; }); }));
    v.push_back(S("height -24", "scene.json: 'height' must be an integer in 1..16384 (is -24)", [](const fs::path& s) { scene_json(s, [](json& j) { j["height"] = -24; }); }));
    v.push_back(S("width \"32\" (a string)", "scene.json: 'width' must be an integer in 1..16384 (is \"32\")", [](const fs::path& s) { scene_json(s, [](json& j) { j["width"] = "32"; }); }));
    v.push_back(S("width 1e9", "scene.json: 'width' must be an integer in 1..16384 (is 1000000000)", [](const fs::path& s) { scene_json(s, [](json& j) { j["width"] = 1000000000; }); }));
    v.push_back(S("width 31.5", "scene.json: 'width' must be an integer in 1..16384 (is 31.5)", [](const fs::path& s) { scene_json(s, [](json& j) { j["width"] = 31.5; }); }));
    v.push_back(S("frames 0", "scene.json: 'frames' must be an integer in 1..1048576 (is 0)", [](const fs::path& s) { scene_json(s, [](json& j) { j["frames"] = 0; }); }));
    v.push_back(S("frames 1", "tracks/q00000.npy: expected [1,N,4]", [](const fs::path& s) { scene_json(s, [](json& j) { j["frames"] = 1; }); }));
    v.push_back(S("frames 9 (4 frame files)", "cannot read image {d}/s/frames/00004.png", [](const fs::path& s) { scene_json(s, [](json& j) { j["frames"] = 9; }); }));
    v.push_back(S("fps -5", "scene.json: 'fps' must be >= 0 (0: unknown) (is -5)", [](const fs::path& s) { scene_json(s, [](json& j) { j["fps"] = -5; }); }));
    v.push_back(S("fps a string", "scene.json: 'fps' must be a finite number (is \"fast\")", [](const fs::path& s) { scene_json(s, [](json& j) { j["fps"] = "fast"; }); }));
    v.push_back(S("priors not an object", "scene.json: 'priors' must be an object", [](const fs::path& s) { scene_json(s, [](json& j) { j["priors"] = 5; }); }));
    v.push_back(S("tracks query_frames beyond the clip", "priors.tracks 'query_frames' entry 4 must be an integer in 0..3 (is 9)", [](const fs::path& s) {
        fs::copy_file(s / "tracks/q00000.npy", s / "tracks/q00009.npy");
        scene_json(s, [](json& j) { j["priors"]["tracks"]["query_frames"].push_back(9); });
    }));
    v.push_back(S("tracks query_frames negative", "priors.tracks 'query_frames' entry 0 must be an integer in 0..3 (is -1)", [](const fs::path& s) { scene_json(s, [](json& j) { j["priors"]["tracks"]["query_frames"] = {-1}; }); }));
    v.push_back(S("tracks query_frames a string", "priors.tracks 'query_frames' must be an array of frames", [](const fs::path& s) { scene_json(s, [](json& j) { j["priors"]["tracks"]["query_frames"] = "all"; }); }));
    v.push_back(S("masks objects 300", "priors.masks: 'objects' must be an integer in 0..255 (is 300)", [](const fs::path& s) { scene_json(s, [](json& j) { j["priors"]["masks"]["objects"] = 300; }); }));
    v.push_back(S("masks objects -1", "priors.masks: 'objects' must be an integer in 0..255 (is -1)", [](const fs::path& s) { scene_json(s, [](json& j) { j["priors"]["masks"]["objects"] = -1; }); }));
    v.push_back(S("masks objects a string", "priors.masks: 'objects' must be an integer in 0..255 (is \"three\")", [](const fs::path& s) { scene_json(s, [](json& j) { j["priors"]["masks"]["objects"] = "three"; }); }));
    v.push_back(S("features channels -1", "priors.features: 'channels' must be an integer in 1..256 (is -1)", [](const fs::path& s) {
        scene_json(s, [](json& j) { j["priors"]["features"] = {{"channels", -1}}; });
    }));
    // the scene's files
    v.push_back(S("frame PNG truncated", "cannot decode image {d}/s/frames/00002.png", [](const fs::path& s) { cut_file(s / "frames/00002.png", 0.5); }));
    v.push_back(S("frame PNG of another size", "frames/00001.png: expected a 32x24 RGB frame", [](const fs::path& s) { write_png(s / "frames/00001.png", 16, 12, 3, 9); }));
    v.push_back(S("frame PNG missing", "cannot read image {d}/s/frames/00003.png", [](const fs::path& s) { fs::remove(s / "frames/00003.png"); }));
    v.push_back(S("depth holding one NaN", "depth/00002.npy: holds NaN or Inf", [](const fs::path& s) { poke_f32(s / "depth/00002.npy", 100, NAN); }));
    v.push_back(S("depth holding Inf", "depth/00000.npy: holds NaN or Inf", [](const fs::path& s) { poke_f32(s / "depth/00000.npy", 0, INFINITY); }));
    v.push_back(S("depth of the wrong shape", "depth/00001.npy: expected [24,32]", [](const fs::path& s) { write_filled(s / "depth/00001.npy", {10, 10}, 1.f); }));
    v.push_back(S("depth file missing", "cannot open {d}/s/depth/00003.npy", [](const fs::path& s) { fs::remove(s / "depth/00003.npy"); }));
    v.push_back(S("depth .npy corrupt", "depth/00001.npy: not a .npy file", [](const fs::path& s) { put_bytes(s / "depth/00001.npy", "garbage"); }));
    v.push_back(S("mask PNG RGB", "masks/00001.png: expected a single-channel", [](const fs::path& s) { write_png(s / "masks/00001.png", W, H, 3, 1); }));
    v.push_back(S("mask PNG truncated", "cannot read image {d}/s/masks/00000.png", [](const fs::path& s) { cut_file(s / "masks/00000.png", 0.3); }));
    v.push_back(S("tracks file of the wrong shape", "tracks/q00000.npy: expected [4,N,4]", [](const fs::path& s) { write_filled(s / "tracks/q00000.npy", {4, 12, 3}, 1.f); }));
    v.push_back(S("tracks holding NaN", "tracks/q00000.npy: holds NaN or Inf", [](const fs::path& s) { poke_f32(s / "tracks/q00000.npy", 5, NAN); }));
    v.push_back(S("tracks of 0 points", "tracks/q00000.npy: holds no track points (N = 0)", [](const fs::path& s) {
        for (const auto& e : fs::directory_iterator(s / "tracks")) write_filled(e.path(), {4, 0, 4}, 1.f);
    }));
    v.push_back(S("tracks visibility 7", "tracks/q00001.npy: track 0 at frame 0 is not x, y (within 1e6 px), visible (0 or 1), confidence (0..1)", [](const fs::path& s) { poke_f32(s / "tracks/q00001.npy", 2, 7.f); }));
    v.push_back(S("tracks positions 1e30", "tracks/q00001.npy: track 1 at frame 0 is not x, y (within 1e6 px)", [](const fs::path& s) { poke_f32(s / "tracks/q00001.npy", 4, 1e30f); }));
    auto order = [](const fs::path& s, const std::vector<size_t>& shape, const std::vector<float>& rows) {
        scene_json(s, [](json& j) { j["priors"]["order"] = {{"path", "order/pairs.npy"}, {"kind", "occlusion"}}; });
        fs::create_directories(s / "order");
        write_f32(s / "order/pairs.npy", shape, rows);
    };
    v.push_back(S("order pairs of the wrong shape", "order/pairs.npy: expected [P,5]", [=](const fs::path& s) { order(s, {3, 4}, std::vector<float>(12, 1.f)); }));
    v.push_back(S("order pair outside the image", "order/pairs.npy: pair 0 is not a frame and two pixels inside the 4 frames of 32x24",
                  [=](const fs::path& s) { order(s, {1, 5}, {1, 99, 0, 1, 1}); }));
    v.push_back(S("order pair holding NaN", "order/pairs.npy: pair 1 is not a frame and two pixels", [=](const fs::path& s) { order(s, {2, 5}, {1, 3, 3, 4, 4, 2, NAN, 1, 1, 1}); }));
    v.push_back(S("order pairs sharing a pixel", "order/pairs.npy: pair 1 uses a pixel of frame 1 that another pair uses",
                  [=](const fs::path& s) { order(s, {2, 5}, {1, 1, 1, 2, 2, 1, 3, 3, 1, 1}); }));
    v.push_back(S("order declared, file missing", "cannot open {d}/s/order/pairs.npy", [](const fs::path& s) {
        scene_json(s, [](json& j) { j["priors"]["order"] = {{"path", "order/pairs.npy"}}; });
        fs::remove_all(s / "order");
    }));
    v.push_back(S("features declared, folder missing", "cannot open {d}/s/features/00000.npy", [](const fs::path& s) {
        scene_json(s, [](json& j) { j["priors"]["features"] = {{"channels", 2}}; });
    }));
    v.push_back(S("features holding NaN", "features/00001.npy: holds NaN or Inf", [](const fs::path& s) {
        scene_json(s, [](json& j) { j["priors"]["features"] = {{"channels", 2}}; });
        for (int t = 0; t < 4; ++t) write_filled(s / "features" / ("0000" + std::to_string(t) + ".npy"), {H, W, 2}, 0.5f, t == 1 ? 3 : -1, NAN);
    }));
    // the input when not a scene
    v.push_back(F("a path that does not exist", "{d}/nothing", "{d}/nothing does not exist"));
    v.push_back(F("a corrupt video", "{d}/v.mp4", "cannot decode video", [](const Ctx& x) { put_bytes(x.d / "v.mp4", std::string(5000, 'x')); }));
    v.push_back(F("a folder without scene.json or images", "{d}/s", "holds no images", copy_scene([](const fs::path& s) { fs::remove(s / "scene.json"); })));
    // options
    // (--iters 0 is allowed: the initialisation alone, used to score the motion prior; docs/prep.md)
    v.push_back(F("--iters -3", "{scene}", "--iters must be >= 0", {}, " --iters -3"));
    v.push_back(F("--iters abc", "{scene}", "--iters", {}, " --iters abc"));
    v.push_back(F("--iters 1e12", "{scene}", "--iters", {}, " --iters 1000000000000"));
    v.push_back(F("--P -1", "{scene}", "trajectory degrees need P >= 0, L >= 0 or -1 (by the clip's length, up to 16), and P + 2L <= 64", {}, " --P -1"));
    v.push_back(F("--P 70", "{scene}", "trajectory degrees need P >= 0, L >= 0 or -1 (by the clip's length, up to 16), and P + 2L <= 64", {}, " --P 70"));
    v.push_back(F("--L -2", "{scene}", "trajectory degrees need P >= 0, L >= 0 or -1 (by the clip's length, up to 16), and P + 2L <= 64", {}, " --L -2"));
    v.push_back(F("--seed -1", "{scene}", "--seed: must be >= 0, not -1", {}, " --seed -1"));
    v.push_back(F("--init-gaussians -5", "{scene}", "--init-gaussians: must be >= 0, not -5", {}, " --init-gaussians -5"));
    v.push_back(F("--max-gaussians 0", "{scene}", "init_gaussians (20000) must be in 1..max_gaussians (0)", {}, " --max-gaussians 0"));
    v.push_back(F("--init-gaussians 2e8 (beyond the device's memory)", "{scene}", "--init-gaussians 200000000 needs about 384.4 GiB of device memory", {},
                  " --init-gaussians 200000000 --max-gaussians 200000000"));
    v.push_back(F("--w-depth -1", "{scene}", "loss weights must be finite and >= 0", {}, " --w-depth -1"));
    v.push_back(F("--w-render nan", "{scene}", "loss weights must be finite", {}, " --w-render nan"));
    v.push_back(F("--w-flow inf", "{scene}", "loss weights must be finite", {}, " --w-flow inf"));
    v.push_back(F("--checkpoint-every 0", "{scene}", "intervals must be >= 1", {}, " --checkpoint-every 0"));
    v.push_back(F("--device nosuch", "{scene}", "unknown device selector 'nosuch'", {}, " --device nosuch"));
    v.push_back(F("--device 9:9", "{scene}", "no device 9:9", {}, " --device 9:9"));
    v.push_back(F("-o is a file", "{scene}", "exists and is not empty", [](const Ctx& x) { put_bytes(x.d / "out", "x"); }));
    v.back().out = "";
    v.push_back(F("--force over a folder that is no fit", "{scene}", "--force replaces only a fit's folder",
                  [](const Ctx& x) { put_bytes(x.d / "out" / "x", "x"); }, " --force"));
    v.back().out = "";
    v.push_back(F("--force with --resume", "{scene}", "--force and --resume do not go together", {}, " --force --resume"));
    v.push_back(F("--quick with --resume", "{scene}", "--quick sets a new fit's schedule; a resumed fit keeps the one it started with", {},
                  " --quick --resume"));
    v.push_back(F("--quick with --init-gaussians above its cap", "{scene}",
                  "init_gaussians (80000) must be in 1..max_gaussians (70000) (--quick sets max_gaussians to 70000; --max-gaussians raises it)", {},
                  " --quick --init-gaussians 80000"));
    v.push_back(C("VGR_KERNEL_DIR with a training kernel broken", "fit {scene} -o {d}/out -q --iters 5", "OpenCL program 'train/extras.cl' failed to build", out,
                  broken_kernels("train/extras.cl"), "VGR_KERNEL_DIR={d}/k"));
    // --config
    auto cfg = [&](const std::string& in, const std::string& text, const std::string& needle) {
        v.push_back(F(in, "{scene}", needle, [text](const Ctx& x) { put_bytes(x.d / "c.json", text); },
                      " --config {d}/c.json" + std::string(text.find("iters") == std::string::npos ? " --iters 5" : "")));
    };
    v.push_back(F("--config missing", "{scene}", "cannot read --config {d}/nope.json", {}, " --config {d}/nope.json"));
    cfg("--config not JSON", "{iters: 5", "c.json: not valid JSON");
    cfg("--config an array", "[1, 2]", "c.json: expected a JSON object");
    cfg("--config unknown key", "{\"itters\": 5}", "c.json: unknown option 'itters'");
    cfg("--config value of the wrong type", "{\"P\": \"two\"}", "c.json: option 'P' must be an integer in -2147483648..2147483647 (is \"two\")");
    cfg("--config iters 1e10 (beyond int)", "{\"iters\": 10000000000}", "c.json: option 'iters' must be an integer in -2147483648..2147483647 (is 10000000000)");
    cfg("--config P 2.5", "{\"P\": 2.5}", "c.json: option 'P' must be an integer in -2147483648..2147483647 (is 2.5)");
    cfg("--config init_opacity 1.5", "{\"init_opacity\": 1.5}", "init_opacity must be in (0, 1)");
    cfg("--config lr_color -1", "{\"lr_color\": -1}", "learning rates must be finite and >= 0");
    cfg("--config arap_nodes 0", "{\"arap_nodes\": 0}", "ARAP needs arap_nodes, arap_every >= 1 and arap_radius > 0");
    cfg("--config densify_every 0", "{\"densify_every\": 0}", "densify_every must be >= 1");
    cfg("--config background of 2 numbers", "{\"background\": [1, 2]}", "c.json: option 'background' must be 3 numbers");
    cfg("--config background NaN-like string", "{\"background\": [\"nan\", 0, 0]}", "c.json: option 'background' must be a number within float's range (is \"nan\")");
    cfg("--config checkpoint_minutes -2", "{\"checkpoint_minutes\": -2}", "--checkpoint-minutes");
    cfg("--config pair_near 1.5", "{\"pair_near\": 1.5}", "pair_near must be in [0, 1]");
    cfg("--config pair_near_range 0", "{\"pair_near\": 0.5, \"pair_near_range\": 0}", "pair_near_range must be >= 1");
    // checkpoints (beyond tests/test_reliability.cpp)
    const std::string resume = "fit {scene} -o {d}/f --resume -q";
    auto R = [&](const std::string& in, const std::string& needle, const std::function<void(const fs::path&)>& f) {
        v.push_back(C(in, resume, needle, "{d}/f/model", copy_fit(f)));
    };
    R("state.json cut in half", "state.json: not valid JSON", [](const fs::path& ck) { cut_file(ck / "state.json", 0.5); });
    R("state.json an array", "state.json: not a checkpoint manifest", [](const fs::path& ck) { put_bytes(ck / "state.json", "[]"); });
    R("step -3", "state.json: 'step' must be an integer in 0..2147483647 (is -3)", [](const fs::path& ck) { state_json(ck, [](json& s) { s["step"] = -3; }); });
    R("step 1000 of a 5-step fit", "state.json is at step 1000, beyond the fit's 10 iterations", [](const fs::path& ck) { state_json(ck, [](json& s) { s["step"] = 1000; }); });
    R("step a string", "state.json: 'step' must be an integer", [](const fs::path& ck) { state_json(ck, [](json& s) { s["step"] = "five"; }); });
    R("gaussians count not the model's", "records 7 Gaussians", [](const fs::path& ck) { state_json(ck, [](json& s) { s["gaussians"] = 7; }); });
    R("no checksum for model.json", "records no checksum for model/model.json", [](const fs::path& ck) { state_json(ck, [](json& s) { s["files"].erase("model/model.json"); }); });
    R("scene identity missing", "state.json: scene 'scene_json_crc32' must be a string", [](const fs::path& ck) { state_json(ck, [](json& s) { s["scene"].erase("scene_json_crc32"); }); });
    R("config with an unknown option", "state.json: unknown option 'warp'", [](const fs::path& ck) { state_json(ck, [](json& s) { s["config"]["warp"] = 9; }); });
    R("config P=2 over a P=1 model (another configuration)", "the checkpoint's model has P=1, its options and the scene make P=2", [](const fs::path& ck) { state_json(ck, [](json& s) { s["config"]["P"] = 2; }); });
    R("order of the wrong length", "state.json: 'order' is not a permutation of the 4 frames", [](const fs::path& ck) { state_json(ck, [](json& s) { s["order"] = {0, 1}; }); });
    R("adam moment cut short", "adam_m_means.npy: truncated .npy data", [](const fs::path& ck) { cut_file(ck / "adam_m_means.npy", 0.7); });
    R("adam moment of the wrong shape (checksum matching)", "adam_v_colors.npy: expected", [](const fs::path& ck) {
        std::vector<float> z(10 * 3, 0.f);
        replace_checked(ck, "adam_v_colors.npy", io::npy_bytes("<f4", {10, 3}, z.data(), z.size() * 4));
    });
    R("adam moment holding NaN (checksum matching)", "adam_m_quats.npy: holds NaN or Inf", [](const fs::path& ck) {
        std::string b = file_bytes(ck / "adam_m_quats.npy");
        const float nan = NAN;
        std::memcpy(&b[b.size() - 4], &nan, 4);
        replace_checked(ck, "adam_m_quats.npy", b);
    });
    R("densification statistics of the wrong length", "densify_denom.npy: expected", [](const fs::path& ck) {
        std::vector<float> z(3, 0.f);
        replace_checked(ck, "densify_denom.npy", io::npy_bytes("<f4", {3}, z.data(), 12));
    });
    R("a file listed but missing", "cannot open {d}/f/checkpoint/densify_accum.npy", [](const fs::path& ck) { fs::remove(ck / "densify_accum.npy"); });
    R("model.json version 99 (checksum matching)", "model format version 99", [](const fs::path& ck) {
        json j = json_of(ck / "model" / "model.json");
        j["version"] = 99;
        replace_checked(ck, "model/model.json", j.dump(2));
    });
    R("a checksum that is a number", "state.json: 'files' entry 'densify_accum.npy' must be a CRC-32 string", [](const fs::path& ck) {
        state_json(ck, [](json& s) { s["files"]["densify_accum.npy"] = 12345; });
    });
    R("ARAP entry malformed", "malformed 'arap' entry", [](const fs::path& ck) { state_json(ck, [](json& s) { s["arap"] = {{"nodes", "x"}}; }); });
    return g;
}

// Model folders broken in every way a reader can meet; `cmd` reads them (MODEL is replaced by {d}/m).
void model_cases(std::vector<Case>& v, const std::string& cmd, const std::string& out, int which) {
    auto M = [&](const std::string& in, const std::string& needle, const std::function<void(const fs::path&)>& f) {
        std::string a = cmd;
        a.replace(a.find("MODEL"), 5, "{d}/m");
        v.push_back(C(in, a, needle, out, copy_model(f)));
    };
    struct B {
        const char* in;
        const char* needle;
        std::function<void(const fs::path&)> f;
    };
    const std::vector<B> all = {
        {"model.json not JSON", "model.json: not valid JSON", [](const fs::path& m) { put_bytes(m / "model.json", "{\"format\": "); }},
        {"model.json cut in half", "model.json: not valid JSON", [](const fs::path& m) { cut_file(m / "model.json", 0.5); }},
        {"model.json of another format", "model.json: not a vgr model", [](const fs::path& m) { model_json(m, [](json& j) { j["format"] = "vgr-scene"; }); }},
        {"model version 99", "model format version 99", [](const fs::path& m) { model_json(m, [](json& j) { j["version"] = 99; }); }},
        {"model version 0", "model format version 0", [](const fs::path& m) { model_json(m, [](json& j) { j["version"] = 0; }); }},
        {"model version \"2\"", "model format version \"2\"", [](const fs::path& m) { model_json(m, [](json& j) { j["version"] = "2"; }); }},
        {"model without 'gaussians'", "model.json: no 'gaussians'", [](const fs::path& m) { model_json(m, [](json& j) { j.erase("gaussians"); }); }},
        {"gaussians -1", "model.json: 'gaussians' must be an integer in 0..4294967296 (is -1)", [](const fs::path& m) { model_json(m, [](json& j) { j["gaussians"] = -1; }); }},
        {"gaussians not the arrays' rows", "expected [17,3]", [](const fs::path& m) { model_json(m, [](json& j) { j["gaussians"] = 17; }); }},
        {"width 0", "model.json: 'width' must be an integer in 1..16384 (is 0)", [](const fs::path& m) { model_json(m, [](json& j) { j["width"] = 0; }); }},
        {"height -24", "model.json: 'height' must be an integer in 1..16384 (is -24)", [](const fs::path& m) { model_json(m, [](json& j) { j["height"] = -24; }); }},
        {"width 100000", "model.json: 'width' must be an integer in 1..16384 (is 100000)", [](const fs::path& m) { model_json(m, [](json& j) { j["width"] = 100000; }); }},
        {"frames 0", "model.json: 'frames' must be an integer in 1..16777216 (is 0)", [](const fs::path& m) { model_json(m, [](json& j) { j["frames"] = 0; }); }},
        {"P -1", "model.json: 'P' must be an integer in 0..64 (is -1)", [](const fs::path& m) { model_json(m, [](json& j) { j["P"] = -1; }); }},
        {"L 1000", "model.json: 'L' must be an integer in 0..32 (is 1000)", [](const fs::path& m) { model_json(m, [](json& j) { j["L"] = 1000; }); }},
        {"labels -3", "model.json: 'labels' must be an integer in 0..256 (is -3)", [](const fs::path& m) { model_json(m, [](json& j) { j["labels"] = -3; }); }},
        {"features \"x\"", "model.json: 'features' must be an integer in 0..256 (is \"x\")", [](const fs::path& m) { model_json(m, [](json& j) { j["features"] = "x"; }); }},
        {"background of 1 number", "model.json: 'background' must be an array of 3 finite numbers", [](const fs::path& m) { model_json(m, [](json& j) { j["background"] = {0.5}; }); }},
        {"background of strings", "model.json: 'background' must be an array of 3 finite numbers", [](const fs::path& m) { model_json(m, [](json& j) { j["background"] = {"a", "b", "c"}; }); }},
        {"no crc32 for an array", "no crc32 for array 'colors'", [](const fs::path& m) { model_json(m, [](json& j) { j["arrays"]["colors"].erase("crc32"); }); }},
        {"means.npy missing", "cannot open {d}/m/means.npy", [](const fs::path& m) { fs::remove(m / "means.npy"); }},
        {"means.npy cut short", "means.npy: truncated .npy data", [](const fs::path& m) { cut_file(m / "means.npy", 0.8); }},
        {"quats.npy header destroyed", "quats.npy: not a .npy file", [](const fs::path& m) { smear_file(m / "quats.npy", 0, 8, 'z'); }},
        {"colors.npy of the wrong shape", "colors.npy: expected [48,3]", [](const fs::path& m) { write_filled(m / "colors.npy", {3, 4}, 0.5f); }},
        {"pos_coefs.npy holding NaN", "pos_coefs.npy: holds NaN or Inf", [](const fs::path& m) { poke_f32(m / "pos_coefs.npy", 3, NAN); }},
        {"opacity_logits.npy holding Inf", "opacity_logits.npy: holds NaN or Inf", [](const fs::path& m) { poke_f32(m / "opacity_logits.npy", 0, INFINITY); }},
        {"log_scales.npy zero bytes", "log_scales.npy: not a .npy file", [](const fs::path& m) { put_bytes(m / "log_scales.npy", ""); }},
        {"attributes.npy of float64 (checksum mismatch)", "attributes.npy: checksum mismatch", [](const fs::path& m) {
             const auto a = io::read_npy((m / "attributes.npy").string());
             std::vector<double> d(a.data.begin(), a.data.end());
             std::vector<size_t> shape = a.shape;
             put_bytes(m / "attributes.npy", io::npy_bytes("<f8", shape, d.data(), d.size() * 8));
         }},
        {"rot_coefs.npy one bit flipped", "rot_coefs.npy: checksum mismatch", [](const fs::path& m) {
             std::string b = file_bytes(m / "rot_coefs.npy");
             b[b.size() - 1] ^= 1;
             put_bytes(m / "rot_coefs.npy", b);
         }},
        {"0 Gaussians", "the model holds no Gaussian", [](const fs::path& m) {
             model_json(m, [](json& j) { j["gaussians"] = 0; });
             json j = json_of(m / "model.json");
             for (auto& [k, a] : j["arrays"].items()) {
                 const size_t w = a["shape"][1];
                 const std::string b = io::npy_bytes("<f4", {0, w}, nullptr, 0);
                 put_bytes(m / (k + ".npy"), b);
                 a["shape"][0] = 0;
                 a["crc32"] = io::crc32_hex(io::crc32_of(b));
             }
             put_bytes(m / "model.json", j.dump(2));
         }},
    };
    // `which` picks a sixth of the list (every reader has the same code; export takes all, each command
    // that starts the device some).
    for (size_t i = 0; i < all.size(); ++i)
        if (which < 0 || (int)(i % 6) == which) M(all[i].in, all[i].needle, all[i].f);
}

Group render_cases() {
    Group g{"render", true, {}};
    auto& v = g.cases;
    const std::string out = "{d}/out.mp4";
    auto Rn = [&](const std::string& in, const std::string& more, const std::string& needle, Setup s = {}, const std::string& o = "{d}/out.mp4") {
        v.push_back(C(in, "render {fit} -o " + o + " -q" + more, needle, o, s));
    };
    v.push_back(C("model path does not exist", "render {d}/nothing -o {d}/out.mp4", "model {d}/nothing does not exist", out));
    v.push_back(C("a folder holding no model", "render {d}/e -o {d}/out.mp4", "holds no model", out, [](const Ctx& x) { fs::create_directories(x.d / "e"); }));
    model_cases(v, "render MODEL -o {d}/out.mp4 -q", out, 0);
    Rn("--times 0:99 (past the clip)", " --times 0:99", "times must lie in the clip, 0..3");
    Rn("--times 3:1 (reversed)", " --times 3:1", "the range ends before it starts");
    Rn("--times 0:3:0 (step 0)", " --times 0:3:0", "the step must be > 0");
    Rn("--times 0:3:-1", " --times 0:3:-1", "the step must be > 0");
    Rn("--times -1", " --times -1", "times must lie in the clip");
    Rn("--times abc", " --times abc", "is not A, A:B or A:B:STEP");
    Rn("--times nan", " --times nan", "is not A, A:B or A:B:STEP");
    Rn("--times 0:3:0.00001 (300000 frames)", " --times 0:3:0.00001", "more than 100000 times");
    Rn("--times 1:2:3:4", " --times 1:2:3:4", "is not A, A:B or A:B:STEP");
    Rn("--size 0x0", " --size 0x0", "--size '0x0'");
    Rn("--size 100000x100000", " --size 100000x100000", "--size '100000x100000'");
    Rn("--size 16384x16384 to an .mp4 (beyond the encoder)", " --size 16384x16384", "cannot write a 16384x16384 video");
    Rn("--what nosuch", " --what nosuch", "--what 'nosuch'");
    Rn("--what feature (the model has none)", " --what feature", "no feature channels");
    Rn("--format bmp", " --format bmp", "--format 'bmp'", {}, "{d}/out");
    Rn("--format flo without flow", " --format flo", "--format flo holds flow only", {}, "{d}/out");
    Rn("--stereo 3d", " --stereo 3d", "--stereo '3d'");
    Rn("--stereo with raw frames", " --stereo sbs --format exr", "--stereo makes viewable frames", {}, "{d}/out");
    Rn("--baseline 0", " --stereo sbs --baseline 0", "--baseline must lie in (0, 30]");
    Rn("--baseline 90", " --stereo anaglyph --baseline 90", "--baseline must lie in (0, 30]");
    Rn("--fps -1", " --fps -1", "--fps must lie in (0, 1000]");
    Rn("--fps 5000", " --fps 5000", "--fps must lie in (0, 1000]");
    Rn("--flow-max -1", " --what flow --flow-max -1", "--flow-max must be >= 0");
    Rn("--view of two numbers", " --view 1,2", "is not six numbers");
    Rn("--view rotation 999 degrees", " --view 999,0,0,0,0,0", "within +-360 degrees");
    Rn("--view with nan", " --view nan,0,0,0,0,0", "--view 'nan,0,0,0,0,0' is not six numbers");
    Rn("--view translation 1e30", " --view 0,0,0,1e30,0,0", "translations must lie within +-1000 model units");
    Rn("--view and --view-path", " --view 0,0,0,0,0,0 --view-path {d}/p.csv", "give one of --view and --view-path",
       [](const Ctx& x) { put_bytes(x.d / "p.csv", "t,yaw,pitch,roll,tx,ty,tz\n0,0,0,0,0,0,0\n"); });
    Rn("--view-path missing", " --view-path {d}/p.csv", "--view-path {d}/p.csv: cannot read the file");
    Rn("--view-path without its header", " --view-path {d}/p.csv", "p.csv:1: expected the header",
       [](const Ctx& x) { put_bytes(x.d / "p.csv", "0,0,0,0,0,0,0\n"); });
    Rn("--view-path times not increasing", " --view-path {d}/p.csv", "p.csv:3: times must increase",
       [](const Ctx& x) { put_bytes(x.d / "p.csv", "t,yaw,pitch,roll,tx,ty,tz\n1,0,0,0,0,0,0\n1,5,0,0,0,0,0\n"); });
    Rn("--view-path with no view", " --view-path {d}/p.csv", "holds no view", [](const Ctx& x) { put_bytes(x.d / "p.csv", "t,yaw,pitch,roll,tx,ty,tz\n"); });
    Rn("--view-path row of six fields", " --view-path {d}/p.csv", "p.csv:2: expected seven numbers",
       [](const Ctx& x) { put_bytes(x.d / "p.csv", "t,yaw,pitch,roll,tx,ty,tz\n0,0,0,0,0,0\n"); });
    Rn("--view-path row with nan", " --view-path {d}/p.csv", "p.csv:2: expected seven numbers",
       [](const Ctx& x) { put_bytes(x.d / "p.csv", "t,yaw,pitch,roll,tx,ty,tz\n0,nan,0,0,0,0,0\n"); });
    Rn("-o an existing folder", "", "exists: use --force", [](const Ctx& x) { put_bytes(x.d / "out" / "x", "x"); }, "{d}/out");
    v.back().out = "";
    Rn("--force over a folder that holds no render", " --force --what depth", "--force replaces only a folder of rendered frames",
       [](const Ctx& x) { put_bytes(x.d / "out" / "x", "x"); }, "{d}/out");
    v.back().out = "";
    Rn("-o out.txt", "", "use a video file name", {}, "{d}/out.txt");
    Rn("-o in a folder that is a file", "", "cannot write a 32x24 video to {d}/f/out.mp4", [](const Ctx& x) { put_bytes(x.d / "f", "x"); }, "{d}/f/out.mp4");
    v.back().out = "";
    Rn("--device nosuch", " --device nosuch", "unknown device selector 'nosuch'");
    v.push_back(C("VGR_KERNEL_DIR with a kernel that does not compile", "render {fit} -o {d}/out.mp4 -q", "OpenCL program 'splat/project", out,
                  broken_kernels(std::vector<std::string>{"splat/project.cl", "splat/project_lanes.cl"}), "VGR_KERNEL_DIR={d}/k"));
    v.push_back(C("VGR_KERNEL_DIR with a broken shared header", "render {fit} -o {d}/out -q --what depth", "OpenCL program 'splat/project", "{d}/out",
                  broken_kernels("common/camera.h"), "VGR_KERNEL_DIR={d}/k"));
    v.push_back(C("VGR_KERNEL_DIR not a folder", "render {fit} -o {d}/out.mp4 -q", "VGR_KERNEL_DIR '{d}/nok' is not a directory", out, {},
                  "VGR_KERNEL_DIR={d}/nok"));
    v.push_back(C("VGR_KERNEL_DIR without the kernels", "render {fit} -o {d}/out.mp4 -q", "not found in {d}/k", out,
                  [](const Ctx& x) { fs::create_directories(x.d / "k"); }, "VGR_KERNEL_DIR={d}/k"));
    v.push_back(C("VGR_DEVICE unknown", "render {fit} -o {d}/out.mp4 -q", "unknown device selector 'nosuch'", out, {}, "VGR_DEVICE=nosuch"));
    return g;
}

Group track_cases() {
    Group g{"track", true, {}};
    auto& v = g.cases;
    const std::string out = "{d}/t.csv";
    auto T = [&](const std::string& in, const std::string& more, const std::string& needle, Setup s = {}, const std::string& o = "{d}/t.csv") {
        v.push_back(C(in, "track {fit} -o " + o + " -q" + more, needle, o, s));
    };
    auto Q = [&](const std::string& in, const std::string& csv, const std::string& needle) {
        T(in, " --queries {d}/q.csv", needle, [csv](const Ctx& x) { put_bytes(x.d / "q.csv", csv); });
    };
    model_cases(v, "track MODEL -o {d}/t.csv --grid 8 -q", out, 1);
    T("--queries missing", " --queries {d}/q.csv", "cannot open {d}/q.csv");
    Q("queries CSV without header", "0,1,1\n", "q.csv:1: expected the header 't,x,y'");
    Q("queries CSV row of 2 fields", "t,x,y\n0,1,1\n0,2\n", "q.csv:3: expected 3 fields");
    Q("queries CSV x nan", "t,x,y\n0,nan,1\n", "q.csv:2: x 'nan' is not a finite number");
    Q("queries CSV t 1.5", "t,x,y\n1.5,1,1\n", "q.csv:2: t '1.5' is not a frame index");
    Q("queries CSV t 99 (past the clip)", "t,x,y\n99,1,1\n", "query 0: frame 99 is outside [0, 4)");
    Q("queries CSV point outside the image", "t,x,y\n0,1,1\n1,500,3\n", "query 1: point (500, 3) is outside the 32x24 image");
    Q("queries CSV empty", "", "q.csv: empty file");
    Q("queries CSV with no query", "t,x,y\n", "--queries {d}/q.csv holds no query");
    Q("queries CSV of binary bytes", std::string("\x00\x01\x02\xff\n", 5), "q.csv:1: expected the header 't,x,y', found '????'");
    T("--queries .txt", " --queries {d}/q.txt", "use a .csv or .npz file", [](const Ctx& x) { put_bytes(x.d / "q.txt", "t,x,y\n"); });
    auto N = [&](const std::string& in, const std::string& needle, const std::function<void(const fs::path&)>& f) {
        T(in, " --queries {d}/q.npz", needle, [f](const Ctx& x) { f(x.d / "q.npz"); });
    };
    auto npz = [](const fs::path& p, const std::vector<io::NpzMember>& m) { io::write_npz(p.string(), m); };
    N("queries npz of random bytes", "{d}/q.npz: not a zip archive", [](const fs::path& p) { put_bytes(p, std::string(700, 'k')); });
    N("queries npz cut short", "q.npz", [=](const fs::path& p) {
        npz(p, {{"query_points", {2, 3}, {0, 1, 1, 1, 2, 2}}});
        cut_file(p, 0.6);
    });
    N("queries npz with a member's bytes changed", "q.npz: member 'query_points.npy': CRC-32 mismatch", [=](const fs::path& p) {
        npz(p, {{"query_points", {2, 3}, {0, 1, 1, 1, 2, 2}}});
        smear_file(p, 0.45, 4, '\x7f');
    });
    N("queries npz without query_points", "no member 'query_points'", [=](const fs::path& p) { npz(p, {{"points", {1, 3}, {0, 1, 1}}}); });
    N("query_points [N,2]", "member 'query_points' has shape [2,2]", [=](const fs::path& p) { npz(p, {{"query_points", {2, 2}, {0, 1, 1, 1}}}); });
    N("query_points holding NaN", "member 'query_points' row 1", [=](const fs::path& p) { npz(p, {{"query_points", {2, 3}, {0, 1, 1, 1, NAN, 2}}}); });
    N("npz size [3]", "member 'size' has shape [3]", [=](const fs::path& p) { npz(p, {{"query_points", {1, 3}, {0, 1, 1}}, {"size", {3}, {1, 2, 3}, "i4"}}); });
    N("npz size 0x0", "member 'size' is not a positive integer", [=](const fs::path& p) { npz(p, {{"query_points", {1, 3}, {0, 1, 1}}, {"size", {2}, {0, 0}, "i4"}}); });
    T("neither --grid nor --queries", "", "give exactly one of --queries FILE and --grid N");
    T("--grid 0", " --grid 0", "give exactly one of --queries FILE and --grid N");
    T("--grid -4", " --grid -4", "give exactly one of --queries FILE and --grid N");
    T("--grid and --queries", " --grid 8 --queries {d}/q.csv", "give exactly one", [](const Ctx& x) { put_bytes(x.d / "q.csv", "t,x,y\n0,1,1\n"); });
    T("--grid 1000 (no point in 32x24)", " --grid 1000", "--grid 1000 leaves no query point in a 32x24 image");
    T("--grid-frame 99", " --grid 8 --grid-frame 99", "--grid-frame 99 is outside the clip (0..3)");
    T("--grid-frame -1", " --grid 8 --grid-frame -1", "--grid-frame -1 is outside the clip");
    T("--size 0x0", " --grid 8 --size 0x0", "--size '0x0'");
    T("-o tracks.txt", " --grid 8", "use a .csv or .npz file name", {}, "{d}/t.txt");
    T("--occlusion nosuch", " --grid 8 --occlusion nosuch", "--occlusion 'nosuch'");
    T("--margin -1", " --grid 8 --margin -1", "--margin must be >= 0");
    T("--min-share 2", " --grid 8 --min-share 2", "--min-share must be in [0, 1]");
    T("--gate nan", " --grid 8 --gate nan", "--gate must be a number");
    T("--viz out.gif", " --grid 8 --viz {d}/v.gif", "--viz {d}/v.gif: use a .mp4, .mov, .m4v, .avi or .mkv file name");
    T("--device nosuch", " --grid 8 --device nosuch", "unknown device selector 'nosuch'");
    v.push_back(C("VGR_KERNEL_DIR with the tracking kernel broken", "track {fit} -o {d}/t.csv --grid 8 -q", "OpenCL program 'track/track.cl' failed to build", out,
                  broken_kernels("track/track.cl"), "VGR_KERNEL_DIR={d}/k"));
    T("--min-surface-share 2", " --grid 8 --min-surface-share 2", "--min-surface-share must be in [0, 1]");
    T("--blend nosuch", " --grid 8 --blend nosuch", "--blend 'nosuch': use trimmed, median or mean");
    T("--trim 0", " --grid 8 --trim 0", "--trim must be in (0, 1]");
    return g;
}

Group eval_cases() {
    Group g{"eval", true, {}};
    auto& v = g.cases;
    const std::string out = "{d}/e.json";
    auto E = [&](const std::string& in, const std::string& more, const std::string& needle, Setup s = {}) {
        v.push_back(C(in, "eval {fit} --json " + out + " -q" + more, needle, out, s));
    };
    model_cases(v, "eval MODEL --json {d}/e.json -q --scene {scene}", out, 2);
    E("--gt-tracks missing", " --gt-tracks {d}/gt.npz", "--gt-tracks {d}/gt.npz does not exist");
    auto G = [&](const std::string& in, const std::string& needle, const std::function<void(const fs::path&)>& f) {
        E(in, " --scene {scene} --gt-tracks {d}/gt.npz", needle, [f](const Ctx& x) { f(x.d / "gt.npz"); });
    };
    auto npz = [](const fs::path& p, const std::vector<io::NpzMember>& m) { io::write_npz(p.string(), m); };
    const std::vector<float> q = {0, 5, 5, 1, 6, 6};
    G("--gt-tracks of random bytes", "{d}/gt.npz: not a zip archive", [](const fs::path& p) { put_bytes(p, std::string(2000, '\x01')); });
    G("--gt-tracks of 7 frames", "ground truth has 7 frames, the model 4", [=](const fs::path& p) {
        npz(p, {{"query_points", {2, 3}, q}, {"tracks", {2, 7, 2}, std::vector<float>(28, 3.f)}, {"occluded", {2, 7}, std::vector<float>(14, 0.f), "b1"}});
    });
    G("--gt-tracks holding queries only", "holds queries but no ground-truth tracks", [=](const fs::path& p) { npz(p, {{"query_points", {2, 3}, q}}); });
    G("--gt-tracks holding NaN", "member 'tracks' holds NaN or Inf", [=](const fs::path& p) {
        std::vector<float> t(16, 3.f);
        t[5] = NAN;
        npz(p, {{"query_points", {2, 3}, q}, {"tracks", {2, 4, 2}, t}, {"occluded", {2, 4}, std::vector<float>(8, 0.f), "b1"}});
    });
    G("--gt-tracks 3e38 px at size 16x12 (inf when scaled)", "gt.npz: member 'tracks' holds a position beyond 1e6 px", [=](const fs::path& p) {
        npz(p, {{"query_points", {2, 3}, q}, {"tracks", {2, 4, 2}, std::vector<float>(16, 3e38f)},
                {"occluded", {2, 4}, std::vector<float>(8, 0.f), "b1"}, {"size", {2}, {16, 12}, "i4"}});
    });
    G("--gt-tracks occluded of the wrong shape", "member 'occluded' has shape [2,3]", [=](const fs::path& p) {
        npz(p, {{"query_points", {2, 3}, q}, {"tracks", {2, 4, 2}, std::vector<float>(16, 3.f)}, {"occluded", {2, 3}, std::vector<float>(6, 0.f), "b1"}});
    });
    G("--gt-tracks tracks without occluded", "member 'tracks' without 'occluded'", [=](const fs::path& p) {
        npz(p, {{"query_points", {2, 3}, q}, {"tracks", {2, 4, 2}, std::vector<float>(16, 3.f)}});
    });
    G("--gt-tracks query frame 9", "gt.npz: member 'query_points' row 0 is at frame 9, outside the 4 frames of 'tracks'", [=](const fs::path& p) {
        npz(p, {{"query_points", {2, 3}, {9, 5, 5, 1, 6, 6}}, {"tracks", {2, 4, 2}, std::vector<float>(16, 3.f)},
                {"occluded", {2, 4}, std::vector<float>(8, 0.f), "b1"}});
    });
    E("--scene not a scene", " --scene {d}", "--scene {d} is not a scene folder");
    E("--scene of 3 frames (another scene)", " --scene {d}/s", "does not match the model", [](const Ctx& x) {
        prep::PrepOptions po;
        po.input = x.syn.string();
        po.output = (x.d / "s").string();
        po.frames = "0:2";
        po.quiet = true;
        prep::run_prep(po);
    });
    E("--scene with scene.json version 99", " --scene {d}/s", "scene format version 99",
      copy_scene([](const fs::path& s) { scene_json(s, [](json& j) { j["version"] = 99; }); }));
    E("--baseline nosuch", " --baseline nosuch", "--baseline 'nosuch'");
    E("--baseline lk without a scene", " --baseline lk --gt-tracks {syn}/gt_tracks.npz", "--baseline needs the scene",
      copy_model([](const fs::path&) {}));
    v.back().args = "eval {d}/m --json {d}/e.json -q --baseline lk --gt-tracks {syn}/gt_tracks.npz";
    E("--margin -1", " --margin -1", "--margin must be >= 0");
    E("--occlusion nosuch", " --occlusion nosuch", "--occlusion 'nosuch'");
    E("--json under a file", "", "cannot write {d}/f/e.json", [](const Ctx& x) { put_bytes(x.d / "f", "x"); });
    v.back().args = "eval {fit} --json {d}/f/e.json -q";
    v.back().out = "";
    E("--device nosuch", " --device nosuch", "unknown device selector 'nosuch'");
    v.push_back(C("VGR_KERNEL_DIR with the loss kernels broken", "eval {fit} --json {d}/e.json -q", "OpenCL program 'loss/ssim.cl' failed to build", out,
                  broken_kernels("loss/ssim.cl"), "VGR_KERNEL_DIR={d}/k"));
    E("--min-share 2", " --min-share 2", "--min-share must be in [0, 1]");
    E("--gate nan", " --gate nan", "--gate must be a number");
    E("--blend nosuch", " --blend nosuch", "--blend 'nosuch'");
    E("--trim 2", " --trim 2", "--trim must be in (0, 1]");
    return g;
}

Group edit_cases() {
    Group g{"edit", true, {}};
    auto& v = g.cases;
    const std::string out = "{d}/m2";
    auto Ed = [&](const std::string& in, const std::string& more, const std::string& needle, Setup s = {}) {
        v.push_back(C(in, "edit {fit} -o " + out + " -q" + more, needle, out, s));
    };
    model_cases(v, "edit MODEL -o {d}/m2 -q --remove 1", out, 3);
    Ed("no edit", "", "no edit given");
    Ed("--remove abc", " --remove abc", "--remove abc: 'abc' is not a label");
    Ed("--remove 99", " --remove 99", "--remove 99");
    Ed("--remove 0", " --remove 0", "--remove 0");
    Ed("--remove -1", " --remove -1", "--remove -1");
    Ed("--remove 1e99", " --remove 100000000000000000000", "is not a label");
    Ed("--scale 1 0", " --scale 1 0", "the scale factor must be > 0");
    Ed("--scale 1 nan", " --scale 1 nan", "'nan' is not a scale factor");
    Ed("--scale 1 -2", " --scale 1 -2", "the scale factor must be > 0");
    Ed("--scale 1 1e300 (overflows)", " --scale 1 1e300", "--scale 1 1e300");
    Ed("--move 1 1,2", " --move 1 1,2", "is not a vector dx,dy,dz");
    Ed("--move 1 a,b,c", " --move 1 a,b,c", "is not a vector dx,dy,dz");
    Ed("--move 1 inf,0,0", " --move 1 inf,0,0", "is not a vector dx,dy,dz");
    Ed("--move 1 1e30,0,0 (absurd offset)", " --move 1 1e30,0,0", "--move 1 1e30,0,0");
    Ed("--duplicate 1 1,2,3,4", " --duplicate 1 1,2,3,4", "is not a vector dx,dy,dz");
    Ed("--appearance 99", " --appearance 99 {d}/e.png", "frame 99 is outside the clip (0..3)", [](const Ctx& x) { write_png(x.d / "e.png", W, H, 3, 9); });
    Ed("--appearance image missing", " --appearance 0 {d}/e.png", "cannot read image {d}/e.png");
    Ed("--appearance image of another size", " --appearance 0 {d}/e.png", "is 16x16, the model's working size is 32x24",
       [](const Ctx& x) { write_png(x.d / "e.png", 16, 16, 3, 9); });
    Ed("--appearance image truncated", " --appearance 0 {d}/e.png", "{d}/e.png", [](const Ctx& x) {
        write_png(x.d / "e.png", W, H, 3, 9);
        cut_file(x.d / "e.png", 0.5);
    });
    Ed("--appearance EXR holding NaN", " --appearance 0 {d}/e.exr", "edited frame {d}/e.exr holds NaN or Inf", [](const Ctx& x) { write_exr(x.d / "e.exr", W, H, 3, 0.5f, 4, NAN); });
    Ed("--mask before any --appearance", " --mask {d}/k.png", "must follow the --appearance", [](const Ctx& x) { write_png(x.d / "k.png", W, H, 1, 255); });
    Ed("--mask all zero", " --appearance 0 {d}/e.png --mask {d}/k.png", "has no non-zero pixel", [](const Ctx& x) {
        write_png(x.d / "e.png", W, H, 3, 9);
        write_png(x.d / "k.png", W, H, 1, 0);
    });
    Ed("--mask of another size", " --appearance 0 {d}/e.png --mask {d}/k.png", "is 8x8", [](const Ctx& x) {
        write_png(x.d / "e.png", W, H, 3, 9);
        write_png(x.d / "k.png", 8, 8, 1, 255);
    });
    Ed("--mask given twice", " --appearance 0 {d}/e.png --mask {d}/k.png --mask {d}/k.png", "already has a mask", [](const Ctx& x) {
        write_png(x.d / "e.png", W, H, 3, 9);
        write_png(x.d / "k.png", W, H, 1, 255);
    });
    Ed("--steps 0", " --appearance 0 {d}/e.png --steps 0", "--steps 0: use 1..100000", [](const Ctx& x) { write_png(x.d / "e.png", W, H, 3, 9); });
    Ed("--steps abc", " --appearance 0 {d}/e.png --steps abc", "'abc' is not a number of steps", [](const Ctx& x) { write_png(x.d / "e.png", W, H, 3, 9); });
    Ed("-o exists and is not empty", " --remove 1", "exists and is not empty", [](const Ctx& x) { put_bytes(x.d / "m2" / "x", "x"); });
    v.back().out = "";
    Ed("-o is a file", " --remove 1", "exists and is not a folder", [](const Ctx& x) { put_bytes(x.d / "m2", "x"); });
    v.back().out = "";
    Ed("--force over a folder that is no model", " --remove 1 --force", "--force replaces only a model folder", [](const Ctx& x) { put_bytes(x.d / "m2" / "x", "x"); });
    v.back().out = "";
    Ed("--device nosuch with an appearance edit", " --appearance 0 {d}/e.png --device nosuch", "unknown device selector 'nosuch'", [](const Ctx& x) { write_png(x.d / "e.png", W, H, 3, 200); });
    v.push_back(C("VGR_KERNEL_DIR with the re-fit kernel broken", "edit {fit} -o {d}/m2 -q --appearance 0 {d}/e.png", "OpenCL program 'edit/recolor.cl' failed to build", out,
                  [](const Ctx& x) {
                      broken_kernels("edit/recolor.cl")(x);
                      write_png(x.d / "e.png", W, H, 3, 200);
                  },
                  "VGR_KERNEL_DIR={d}/k"));
    return g;
}

Group export_cases() {
    Group g{"export", true, {}};
    auto& v = g.cases;
    const std::string out = "{d}/x.ply";
    auto X = [&](const std::string& in, const std::string& more, const std::string& needle, const std::string& o = "{d}/x.ply", Setup s = {}) {
        v.push_back(C(in, "export {fit} -q" + more, needle, o, s));
    };
    v.push_back(C("model path does not exist", "export {d}/nothing --ply {d}/x.ply", "model {d}/nothing does not exist", out));
    model_cases(v, "export MODEL --ply {d}/x.ply", out, -1);
    X("neither --ply nor --ply-sequence", "", "give exactly one of --ply FILE and --ply-sequence DIR", "");
    X("both --ply and --ply-sequence", " --ply {d}/x.ply --ply-sequence {d}/seq", "give exactly one");
    X("--ply x.txt", " --ply {d}/x.txt", "use a .ply file name", "{d}/x.txt");
    X("--time 99", " --ply {d}/x.ply --time 99", "--time '99': times must lie in the clip, 0..3");
    X("--time -1", " --ply {d}/x.ply --time -1", "times must lie in the clip");
    X("--time 1:2", " --ply {d}/x.ply --time 1:2", "takes one frame number");
    X("--time abc", " --ply {d}/x.ply --time abc", "--time 'abc'");
    X("--time inf", " --ply {d}/x.ply --time inf", "--time 'inf'");
    X("--times with --ply", " --ply {d}/x.ply --times 0:3", "--times goes with --ply-sequence");
    X("--time with --ply-sequence", " --ply-sequence {d}/seq --time 1", "--time goes with --ply", "{d}/seq");
    X("--box-scale 0", " --ply {d}/x.ply --box-scale 0", "--box-scale must be a positive number");
    X("--box-scale -1", " --ply {d}/x.ply --box-scale -1", "--box-scale must be a positive number");
    X("--box-scale nan", " --ply {d}/x.ply --box-scale nan", "--box-scale must be a positive number, at most 1e6");
    X("--box-scale 1e300 (overflows float)", " --ply {d}/x.ply --box-scale 1e300", "--box-scale must be a positive number, at most 1e6");
    X("--times 3:0", " --ply-sequence {d}/seq --times 3:0", "the range ends before it starts", "{d}/seq");
    X("--times 0:3:1e-6 (3 million files)", " --ply-sequence {d}/seq --times 0:3:0.000001", "more than 100000 times", "{d}/seq");
    X("--ply-sequence exists and is not empty", " --ply-sequence {d}/seq", "exists and is not empty", "", [](const Ctx& x) { put_bytes(x.d / "seq" / "x", "x"); });
    X("--ply-sequence is a file", " --ply-sequence {d}/seq", "exists and is not a folder", "", [](const Ctx& x) { put_bytes(x.d / "seq", "x"); });
    X("--force over a folder that is no PLY sequence", " --ply-sequence {d}/seq --force", "--force replaces only a PLY sequence", "",
      [](const Ctx& x) { put_bytes(x.d / "seq" / "x", "x"); });
    X("--ply under a file", " --ply {d}/f/x.ply", "cannot write {d}/f/x.ply", "", [](const Ctx& x) { put_bytes(x.d / "f", "x"); });
    return g;
}

Group other_cases() {
    Group g{"misc", false, {}};
    auto& v = g.cases;
    // the command line itself
    v.push_back(C("no subcommand", "", "A subcommand is required"));
    v.push_back(C("unknown option", "--nosuch", "--nosuch"));
    v.push_back(C("unknown subcommand", "rendr x", "unknown subcommand 'rendr' (did you mean 'render'?)"));
    v.push_back(C("render without a model", "render -o {d}/o.mp4", "model is required", "{d}/o.mp4"));
    v.push_back(C("fit without -o", "fit {scene}", "--output is required"));
    v.push_back(C("prep with an unknown option", "prep {syn} -o {d}/o --colour", "--colour", "{d}/o"));
    // synth
    auto Sy = [&](const std::string& in, const std::string& more, const std::string& needle, Setup s = {}) {
        v.push_back(C(in, "synth -o {d}/o -q" + more, needle, "{d}/o", s));
    };
    Sy("unknown scene", " nosuch", "unknown synthetic scene 'nosuch'");
    Sy("--size 0x0", " --size 0x0", "--size '0x0'");
    Sy("--size 8x8", " --size 8x8", "width and height must be in 16..4096");
    Sy("--size 10000x10000", " --size 10000x10000", "width and height must be in 16..4096");
    Sy("--frames 1", " --frames 1", "--frames must be in 2..10000");
    Sy("--frames -3", " --frames -3", "--frames must be in 2..10000");
    Sy("--substeps 0", " --substeps 0", "--substeps must be in 1..64");
    Sy("--frames 10000 --substeps 64", " --frames 10000 --substeps 64", "more than 10000 frames");
    Sy("--seed -1", " --seed -1", "--seed: must be >= 0, not -1");
    Sy("--exact-prior 300", " --exact-prior 300", "--exact-prior must be in 1..256");
    Sy("-o exists and is not empty", "", "exists and is not empty", [](const Ctx& x) { put_bytes(x.d / "o" / "x", "x"); });
    v.back().out = "";
    Sy("-o is a file", "", "exists and is not a folder", [](const Ctx& x) { put_bytes(x.d / "o", "x"); });
    v.back().out = "";
    Sy("--force over a folder that is no synth clip", " --force", "--force replaces only a synth folder", [](const Ctx& x) { put_bytes(x.d / "o" / "x", "x"); });
    v.back().out = "";
    // devices
    v.push_back(C("devices --device nosuch", "devices --device nosuch", "unknown device selector 'nosuch'"));
    v.push_back(C("devices --device 9:9", "devices --device 9:9", "no device 9:9"));
    v.push_back(C("devices --json --device nosuch", "devices --json --device nosuch", "unknown device selector 'nosuch'"));
    // bench
    auto Bn = [&](const std::string& in, const std::string& args, const std::string& needle, Setup s = {}) {
        v.push_back(C(in, "bench " + args, needle, "{d}/b.json", s));
    };
    Bn("no benchmark named", "", "name a benchmark");
    Bn("unknown benchmark", "nosuch", "nosuch");
    Bn("--compare with one file", "--compare {d}/a.json", "--compare");
    Bn("--compare a missing file", "--compare {d}/a.json {d}/b.json", "--compare: cannot open {d}/a.json");
    Bn("--compare a file that is not JSON", "--compare {d}/a.json {d}/a.json", "is not JSON", [](const Ctx& x) { put_bytes(x.d / "a.json", "{{"); });
    Bn("--compare JSON without 'benchmark'", "--compare {d}/a.json {d}/a.json", "is not a vgr bench result", [](const Ctx& x) { put_bytes(x.d / "a.json", "{}"); });
    Bn("--compare two kinds of result", "--compare {d}/a.json {d}/c.json", "is a 'step' result", [](const Ctx& x) {
        put_bytes(x.d / "a.json", "{\"benchmark\": \"step\"}");
        put_bytes(x.d / "c.json", "{\"benchmark\": \"fps\"}");
    });
    Bn("splat --gaussians 0", "splat --gaussians 0 --json {d}/b.json", "--gaussians must be in 1..50000000");
    Bn("splat --size 0x0", "splat --size 0x0 --json {d}/b.json", "--size '0x0'");
    Bn("splat --repeats 0", "splat --repeats 0 --json {d}/b.json", "--repeats must be >= 1");
    Bn("splat --P -1", "splat --P -1 --json {d}/b.json", "P, L must be >= 0");
    Bn("splat --gaussians 50000000 --size 8192x8192 (beyond memory)", "splat --gaussians 50000000 --size 8192x8192 --json {d}/b.json", "50000000 random Gaussians needs about 33.9 GiB of host memory");
    Bn("splat --device nosuch", "splat --device nosuch --json {d}/b.json", "unknown device selector 'nosuch'");
    Bn("step --gaussians 0", "step --gaussians 0 --json {d}/b.json", "--gaussians must be in 1..20000000");
    Bn("step --size 4x4", "step --size 4x4 --json {d}/b.json", "--size must lie between 8x8 and 8192x8192");
    Bn("step --frames 1", "step --frames 1 --json {d}/b.json", "--frames must be in 2..1000");
    Bn("step --devices nosuch", "step --devices nosuch --json {d}/b.json", "unknown device selector 'nosuch'");
    Bn("fps --repeats 0", "fps --repeats 0 --json {d}/b.json", "--repeats");
    Bn("sweep --gaussians-list 0", "sweep --gaussians-list 0,10 --json {d}/b.json", "--gaussians-list: '0' is not a count");
    Bn("sweep --sizes 0x0", "sweep --sizes 0x0,64x64 --json {d}/b.json", "--sizes '0x0'");
    Bn("flow --methods nosuch", "flow --input {syn}/images --size 32x24 --methods nosuch --json {d}/b.json", "unknown flow method 'nosuch'");
    Bn("flow --methods pcaflow at 32x24", "flow --input {syn}/images --size 32x24 --methods pcaflow --json {d}/b.json",
       "--methods pcaflow needs frames of at least 64x64 px (OpenCV's fails below), not 32x24: give a larger --size");
    Bn("flow --size 0x0", "flow --input {syn}/images --size 0x0 --json {d}/b.json", "--size '0x0'");
    Bn("flow --input missing", "flow --input {d}/none.avi --size 32x24 --methods dis-fast --json {d}/b.json", "{d}/none.avi");
    Bn("flow --input a corrupt video", "flow --input {d}/v.avi --size 32x24 --methods dis-fast --json {d}/b.json", "cannot decode video",
       [](const Ctx& x) { put_bytes(x.d / "v.avi", std::string(3000, 'v')); });
    return g;
}

std::vector<Group> all_groups() {
    return {prep_cases(), fit_cases(), render_cases(), track_cases(), eval_cases(), edit_cases(), export_cases(), other_cases()};
}

// The table's heading of a group.
std::string group_title(const std::string& name) {
    if (name == "prep") return "vgr prep: videos, images, priors, options";
    if (name == "fit") return "vgr fit: scene folders, options, --config, checkpoints";
    if (name == "render") return "vgr render: model folders, options, kernels, sizes";
    if (name == "track") return "vgr track: model folders, queries, options";
    if (name == "eval") return "vgr eval: model folders, ground truth, scenes, options";
    if (name == "edit") return "vgr edit: model folders, edits, images";
    if (name == "export") return "vgr export: model folders, times, outputs";
    return "the command line, vgr synth, vgr devices, vgr bench";
}

const Group& group(const std::string& name) {
    static const std::vector<Group> all = all_groups();
    for (const auto& g : all)
        if (g.name == name) return g;
    FAIL("no group " << name);
    return all.front();
}

// --- the table in docs/bad-input.md -----------------------------------------------------------------

std::string md_cell(std::string s) {
    for (size_t at = s.find('|'); at != std::string::npos; at = s.find('|', at + 2)) s.replace(at, 1, "\\|");
    return s;
}

// `vgr ARGS` as the table shows it: the paths as placeholders, the binary as `vgr`.
std::string table_row(const Group& g, size_t i) {
    const Case& c = g.cases[i];
    std::string cmd = "vgr " + c.args;
    if (!c.env.empty()) cmd = c.env + " " + cmd;
    while (!cmd.empty() && cmd.back() == ' ') cmd.pop_back();
    return "| " + id_of(g, i) + " | " + md_cell(c.input) + " | `" + md_cell(cmd) + "` | " + md_cell(c.needle) + " |";
}

const char* kBegin = "<!-- cases: generated by tests/test_bad_input.cpp (VGR_WRITE_BAD_INPUT_DOC=1) -->";
const char* kEnd = "<!-- end of cases -->";

}  // namespace

TEST_CASE("bad input: vgr prep refuses broken videos, images, priors and options") { run_group(group("prep")); }
TEST_CASE("bad input: vgr fit refuses broken scenes, options, configs and checkpoints") { run_group(group("fit")); }
TEST_CASE("bad input: vgr render refuses broken models, options, kernels and sizes") { run_group(group("render")); }
TEST_CASE("bad input: vgr track refuses broken models, queries and options") { run_group(group("track")); }
TEST_CASE("bad input: vgr eval refuses broken models, ground truth, scenes and options") { run_group(group("eval")); }
TEST_CASE("bad input: vgr edit refuses broken models, edits and images") { run_group(group("edit")); }
TEST_CASE("bad input: vgr export refuses broken models, times and outputs") { run_group(group("export")); }
TEST_CASE("bad input: the command line, vgr synth, devices and bench refuse absurd options") { run_group(group("misc")); }

// `vgr bench flow` prints its table as it goes, so a bad --grid or --track-frames ends it after some lines
// (src/app/cmd_bench.cpp would check them first); the library refuses them rather than looping without end.
TEST_CASE("bad input: the flow benchmark's track test refuses --grid 0 and fewer than 2 frames instead of looping") {
    const cv::Mat rgb(24, 32, CV_8UC3, cv::Scalar(90, 120, 150));
    const prep::FlowMethod m = prep::flow_method_from_name("dis-fast");
    CHECK_THROWS_AS(prep::evaluate_tracks(rgb, m, 4, 0, 7), InputError);
    CHECK_THROWS_AS(prep::evaluate_tracks(rgb, m, 4, -3, 7), InputError);
    CHECK_THROWS_AS(prep::evaluate_tracks(rgb, m, 0, 8, 7), InputError);
    CHECK_THROWS_AS(prep::evaluate_tracks(rgb, m, 1, 8, 7), InputError);
    const std::vector<cv::Mat> flows(3, cv::Mat(24, 32, CV_32FC2, cv::Scalar(0, 0)));
    const std::vector<prep::Consistency> cons(3);
    CHECK_THROWS_AS(prep::chain_tracks(0, 0, flows, flows, cons, cons), InputError);
}

TEST_CASE("bad input: docs/bad-input.md lists every case of the table, and nothing else") {
    const fs::path doc = fs::path(VGR_SOURCE_DIR) / "docs" / "bad-input.md";
    std::vector<std::string> rows;
    size_t total = 0;
    for (const auto& g : all_groups()) {
        rows.push_back("");
        rows.push_back("### " + group_title(g.name) + " (" + g.name + "-NN)");
        rows.push_back("");
        rows.push_back("| id | bad input | command | the one line holds |");
        rows.push_back("|---|---|---|---|");
        for (size_t i = 0; i < g.cases.size(); ++i) rows.push_back(table_row(g, i));
        total += g.cases.size();
    }
    std::string table = std::string(kBegin) + "\n";
    for (const auto& r : rows) table += r + "\n";
    table += "\n" + std::string(kEnd);
    std::string text = fs::exists(doc) ? file_bytes(doc) : std::string();
    const size_t a = text.find(kBegin), b = text.find(kEnd);
    if (const char* w = std::getenv("VGR_WRITE_BAD_INPUT_DOC"); w && std::string(w) == "1") {
        const bool markers = a != std::string::npos && b != std::string::npos;
        REQUIRE_MESSAGE(markers, doc.string() << " has no table markers");
        put_bytes(doc, text.substr(0, a) + table + text.substr(b + std::string(kEnd).size()));
        MESSAGE("rewrote the table of " << doc.string() << " (" << total << " cases)");
        return;
    }
    REQUIRE_MESSAGE(a != std::string::npos, doc.string() << " has no table (run with VGR_WRITE_BAD_INPUT_DOC=1)");
    REQUIRE(b != std::string::npos);
    const std::string have = text.substr(a, b + std::string(kEnd).size() - a);
    std::set<std::string> in_doc;
    {
        std::stringstream ss(have);
        std::string line;
        while (std::getline(ss, line))
            if (line.rfind("| ", 0) == 0 && line.find("| id |") != 0) in_doc.insert(line);
    }
    size_t missing = 0;
    for (const auto& r : rows)
        if (r.rfind("| ", 0) == 0 && r.find("| id |") != 0 && !in_doc.count(r)) {
            ++missing;
            INFO("row missing from docs/bad-input.md: " << r);
            CHECK(false);
        }
    CHECK(in_doc.size() == total);  // no row for a case that is gone
    CHECK(have == table);           // and in this order
    CHECK(total >= 150);
    MESSAGE(total << " cases, " << missing << " rows missing from the doc");
}
