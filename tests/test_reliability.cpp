// Owns: the reliability tests of issue 11 — `vgr fit` run as a child process and stopped by SIGINT / SIGTERM
// or killed by SIGKILL at every stage of a checkpoint save and at random moments, then resumed to the model
// of the uninterrupted fit (bit for bit on devices without float atomics); damaged checkpoint and model
// files refused naming the file; --resume refusing another configuration or scene naming the key;
// --checkpoint-minutes (validated, and writing checkpoints by wall time); `vgr fit` checking everything
// before writing; an unknown subcommand named; `vgr prep` and `vgr fit VIDEO` leaving nothing at SIGINT.
#include <algorithm>
#include <chrono>
#include <csignal>
#include <cstring>
#include <fcntl.h>
#include <filesystem>
#include <fstream>
#include <functional>
#include <random>
#include <string>
#include <sys/wait.h>
#include <thread>
#include <unistd.h>
#include <vector>

#include <nlohmann/json.hpp>

#include "eval/synth.hpp"
#include "host/device.hpp"
#include "host/errors.hpp"
#include "io/atomic_file.hpp"
#include "io/checksum.hpp"
#include "model/model.hpp"
#include "prep/prep.hpp"
#include "run_cli.hpp"
#include "scratch_dir.hpp"
#include "train/fit_state.hpp"
#include "train/trainer.hpp"

extern char** environ;

using namespace vgr;
namespace fs = std::filesystem;

namespace {

// --- a `vgr` child process -------------------------------------------------------------------------

// `vgr ARGS` started with fork/exec, stdout and stderr into `log`, `env` ("NAME=VALUE") added to the
// environment. Killed (SIGKILL) and reaped on destruction if still running.
class Child {
public:
    Child(const std::vector<std::string>& args, const fs::path& log, const std::vector<std::string>& env = {}) : log_(log) {
        // Everything the child needs is built before fork: between fork and exec only async-signal-safe calls.
        std::vector<std::string> argv_s = {VGR_CLI_PATH};
        argv_s.insert(argv_s.end(), args.begin(), args.end());
        std::vector<std::string> env_s;
        for (char** e = environ; *e; ++e) {
            const std::string kv = *e;
            const std::string name = kv.substr(0, kv.find('='));
            bool replaced = false;
            for (const auto& x : env) replaced = replaced || x.substr(0, x.find('=')) == name;
            if (!replaced) env_s.push_back(kv);
        }
        env_s.insert(env_s.end(), env.begin(), env.end());
        std::vector<char*> argv, envp;
        for (auto& s : argv_s) argv.push_back(s.data());
        argv.push_back(nullptr);
        for (auto& s : env_s) envp.push_back(s.data());
        envp.push_back(nullptr);
        const std::string log_s = log.string();
        pid_ = ::fork();
        REQUIRE(pid_ >= 0);
        if (pid_ == 0) {
            const int fd = ::open(log_s.c_str(), O_WRONLY | O_CREAT | O_TRUNC, 0644);
            if (fd >= 0) {
                ::dup2(fd, 1);
                ::dup2(fd, 2);
                ::close(fd);
            }
            ::execve(argv[0], argv.data(), envp.data());
            ::_exit(127);
        }
    }
    ~Child() {
        if (running()) {
            ::kill(pid_, SIGKILL);
            ::waitpid(pid_, &status_, 0);
        }
    }
    Child(const Child&) = delete;
    Child& operator=(const Child&) = delete;

    bool running() {
        if (done_) return false;
        if (::waitpid(pid_, &status_, WNOHANG) == pid_) done_ = true;
        return !done_;
    }
    // Waits until `cond` holds while the child runs (true), or until it ends or `timeout_s` pass (false).
    bool wait_for(const std::function<bool()>& cond, double timeout_s = 120) {
        const auto t0 = std::chrono::steady_clock::now();
        while (running()) {
            if (cond()) return true;
            if (std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count() > timeout_s) return false;
            std::this_thread::sleep_for(std::chrono::milliseconds(2));
        }
        return false;
    }
    void signal(int sig) { ::kill(pid_, sig); }
    // Waits for the end (at most `timeout_s`, then SIGKILL and a failure); the raw wait status.
    int wait(double timeout_s = 180) {
        const auto t0 = std::chrono::steady_clock::now();
        while (running()) {
            if (std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count() > timeout_s) {
                ::kill(pid_, SIGKILL);
                ::waitpid(pid_, &status_, 0);
                done_ = true;
                FAIL("vgr did not end within " << timeout_s << " s");
            }
            std::this_thread::sleep_for(std::chrono::milliseconds(5));
        }
        return status_;
    }
    pid_t pid() const { return pid_; }
    std::string output() const {
        std::ifstream in(log_);
        return std::string((std::istreambuf_iterator<char>(in)), std::istreambuf_iterator<char>());
    }

private:
    fs::path log_;
    pid_t pid_ = -1;
    int status_ = 0;
    bool done_ = false;
};

int exit_code(int status) { return WIFEXITED(status) ? WEXITSTATUS(status) : -1; }
int term_signal(int status) { return WIFSIGNALED(status) ? WTERMSIG(status) : 0; }

// Runs `vgr ARGS` to its end; its exit code (-1 when killed), its output in *out.
int run_vgr(const std::vector<std::string>& args, const fs::path& log, std::string* out = nullptr,
            const std::vector<std::string>& env = {}) {
    Child c(args, log, env);
    const int st = c.wait();
    if (out) *out = c.output();
    return exit_code(st);
}

size_t lines(const std::string& s) { return (size_t)std::count(s.begin(), s.end(), '\n'); }

// --- the small fit ---------------------------------------------------------------------------------

// A `vgr synth layers` clip of 64x48, 8 frames, prepared into d/scene (in this process: no signals here).
fs::path make_small_scene(const fs::path& d) {
    eval::SynthOptions so;
    so.width = 64, so.height = 48, so.frames = 8, so.seed = 2;
    eval::write_synth(so, (d / "syn").string());
    prep::PrepOptions po;
    po.input = (d / "syn").string();
    po.output = (d / "scene").string();
    po.quiet = true;
    prep::run_prep(po);
    return d / "scene";
}

// The fit options of these tests (--config): small and fast, densification and ARAP rebuilds inside, a
// checkpoint every 10 steps and none by wall time unless a test asks.
fs::path write_config(const fs::path& d, const nlohmann::json& extra = nlohmann::json::object()) {
    nlohmann::json j = {{"P", 2},          {"L", 2},           {"init_gaussians", 300}, {"max_gaussians", 1000},
                        {"init_opacity", 0.5}, {"densify_from", 20}, {"densify_every", 20}, {"opacity_reset_every", 0},
                        {"grad_threshold", 0.005}, {"arap_nodes", 32}, {"arap_every", 15}, {"log_every", 5},
                        {"checkpoint_every", 10}, {"checkpoint_minutes", 0}};
    for (auto it = extra.begin(); it != extra.end(); ++it) j[it.key()] = it.value();
    const fs::path f = d / ("config-" + std::to_string(std::hash<std::string>()(j.dump())) + ".json");
    std::ofstream(f) << j.dump();
    return f;
}

std::vector<std::string> fit_args(const fs::path& scene, const fs::path& out, const fs::path& config, int iters) {
    return {"fit", scene.string(), "-o", out.string(), "--config", config.string(), "--iters", std::to_string(iters), "-q"};
}

nlohmann::json read_json(const fs::path& p) {
    std::ifstream in(p);
    REQUIRE_MESSAGE(in.good(), "cannot open " << p.string());
    return nlohmann::json::parse(in);
}

int checkpoint_step(const fs::path& dir) { return read_json(dir / "state.json").at("step").get<int>(); }

// The step of the checkpoint in `dir` while a fit may be replacing it: -1 when there is none (or it just
// moved).
int step_now(const fs::path& dir) {
    try {
        std::ifstream in(dir / "state.json");
        if (!in) return -1;
        return nlohmann::json::parse(in).at("step").get<int>();
    } catch (const std::exception&) {
        return -1;
    }
}

bool has_lines(const fs::path& f) {
    std::error_code ec;
    return fs::is_regular_file(f, ec) && fs::file_size(f, ec) > 0;
}

std::string bytes_of(const fs::path& f) {
    std::ifstream in(f, std::ios::binary);
    return std::string((std::istreambuf_iterator<char>(in)), std::istreambuf_iterator<char>());
}

// log.jsonl without the `seconds` of each line (wall time).
std::vector<nlohmann::json> log_without_time(const fs::path& f) {
    std::ifstream in(f);
    std::vector<nlohmann::json> v;
    std::string line;
    while (std::getline(in, line)) {
        auto j = nlohmann::json::parse(line);
        j.erase("seconds");
        v.push_back(j);
    }
    return v;
}

// Devices with float atomics sum gradients in no fixed order: there a resumed fit is close, not identical.
bool atomic_gradients() {
    const char* env = std::getenv("VGR_GRAD_REDUCE");
    return env && *env ? std::string(env) == "atomic" : select_device("").float_atomic_add;
}

// The fit in `got` is the uninterrupted fit in `ref`: every model array byte for byte (and model.json when
// the options were the same) and every log line but its time; only `got`'s checkpoint/ is left.
void same_fit(const fs::path& ref, const fs::path& got, bool same_options = true) {
    INFO("fit " << got.string() << " against " << ref.string());
    REQUIRE(fs::is_regular_file(got / "model" / "model.json"));
    REQUIRE(fs::is_regular_file(got / "summary.json"));
    CHECK(fs::is_directory(got / "checkpoint"));
    CHECK_FALSE(fs::exists(got / "checkpoint.tmp"));
    CHECK_FALSE(fs::exists(got / "checkpoint.old"));
    const auto a = load_model((ref / "model").string()), b = load_model((got / "model").string());
    if (atomic_gradients()) {
        MESSAGE("float atomics: the resumed fit is compared loosely");
        CHECK(std::abs((double)a.count - (double)b.count) < 0.1 * a.count);
        return;
    }
    for (const auto& g : param_groups(a.config)) {
        const std::string f = std::string(g.name) + ".npy";
        INFO("array " << f);
        CHECK(bytes_of(ref / "model" / f) == bytes_of(got / "model" / f));
    }
    if (same_options) CHECK(bytes_of(ref / "model" / "model.json") == bytes_of(got / "model" / "model.json"));
    const auto la = log_without_time(ref / "log.jsonl"), lb = log_without_time(got / "log.jsonl");
    REQUIRE(la.size() == lb.size());
    for (size_t i = 0; i < la.size(); ++i) {
        INFO("log line " << i);
        CHECK(la[i] == lb[i]);
    }
}

// Flips one bit of the first float of an .npy's data (the header is padded to a multiple of 64 bytes; the
// low mantissa bit keeps the value finite, so only the checksum sees it).
void damage_npy(const fs::path& f) {
    std::string b = bytes_of(f);
    const size_t header = 10 + (size_t)(unsigned char)b[8] + 256 * (size_t)(unsigned char)b[9];
    REQUIRE(b.size() > header);
    b[header] = (char)(b[header] ^ 1);
    std::ofstream(f, std::ios::binary | std::ios::trunc) << b;
}

}  // namespace

// ---------------------------------------------------------------------------------------------------

TEST_CASE("reliability: SIGINT stops a fit with a checkpoint that --resume finishes to the uninterrupted model, SIGTERM too") {
    const auto t0 = std::chrono::steady_clock::now();
    const fs::path d = test::scratch_dir("rel-int");
    const fs::path scene = make_small_scene(d), cfg = write_config(d);
    const int N = 150;
    std::string out;
    REQUIRE(run_vgr(fit_args(scene, d / "ref", cfg, N), d / "ref.txt", &out) == 0);

    {  // SIGINT once the loop runs (the first log line is there): exit 130, one line, a checkpoint only
        Child c(fit_args(scene, d / "cut", cfg, N), d / "cut.txt");
        REQUIRE(c.wait_for([&] { return has_lines(d / "cut" / "log.jsonl"); }));
        c.signal(SIGINT);
        const int st = c.wait();
        const std::string o = c.output();
        INFO("output: " << o);
        REQUIRE(exit_code(st) == 130);
        CHECK(lines(o) == 1);
        const int step = checkpoint_step(d / "cut" / "checkpoint");
        MESSAGE("interrupted at step " << step);
        CHECK(step > 0);
        CHECK(step < N);
        CHECK(o == "vgr fit: interrupted at step " + std::to_string(step) + "; checkpoint written, resume with --resume\n");
        CHECK_FALSE(fs::exists(d / "cut" / "model"));
        CHECK_FALSE(fs::exists(d / "cut" / "summary.json"));
        CHECK_FALSE(fs::exists(d / "cut" / "checkpoint.tmp"));
        CHECK_FALSE(fs::exists(d / "cut" / "checkpoint.old"));
        // What a process killed while writing the final outputs leaves (another process id): removed on resume.
        fs::create_directories(d / "cut" / ".model.tmp-999999");
        std::ofstream(d / "cut" / ".model.tmp-999999" / "means.npy") << "x";
        std::ofstream(d / "cut" / "log.jsonl.tmp999999") << "x";
        // --resume alone: the options are the checkpoint's.
        REQUIRE(run_vgr({"fit", scene.string(), "-o", (d / "cut").string(), "--resume", "-q"}, d / "resume.txt", &out) == 0);
        same_fit(d / "ref", d / "cut");
        CHECK_FALSE(fs::exists(d / "cut" / ".model.tmp-999999"));
        CHECK_FALSE(fs::exists(d / "cut" / "log.jsonl.tmp999999"));
    }
    {  // SIGTERM: exit 143, a checkpoint
        Child c(fit_args(scene, d / "term", cfg, N), d / "term.txt");
        REQUIRE(c.wait_for([&] { return has_lines(d / "term" / "log.jsonl"); }));
        c.signal(SIGTERM);
        const int st = c.wait();
        INFO("output: " << c.output());
        CHECK(exit_code(st) == 143);
        CHECK(c.output().find("interrupted at step") != std::string::npos);
        CHECK(checkpoint_step(d / "term" / "checkpoint") < N);
    }
    MESSAGE("took " << std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count() << " s");
    fs::remove_all(d);
}

TEST_CASE("reliability: SIGKILL at every stage of a checkpoint save and at random moments still resumes to the same model") {
    const auto t0 = std::chrono::steady_clock::now();
    const fs::path d = test::scratch_dir("rel-kill");
    const fs::path scene = make_small_scene(d), cfg = write_config(d);
    const int N = 50;
    std::string out;
    REQUIRE(run_vgr(fit_args(scene, d / "ref", cfg, N), d / "ref.txt", &out) == 0);
    auto resume = [&](const fs::path& dir) {
        std::string o;
        const int code = run_vgr({"fit", scene.string(), "-o", dir.string(), "--resume"}, d / "resume.txt", &o);
        INFO("resume output: " << o);
        REQUIRE(code == 0);
        return o;
    };

    // Killed when the save of step 20 reaches each stage (the save of step 10 is whole).
    struct Stage {
        const char* name;
        bool checkpoint, old, tmp_whole;  // what the folder holds afterwards
        int resumes_at;
    };
    for (const Stage& s : {Stage{"model", true, false, false, 10}, Stage{"arrays", true, false, false, 10},
                           Stage{"manifest", true, false, true, 10}, Stage{"rotated", false, true, true, 10},
                           Stage{"renamed", true, true, false, 20}}) {
        CAPTURE(s.name);
        const fs::path dir = d / (std::string("kill-") + s.name);
        Child c(fit_args(scene, dir, cfg, N), d / "kill.txt", {std::string("VGR_TEST_CHECKPOINT_KILL=") + s.name + "@20"});
        const int st = c.wait();
        REQUIRE(term_signal(st) == SIGKILL);
        CHECK(fs::exists(dir / "checkpoint" / "state.json") == s.checkpoint);
        CHECK(fs::exists(dir / "checkpoint.old" / "state.json") == s.old);
        CHECK(fs::exists(dir / "checkpoint.tmp" / "state.json") == s.tmp_whole);
        const std::string o = resume(dir);
        CHECK(o.find("resuming at step " + std::to_string(s.resumes_at)) != std::string::npos);
        CHECK((o.find("checkpoint.old") != std::string::npos) == (std::string(s.name) == "rotated"));
        same_fit(d / "ref", dir);
    }

    // At random moments once the first checkpoint is there; every save pauses 40 ms at each of its five
    // stages, so most kills land inside one.
    std::random_device rd;
    for (int round = 0; round < 2; ++round) {
        const fs::path dir = d / ("random-" + std::to_string(round));
        const int delay_ms = (int)(rd() % 700);
        CAPTURE(delay_ms);
        Child c(fit_args(scene, dir, cfg, N), d / "random.txt", {"VGR_TEST_CHECKPOINT_PAUSE_MS=40"});
        REQUIRE(c.wait_for([&] { return fs::exists(dir / "checkpoint" / "state.json"); }));
        std::this_thread::sleep_for(std::chrono::milliseconds(delay_ms));
        c.signal(SIGKILL);
        const int st = c.wait();
        if (term_signal(st) != SIGKILL) {
            MESSAGE("the fit ended before the kill after " << delay_ms << " ms");
            continue;
        }
        MESSAGE("killed " << delay_ms << " ms after the first checkpoint; left: checkpoint "
                          << fs::exists(dir / "checkpoint") << ", checkpoint.old " << fs::exists(dir / "checkpoint.old")
                          << ", checkpoint.tmp " << fs::exists(dir / "checkpoint.tmp"));
        resume(dir);
        same_fit(d / "ref", dir);
    }

    {  // a second SIGINT ends the fit at once (here while a save pauses); the checkpoints stay usable
        const fs::path dir = d / "twice";
        Child c(fit_args(scene, dir, cfg, N), d / "twice.txt", {"VGR_TEST_CHECKPOINT_PAUSE_MS=3000"});
        REQUIRE(c.wait_for([&] { return fs::exists(dir / "checkpoint.tmp" / "model" / "model.json"); }));
        c.signal(SIGINT);
        std::this_thread::sleep_for(std::chrono::milliseconds(100));
        c.signal(SIGINT);
        const int st = c.wait(10);  // well before the 3 s pause ends
        CHECK(term_signal(st) == SIGINT);
        // The first save was cut: no checkpoint to resume from, and --resume says so in one line.
        int code = 0;
        const std::string o = test::run_cli("fit " + scene.string() + " -o " + dir.string() + " --resume", &code);
        CHECK(code == 1);
        CHECK(lines(o) == 1);
        CHECK(o.find("holds no checkpoint") != std::string::npos);
    }
    MESSAGE("took " << std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count() << " s");
    fs::remove_all(d);
}

TEST_CASE("reliability: a damaged checkpoint or model file is refused naming the file, a bad manifest too") {
    const fs::path d = test::scratch_dir("rel-damage");
    const fs::path scene = make_small_scene(d), cfg = write_config(d);
    std::string out;
    REQUIRE(run_vgr(fit_args(scene, d / "fit", cfg, 20), d / "fit.txt", &out) == 0);
    const fs::path ck = d / "fit" / "checkpoint";
    const std::string resume = "fit " + scene.string() + " -o " + (d / "fit").string() + " --resume -q";
    const std::string log_before = bytes_of(d / "fit" / "log.jsonl");
    auto refused = [&](const std::vector<std::string>& needles) {
        int code = 0;
        const std::string o = test::run_cli(resume, &code);
        INFO("output: " << o);
        CHECK(code == 1);
        CHECK(lines(o) == 1);
        for (const auto& n : needles) CHECK(o.find(n) != std::string::npos);
        CHECK(bytes_of(d / "fit" / "log.jsonl") == log_before);  // refused before anything is written
    };
    auto with_copy = [&](const std::function<void()>& damage, const std::vector<std::string>& needles) {
        fs::remove_all(d / "saved");
        fs::copy(ck, d / "saved", fs::copy_options::recursive);
        damage();
        refused(needles);
        fs::remove_all(ck);
        fs::rename(d / "saved", ck);
    };
    auto edit_state = [&](const std::function<void(nlohmann::json&)>& f) {
        auto s = read_json(ck / "state.json");
        f(s);
        std::ofstream(ck / "state.json", std::ios::trunc) << s.dump();
    };
    with_copy([&] { damage_npy(ck / "adam_m_means.npy"); }, {"adam_m_means.npy", "checksum mismatch"});
    with_copy([&] { damage_npy(ck / "densify_accum.npy"); }, {"densify_accum.npy", "checksum mismatch"});
    with_copy([&] { damage_npy(ck / "model" / "colors.npy"); }, {"colors.npy", "checksum mismatch"});
    with_copy([&] { std::ofstream(ck / "model" / "model.json", std::ios::app) << " "; }, {"model.json", "checksum mismatch"});
    with_copy([&] { edit_state([](nlohmann::json& s) { s["rng"] = "garbage"; }); }, {"state.json", "'rng'"});
    with_copy([&] { edit_state([](nlohmann::json& s) { s["rng"] = s["rng"].get<std::string>() + " 7"; }); },
              {"state.json", "'rng'"});
    with_copy([&] { edit_state([](nlohmann::json& s) { s["order"] = {0, 1, 2, 3, 4, 5, 6, 6}; }); }, {"state.json", "'order'"});
    with_copy([&] { edit_state([](nlohmann::json& s) { s["files"].erase("adam_v_quats.npy"); }); }, {"adam_v_quats.npy"});
    with_copy([&] { edit_state([](nlohmann::json& s) { s.erase("format"); }); }, {"state.json", "older vgr"});
    with_copy([&] { edit_state([](nlohmann::json& s) { s["version"] = 3; }); }, {"state.json", "version 3"});
    with_copy([&] { fs::remove(ck / "state.json"); }, {"incomplete"});
    // The checkpoint is whole again: the resume goes through.
    CHECK(run_vgr({"fit", scene.string(), "-o", (d / "fit").string(), "--resume", "-q"}, d / "ok.txt", &out) == 0);

    // A model folder: a damaged array is refused by every reader, naming the file.
    const fs::path model = d / "fit" / "model";
    damage_npy(model / "pos_coefs.npy");
    try {
        load_model(model.string());
        FAIL("a damaged model array was read");
    } catch (const InputError& e) {
        INFO(e.what());
        CHECK(std::string(e.what()).find("pos_coefs.npy: checksum mismatch") != std::string::npos);
    }
    test::check_refused("export " + (d / "fit").string() + " --ply " + (d / "x.ply").string(), "pos_coefs.npy", d / "x.ply");
    // A version 1 model folder (no checksums) is still read; a newer version is not.
    auto mj = read_json(model / "model.json");
    CHECK(mj.at("version") == 2);
    CHECK(mj.at("arrays").at("means").at("crc32").get<std::string>().size() == 8);
    mj["version"] = 1;
    for (auto& [k, v] : mj["arrays"].items()) v.erase("crc32");
    std::ofstream(model / "model.json", std::ios::trunc) << mj.dump();
    CHECK(load_model(model.string()).count > 0);
    mj["version"] = 3;
    std::ofstream(model / "model.json", std::ios::trunc) << mj.dump();
    CHECK_THROWS_AS(load_model(model.string()), InputError);
    fs::remove_all(d);
}

TEST_CASE("reliability: --resume refuses another configuration or another scene, naming the first difference") {
    const fs::path d = test::scratch_dir("rel-config");
    const fs::path scene = make_small_scene(d), cfg = write_config(d);
    std::string out;
    REQUIRE(run_vgr(fit_args(scene, d / "fit", cfg, 20), d / "fit.txt", &out) == 0);
    const std::string base = "fit " + scene.string() + " -o " + (d / "fit").string() + " --resume -q";
    const std::string log_before = bytes_of(d / "fit" / "log.jsonl");
    auto refused = [&](const std::string& args, const std::string& needle) {
        int code = 0;
        const std::string o = test::run_cli(args, &code);
        INFO(args << " -> " << o);
        CHECK(code == 1);
        CHECK(lines(o) == 1);
        CHECK(o.find(needle) != std::string::npos);
        CHECK(bytes_of(d / "fit" / "log.jsonl") == log_before);
    };
    refused(base + " --iters 500", "--resume: the checkpoint was made with iters=20, this command asks for iters=500");
    refused(base + " --w-depth 0.5", "made with w_depth=1, this command asks for w_depth=0.5");
    refused(base + " --no-arap", "use_arap=true, this command asks for use_arap=false");
    refused(base + " --config " + write_config(d, {{"lr_color", 0.01}}).string(), "lr_color=0.0025");
    refused(base + " --config " + write_config(d, {{"seed", 7}}).string(), "seed=1, this command asks for seed=7");
    {  // the scene: another size, or the same size prepared again (another scene.json)
        eval::SynthOptions so;
        so.width = 80, so.height = 60, so.frames = 8, so.seed = 2;
        eval::write_synth(so, (d / "syn80").string());
        prep::PrepOptions po;
        po.input = (d / "syn80").string();
        po.output = (d / "scene80").string();
        po.quiet = true;
        prep::run_prep(po);
        refused("fit " + (d / "scene80").string() + " -o " + (d / "fit").string() + " --resume -q",
                "the checkpoint was made on a scene with width=64");
        fs::copy(scene, d / "scene2", fs::copy_options::recursive);
        std::ofstream(d / "scene2" / "scene.json", std::ios::app) << "\n";
        refused("fit " + (d / "scene2").string() + " -o " + (d / "fit").string() + " --resume -q", "another scene");
    }
    // The library refuses the same way (every option compared, not only those the command line has).
    {
        FitOptions o;
        o.scene_dir = scene.string();
        o.output_dir = (d / "fit").string();
        o.resume = true;
        o.quiet = true;
        o.config.apply_json(read_json(d / "fit" / "checkpoint" / "state.json").at("config"), "state.json");
        o.config.gflow_margin = 0.1f;
        try {
            fit(o);
            FAIL("resumed with another gflow_margin");
        } catch (const InputError& e) {
            CHECK(std::string(e.what()) == "--resume: the checkpoint was made with gflow_margin=0.05, this command asks for "
                                           "gflow_margin=0.1");
        }
    }
    // The output cadence may change.
    CHECK(run_vgr({"fit", scene.string(), "-o", (d / "fit").string(), "--resume", "-q", "--checkpoint-every", "7",
                   "--checkpoint-minutes", "1"},
                  d / "ok.txt", &out) == 0);
    fs::remove_all(d);
}

TEST_CASE("reliability: a checkpoint from before L_rot (none in its options or its model) resumes with the rotation it had") {
    // Fits before L_rot gave the rotation L Fourier terms; today's default is 0. Their checkpoints must
    // resume as they were, not be refused for a rotation they never had.
    const fs::path d = test::scratch_dir("rel-old-lrot");
    const fs::path scene = make_small_scene(d), cfg = write_config(d, {{"L_rot", -1}});
    std::string out;
    REQUIRE(run_vgr(fit_args(scene, d / "fit", cfg, 20), d / "fit.txt", &out) == 0);
    const fs::path ck = d / "fit" / "checkpoint";
    nlohmann::json st = read_json(ck / "state.json"), mj = read_json(ck / "model" / "model.json");
    REQUIRE(st.at("config").at("L_rot") == -1);
    REQUIRE(mj.at("L_rot") == 2);
    REQUIRE(mj.at("arrays").at("rot_coefs").at("shape")[1] == 4 * (2 + 2 * 2));
    // As an older vgr wrote them (the manifest holds model.json's checksum).
    st["config"].erase("L_rot");
    mj.erase("L_rot");
    const std::string mbytes = mj.dump(2) + "\n";
    std::ofstream(ck / "model" / "model.json", std::ios::trunc) << mbytes;
    st["files"]["model/model.json"] = io::crc32_hex(io::crc32_of(mbytes));
    std::ofstream(ck / "state.json", std::ios::trunc) << st.dump(2) << "\n";
    INFO(out);
    CHECK(run_vgr({"fit", scene.string(), "-o", (d / "fit").string(), "--resume", "-q"}, d / "resume.txt", &out) == 0);
    CHECK(read_json(d / "fit" / "model" / "model.json").at("L_rot") == 2);
    fs::remove_all(d);
}

TEST_CASE("reliability: --checkpoint-minutes is checked and writes checkpoints by wall time that resume exactly") {
    const fs::path d = test::scratch_dir("rel-minutes");
    const fs::path scene = make_small_scene(d);
    for (const char* bad : {"-1", "nan", "inf", "abc"})
        test::check_refused("fit " + scene.string() + " -o " + (d / "o").string() + " --checkpoint-minutes " + bad,
                            "--checkpoint-minutes", d / "o");
    test::check_refused("fit " + scene.string() + " -o " + (d / "o").string() + " --config " +
                            write_config(d, {{"checkpoint_minutes", -2}}).string(),
                        "--checkpoint-minutes", d / "o");
    CHECK(TrainConfig{}.checkpoint_minutes == 5.f);

    const int N = 50;
    std::string out;
    const fs::path ref_cfg = write_config(d, {{"checkpoint_every", 100000}});
    REQUIRE(run_vgr(fit_args(scene, d / "ref", ref_cfg, N), d / "ref.txt", &out) == 0);
    // No checkpoint by steps: with checkpoint_minutes 0 the only one is the final one; with 0.0005 (30 ms)
    // one appears while the fit runs.
    {
        Child c(fit_args(scene, d / "none", ref_cfg, N), d / "none.txt");
        CHECK_FALSE(c.wait_for([&] {
            const int s = std::max(step_now(d / "none" / "checkpoint"), step_now(d / "none" / "checkpoint.old"));
            return s >= 0 && s < N;
        }));
        CHECK(exit_code(c.wait()) == 0);
    }
    const fs::path timed_cfg = write_config(d, {{"checkpoint_every", 100000}, {"checkpoint_minutes", 0.0005}});
    Child c(fit_args(scene, d / "timed", timed_cfg, N), d / "timed.txt");
    int seen = -1;  // a checkpoint before the end: by wall time (checkpoint_every is out of reach)
    REQUIRE(c.wait_for([&] {
        seen = step_now(d / "timed" / "checkpoint");
        return seen > 0 && seen < N;
    }));
    c.signal(SIGKILL);
    CHECK(term_signal(c.wait()) == SIGKILL);
    MESSAGE("killed after the checkpoint of step " << seen);
    REQUIRE(run_vgr({"fit", scene.string(), "-o", (d / "timed").string(), "--resume"}, d / "resume.txt", &out) == 0);
    INFO("resume output: " << out);
    CHECK(out.find("resuming at step ") != std::string::npos);
    same_fit(d / "ref", d / "timed", false);
    fs::remove_all(d);
}

TEST_CASE("reliability: vgr fit checks every option, the device and the output before writing or computing") {
    const fs::path d = test::scratch_dir("rel-checks");
    eval::SynthOptions so;
    so.width = 64, so.height = 48, so.frames = 8;
    eval::write_synth(so, (d / "syn").string());
    const std::string frames = (d / "syn" / "images").string(), o = (d / "o").string();
    // A frame folder would be prepared first (the motion prior): refused before that, in one line, and -o
    // not created.
    test::check_refused("fit " + frames + " -o " + o + " --iters -5", "--iters must be >= 0", d / "o");
    test::check_refused("fit " + frames + " -o " + o + " --device nosuch", "nosuch", d / "o");
    test::check_refused("fit " + frames + " -o " + o + " --init-gaussians 0", "init_gaussians", d / "o");
    test::check_refused("fit " + frames + " -o " + o + " --size 64by48", "--size", d / "o");
    test::check_refused("fit " + frames + " -o " + o + " --resume", "holds no checkpoint", d / "o");
    prep::PrepOptions po;
    po.input = (d / "syn").string();
    po.output = (d / "scene").string();
    po.quiet = true;
    prep::run_prep(po);
    test::check_refused("fit " + (d / "scene").string() + " -o " + o + " --device nosuch", "nosuch", d / "o");
    test::check_refused("fit " + (d / "syn" / "gt_tracks.npz").string() + " -o " + o, "gt_tracks.npz", d / "o");
    // An unknown subcommand is named as such.
    int code = 0;
    const std::string u = test::run_cli("trak " + o, &code);
    INFO(u);
    CHECK(code == 2);
    CHECK(lines(u) == 1);
    CHECK(u.find("unknown subcommand 'trak' (did you mean 'track'?)") != std::string::npos);
    fs::remove_all(d);
}

TEST_CASE("reliability: SIGINT during vgr prep, or the prep of vgr fit VIDEO, leaves nothing behind") {
    const fs::path d = test::scratch_dir("rel-prep");
    eval::SynthOptions so;
    so.width = 192, so.height = 144, so.frames = 12;
    eval::write_synth(so, (d / "syn").string());
    auto entries = [](const fs::path& dir) {
        std::vector<std::string> v;
        for (const auto& e : fs::directory_iterator(dir)) v.push_back(e.path().filename().string());
        std::sort(v.begin(), v.end());
        return v;
    };
    fs::create_directories(d / "work");
    const auto before = entries(d / "work");
    {  // vgr prep: the staging folder .scene.tmp-PID is removed, exit 130
        Child c({"prep", (d / "syn").string(), "-o", (d / "work" / "scene").string(), "-q"}, d / "prep.txt");
        const fs::path staging = d / "work" / (".scene.tmp-" + std::to_string(c.pid()));
        REQUIRE(c.wait_for([&] { return fs::exists(staging / "frames"); }));
        c.signal(SIGINT);
        const int st = c.wait();
        INFO("output: " << c.output());
        CHECK(exit_code(st) == 130);
        CHECK(lines(c.output()) == 1);
        CHECK(c.output().find("interrupted") != std::string::npos);
        CHECK(entries(d / "work") == before);
    }
    {  // vgr fit FRAMES: its scene is prepared in $TMPDIR first; nothing stays there or in -o
        fs::create_directories(d / "tmp");
        Child c({"fit", (d / "syn").string(), "-o", (d / "work" / "fit").string(), "-q"}, d / "fit.txt",
                {"TMPDIR=" + (d / "tmp").string()});
        const std::string pid = std::to_string(c.pid());
        const fs::path staging = d / "tmp" / (".vgr-scene-" + pid + ".tmp-" + pid);
        REQUIRE(c.wait_for([&] { return fs::exists(staging / "frames"); }));
        c.signal(SIGINT);
        const int st = c.wait();
        INFO("output: " << c.output());
        CHECK(exit_code(st) == 130);
        CHECK(lines(c.output()) == 1);
        CHECK(fs::is_empty(d / "tmp"));
        CHECK(entries(d / "work") == before);
    }
    fs::remove_all(d);
}

TEST_CASE("reliability: NaN in a fit stops it naming the parameter group, with the last checkpoint intact") {
    const fs::path d = test::scratch_dir("rel-nan");
    const fs::path scene = make_small_scene(d), out = d / "fit";
    std::string o;
    // A colour becomes NaN after step 13 (test hook): the guard sees it at the next read (step 15), the
    // checkpoint of step 10 is kept, nothing after it is written.
    const int code = run_vgr(fit_args(scene, out, write_config(d), 40), d / "nan.log", &o, {"VGR_TEST_NAN_AT_STEP=13"});
    INFO(o);
    CHECK(code == 1);
    CHECK(lines(o) == 1);
    CHECK(o.find("non-finite values in 'colors' first at step 14") != std::string::npos);
    CHECK(o.find("fit stopped at step 15") != std::string::npos);
    CHECK(o.find("checkpoint of step 10 is intact") != std::string::npos);
    CHECK(checkpoint_step(out / "checkpoint") == 10);
    CHECK_FALSE(fs::exists(out / "model"));
    CHECK_FALSE(fs::exists(out / "summary.json"));
    // It resumes from there (and without the hook finishes).
    CHECK(run_vgr({"fit", scene.string(), "-o", out.string(), "--resume", "-q"}, d / "resume.log", &o) == 0);
    CHECK(fs::is_regular_file(out / "model" / "model.json"));
    fs::remove_all(d);
}

TEST_CASE("reliability: --deterministic pins the gradient reduction, and two fits are bit-identical") {
    const fs::path d = test::scratch_dir("rel-det");
    const fs::path scene = make_small_scene(d);
    // In the library: float atomics asked for through the environment, overridden by the option.
    ::setenv("VGR_GRAD_REDUCE", "atomic", 1);
    {
        Runtime rt("");
        const Scene s = load_scene(scene.string());
        TrainConfig cfg;
        cfg.P = 2, cfg.L = 2, cfg.init_gaussians = 200;
        const HostModel m = initialise_model(rt, s, cfg);
        CHECK(FitState(rt, s, cfg, m).engine().grad_reduce() == GradReduce::Atomic);
        cfg.deterministic = true;
        CHECK(FitState(rt, s, cfg, m).engine().grad_reduce() == GradReduce::Records);
    }
    ::unsetenv("VGR_GRAD_REDUCE");
    // End to end, with the atomic path asked for: the two fits agree byte for byte.
    const fs::path cfg = write_config(d);
    std::vector<std::string> a = fit_args(scene, d / "a", cfg, 30), b = fit_args(scene, d / "b", cfg, 30);
    a.push_back("--deterministic");
    b.push_back("--deterministic");
    std::string o;
    REQUIRE(run_vgr(a, d / "a.log", &o, {"VGR_GRAD_REDUCE=atomic"}) == 0);
    REQUIRE(run_vgr(b, d / "b.log", &o, {"VGR_GRAD_REDUCE=atomic"}) == 0);
    CHECK(read_json(d / "a" / "model" / "model.json")["fit"]["config"]["deterministic"] == true);
    for (const auto& g : param_groups(load_model((d / "a" / "model").string()).config)) {
        const std::string f = std::string(g.name) + ".npy";
        INFO(f);
        CHECK(bytes_of(d / "a" / "model" / f) == bytes_of(d / "b" / "model" / f));
    }
    fs::remove_all(d);
}

// --- --force --------------------------------------------------------------------------------------------

namespace {

std::string file_bytes(const fs::path& p) {
    std::ifstream in(p, std::ios::binary);
    return std::string((std::istreambuf_iterator<char>(in)), std::istreambuf_iterator<char>());
}

// Nothing but `names` in `d`: no staged (.NAME.tmp-PID) or set-aside (.NAME.old-PID) folder left behind.
void check_only(const fs::path& d, std::vector<std::string> names) {
    std::vector<std::string> got;
    for (const auto& e : fs::directory_iterator(d)) got.push_back(e.path().filename().string());
    std::sort(got.begin(), got.end());
    std::sort(names.begin(), names.end());
    CHECK(got == names);
}

}  // namespace

TEST_CASE("reliability: --force replaces what synth, prep, fit, render, edit and export wrote before, and nothing else") {
    const fs::path d = test::scratch_dir("rel-force");
    const std::string D = d.string();
    int code = 0;
    auto ok = [&](const std::string& args) {
        const std::string out = test::run_cli(args, &code);
        INFO(args << " -> " << out);
        REQUIRE(code == 0);
    };
    // A folder of the user's own: --force never replaces it, whichever command is pointed at it.
    const fs::path user = d / "user";
    fs::create_directories(user);
    std::ofstream(user / "keep.txt") << "mine";

    // synth: refused without --force, replaced with it (another seed: other frames).
    const std::string syn = D + "/syn";
    ok("synth layers -o " + syn + " --size 32x24 --frames 4 --seed 1 -q");
    const std::string first = file_bytes(d / "syn" / "images" / "00000.png");
    test::check_refused("synth layers -o " + syn + " --size 32x24 --frames 4 -q", "exists and is not empty", d / "nothing");
    ok("synth layers -o " + syn + " --size 32x24 --frames 4 --seed 7 -q --force");
    CHECK(file_bytes(d / "syn" / "images" / "00000.png") != first);
    test::check_refused("synth layers -o " + user.string() + " --size 32x24 --frames 4 -q --force",
                        "--force replaces only a synth folder", d / "nothing");

    // prep.
    const std::string scene = D + "/scene";
    ok("prep " + syn + " -o " + scene + " -q");
    std::ofstream(d / "scene" / "stale.txt") << "x";
    test::check_refused("prep " + syn + " -o " + scene + " -q", "exists and is not empty", d / "nothing");
    CHECK(fs::exists(d / "scene" / "stale.txt"));
    ok("prep " + syn + " -o " + scene + " -q --force");
    CHECK(fs::exists(d / "scene" / "scene.json"));
    CHECK(!fs::exists(d / "scene" / "stale.txt"));
    test::check_refused("prep " + syn + " -o " + user.string() + " -q --force", "--force replaces only a scene folder", d / "nothing");

    // fit: the old folder is emptied, not merged into; --force with --resume is a contradiction.
    const std::string fit = D + "/fit";
    const std::string small = " --iters 2 --init-gaussians 200 --max-gaussians 400 --P 1 --L 1 -q";
    ok("fit " + scene + " -o " + fit + small);
    std::ofstream(d / "fit" / "stale.txt") << "x";
    test::check_refused("fit " + scene + " -o " + fit + small, "--force to replace it", d / "nothing");
    test::check_refused("fit " + scene + " -o " + fit + small + " --resume --force", "do not go together", d / "nothing");
    ok("fit " + scene + " -o " + fit + small + " --force");
    CHECK(fs::exists(d / "fit" / "model" / "model.json"));
    CHECK(!fs::exists(d / "fit" / "stale.txt"));
    test::check_refused("fit " + scene + " -o " + user.string() + small + " --force", "--force replaces only a fit's folder",
                        d / "nothing");
    // A refused --force leaves the old fit as it was (the scene is checked before anything is removed).
    test::check_refused("fit " + D + "/nosuch -o " + fit + small + " --force", "does not exist", d / "nothing");
    CHECK(fs::exists(d / "fit" / "model" / "model.json"));

    // render (a folder of frames), edit, export (a PLY sequence).
    const std::string depth = D + "/depth";
    ok("render " + fit + " -o " + depth + " --what depth -q");
    test::check_refused("render " + fit + " -o " + depth + " --what depth -q", "--force", d / "nothing");
    ok("render " + fit + " -o " + depth + " --what depth -q --force");
    CHECK(fs::exists(d / "depth" / "times.json"));
    test::check_refused("render " + fit + " -o " + user.string() + " --what depth -q --force",
                        "--force replaces only a folder of rendered frames", d / "nothing");
    // (edit's replacement of a model folder: tests/test_edit.cpp; two steps teach no label to edit here)
    test::check_refused("edit " + fit + " -o " + user.string() + " --scale 1 2 -q --force", "--force replaces only a model folder",
                        d / "nothing");
    ok("export " + fit + " --ply-sequence " + D + "/seq --times 0:1 -q");
    ok("export " + fit + " --ply-sequence " + D + "/seq --times 0:3 -q --force");
    CHECK(fs::exists(d / "seq" / "times.json"));
    test::check_refused("export " + fit + " --ply-sequence " + user.string() + " --times 0 -q --force",
                        "--force replaces only a PLY sequence", d / "nothing");

    CHECK(file_bytes(user / "keep.txt") == "mine");
    check_only(user, {"keep.txt"});
    check_only(d, {"user", "syn", "scene", "fit", "depth", "seq"});
    fs::remove_all(d);
}
