// Owns: `vgr bench` — benchmarks whose numbers go to docs/RESULTS.md (splatting engine: `vgr bench splat`).
#include "app/commands.hpp"

namespace vgr::app {
void add_bench_command(CLI::App& app, Action& action) {
    auto* cmd = app.add_subcommand("bench", "Benchmarks (JSON output for comparing devices)");
    cmd->require_subcommand(1);
    (void)action;
}
}  // namespace vgr::app
