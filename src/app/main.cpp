// Owns: the `vgr` entry point — subcommand dispatch, and turning every error into one clear line on
// stderr with a non-zero exit code (1: runtime/input error, 2: bad command line).
#include <iostream>

#include "app/commands.hpp"
#include "host/device.hpp"
#include "host/errors.hpp"

namespace vgr::app {
void add_device_option(CLI::App* cmd, std::string& device) {
    device = default_device_selector();
    cmd->add_option("--device", device,
                    "OpenCL device: auto, cpu, gpu, nvidia, amd, intel, pocl, rusticl or P:D (default: $VGR_DEVICE or auto)");
}
}  // namespace vgr::app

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
    } catch (const vgr::Error& e) {
        std::string msg = e.what();
        std::cerr << "vgr: error: " << msg << "\n";
        return 1;
    } catch (const std::bad_alloc&) {
        std::cerr << "vgr: error: out of host memory\n";
        return 1;
    } catch (const std::exception& e) {
        std::cerr << "vgr: error: " << e.what() << "\n";
        return 1;
    }
}
