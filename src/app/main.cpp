// Owns: the `vgr` entry point — subcommand dispatch (an unknown subcommand named as such), and turning every
// error into one clear line on stderr with a non-zero exit code (1: runtime/input error, 2: bad command line,
// 128 + N: stopped by signal N, e.g. 130 for SIGINT, 143 for SIGTERM).
#include <algorithm>
#include <csignal>
#include <cstdlib>
#include <iostream>
#include <sstream>
#include <string>
#include <vector>

#include "app/commands.hpp"
#include "host/device.hpp"
#include "host/errors.hpp"

namespace vgr::app {
void add_device_option(CLI::App* cmd, std::string& device) {
    device = default_device_selector();
    cmd->add_option("--device", device,
                    "OpenCL device: auto, cpu, gpu, nvidia, amd, intel, pocl, rusticl or P:D (default: $VGR_DEVICE or auto)");
}
const CLI::Validator& non_negative() {
    static const CLI::Validator v(
        [](std::string& text) { return !text.empty() && text[0] == '-' ? "must be >= 0, not " + text : std::string(); }, ">= 0");
    return v;
}
}  // namespace vgr::app

namespace {

// Levenshtein distance, for the suggestion after an unknown subcommand.
size_t edit_distance(const std::string& a, const std::string& b) {
    std::vector<size_t> row(b.size() + 1);
    for (size_t j = 0; j <= b.size(); ++j) row[j] = j;
    for (size_t i = 1; i <= a.size(); ++i) {
        size_t diag = row[0];
        row[0] = i;
        for (size_t j = 1; j <= b.size(); ++j) {
            const size_t up = row[j];
            row[j] = std::min({row[j] + 1, row[j - 1] + 1, diag + (a[i - 1] == b[j - 1] ? 0 : 1)});
            diag = up;
        }
    }
    return row[b.size()];
}

// The one line for `vgr WORD` where WORD names no subcommand, or "" when it names one.
std::string unknown_subcommand(CLI::App& app, const std::string& word) {
    std::vector<std::string> names;
    for (const CLI::App* sub : app.get_subcommands([](const CLI::App*) { return true; })) {
        if (sub->check_name(word)) return {};
        names.push_back(sub->get_name());
    }
    std::string best;
    size_t best_d = 3;  // suggest only within two edits
    for (const auto& n : names)
        if (const size_t d = edit_distance(word, n); d < best_d) best_d = d, best = n;
    std::string list;
    for (const auto& n : names) list += (list.empty() ? "" : ", ") + n;
    return "unknown subcommand '" + word + "'" + (best.empty() ? "" : " (did you mean '" + best + "'?)") +
           "; the subcommands are " + list;
}

// A kernel that does not build, in one line: the program, the device and the build log's first error (the
// whole log with VGR_VERBOSE=1).
std::string build_error_line(const vgr::BuildError& e) {
    std::string head = e.what();
    head = head.substr(0, head.find(" with options ["));
    std::string first;
    std::istringstream log(e.log());
    for (std::string line; std::getline(log, line);) {
        while (!line.empty() && (line.back() == '\r' || line.back() == ' ')) line.pop_back();
        if (first.empty() && !line.empty()) first = line;
        if (line.find("error") != std::string::npos) {
            first = line;
            break;
        }
    }
    const size_t a = first.find_first_not_of(" \t");
    first = a == std::string::npos ? "" : first.substr(a);
    if (first.size() > 300) first = first.substr(0, 297) + "...";
    return head + (first.empty() ? "" : ": " + first) + " (VGR_VERBOSE=1 prints the whole build log)";
}

// `vgr -x ...` where -x is no option of vgr itself (its options are --help, --help-all and --version).
bool unknown_top_option(const std::string& a) {
    return a.size() > 1 && a[0] == '-' && a != "-h" && a != "--help" && a != "--help-all" && a != "--version";
}

}  // namespace

int main(int argc, char** argv) {
    CLI::App app{"vgr: fit a Video Gaussian Representation to a video on any OpenCL device"};
    app.require_subcommand(1);
    app.set_version_flag("--version", "vgr 0.1.0");
    vgr::app::Action action;
    vgr::app::add_devices_command(app, action);
    vgr::app::add_prep_command(app, action);
    vgr::app::add_fit_command(app, action);
    vgr::app::add_track_command(app, action);
    vgr::app::add_eval_command(app, action);
    vgr::app::add_bench_command(app, action);
    vgr::app::add_synth_command(app, action);
    vgr::app::add_render_command(app, action);
    vgr::app::add_export_command(app, action);
    vgr::app::add_edit_command(app, action);
    if (argc > 1 && unknown_top_option(argv[1])) {
        std::cerr << "vgr: error: unknown option '" << argv[1] << "': vgr takes a subcommand first (see vgr --help)\n";
        return 2;
    }
    if (argc > 1 && argv[1][0] != '-') {
        if (const std::string e = unknown_subcommand(app, argv[1]); !e.empty()) {
            std::cerr << "vgr: error: " << e << " (see vgr --help)\n";
            return 2;
        }
    }
    try {
        app.parse(argc, argv);
    } catch (const CLI::CallForHelp& e) {
        return app.exit(e);
    } catch (const CLI::CallForAllHelp& e) {
        return app.exit(e);
    } catch (const CLI::CallForVersion& e) {
        return app.exit(e);
    } catch (const CLI::ParseError& e) {
        std::cerr << "vgr: error: " << e.what() << " (see vgr --help)\n";
        return 2;
    }
    try {
        return action ? action() : 0;
    } catch (const vgr::Interrupted& e) {
        std::cerr << e.what() << "\n";
        return 128 + (e.signal() > 0 ? e.signal() : SIGINT);
    } catch (const vgr::BuildError& e) {
        std::cerr << "vgr: error: " << build_error_line(e) << "\n";
        if (const char* v = std::getenv("VGR_VERBOSE"); v && *v && *v != '0') std::cerr << e.log() << "\n";
        return 1;
    } catch (const vgr::Error& e) {
        std::string msg = e.what();
        std::cerr << "vgr: error: " << msg << "\n";
        return 1;
    } catch (const std::bad_alloc&) {
        std::cerr << "vgr: error: out of host memory\n";
        return 1;
    } catch (const std::exception& e) {
        // A library's message (OpenCV's end in a newline and may hold several lines) on one line.
        std::string msg = e.what();
        for (char& c : msg)
            if (c == '\n' || c == '\r') c = ' ';
        while (!msg.empty() && msg.back() == ' ') msg.pop_back();
        std::cerr << "vgr: error: " << msg << "\n";
        return 1;
    }
}
