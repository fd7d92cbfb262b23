// Owns: the list of `vgr` subcommands; each cmd_*.cpp registers one on the CLI11 app.
#pragma once

#include <CLI/CLI.hpp>
#include <functional>
#include <string>

namespace vgr::app {

// A subcommand's action, run after parsing; returns the exit code.
using Action = std::function<int()>;

// Adds `--device` (default $VGR_DEVICE or auto) to a subcommand.
void add_device_option(CLI::App* cmd, std::string& device);
// A check for options of unsigned types: CLI11 reads "-5" into them as 2^64 - 5.
const CLI::Validator& non_negative();

void add_devices_command(CLI::App& app, Action& action);
void add_bench_command(CLI::App& app, Action& action);
void add_prep_command(CLI::App& app, Action& action);
void add_fit_command(CLI::App& app, Action& action);
void add_track_command(CLI::App& app, Action& action);
void add_eval_command(CLI::App& app, Action& action);
void add_synth_command(CLI::App& app, Action& action);
void add_render_command(CLI::App& app, Action& action);
void add_export_command(CLI::App& app, Action& action);
void add_edit_command(CLI::App& app, Action& action);

}  // namespace vgr::app
