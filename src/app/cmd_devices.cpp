// Owns: `vgr devices` — the table (or JSON) of every OpenCL platform and device, marking the selected one.
#include <cstdio>
#include <iostream>
#include <nlohmann/json.hpp>

#include "app/commands.hpp"
#include "host/device.hpp"

namespace vgr::app {
namespace {

std::string mib(unsigned long long b) { return std::to_string(b >> 20) + " MiB"; }
std::string kib(unsigned long long b) { return std::to_string(b >> 10) + " KiB"; }

nlohmann::json to_json(const DeviceInfo& d, bool selected) {
    return {{"index", std::to_string(d.platform_index) + ":" + std::to_string(d.device_index)},
            {"platform", d.platform_name},
            {"implementation", d.implementation()},
            {"device", d.name},
            {"vendor", d.vendor},
            {"type", d.type},
            {"driver_version", d.driver_version},
            {"device_version", d.device_version},
            {"opencl_c_version", d.opencl_c_version},
            {"compute_units", d.compute_units},
            {"global_mem_bytes", d.global_mem_bytes},
            {"max_alloc_bytes", d.max_alloc_bytes},
            {"local_mem_bytes", d.local_mem_bytes},
            {"local_mem_dedicated", d.local_mem_is_dedicated},
            {"max_work_group_size", d.max_work_group_size},
            {"subgroups", d.subgroups},
            {"float_atomic_add", d.float_atomic_add},
            {"int64_atomics", d.int64_atomics},
            {"fp64", d.fp64},
            {"selected", selected}};
}

int run_devices(const std::string& selector, bool json) {
    if (selector == "rusticl") enable_rusticl_llvmpipe();
    const auto devices = enumerate_devices();
    std::string selected_index;
    std::string select_error;
    try {
        auto s = select_device(selector, devices);
        selected_index = std::to_string(s.platform_index) + ":" + std::to_string(s.device_index);
    } catch (const Error& e) {
        select_error = e.what();
    }
    // A selector that matches nothing is bad input: one line (it lists the devices there are), no table.
    if (!select_error.empty() && !devices.empty()) throw DeviceSelectionError(select_error);
    if (json) {
        nlohmann::json arr = nlohmann::json::array();
        for (const auto& d : devices) {
            const std::string idx = std::to_string(d.platform_index) + ":" + std::to_string(d.device_index);
            arr.push_back(to_json(d, idx == selected_index));
        }
        std::cout << arr.dump(2) << "\n";
    } else {
        if (devices.empty()) {
            std::cout << "no OpenCL devices found (install pocl-opencl-icd for the CPU device; "
                         "RUSTICL_ENABLE=llvmpipe exposes Mesa's)\n";
        }
        std::printf("%-3s %-5s %-22s %-40s %-7s %-12s %-16s %4s %10s %9s %6s %4s %6s\n", "", "P:D", "platform",
                    "device", "type", "driver", "OpenCL C", "CUs", "global", "local", "maxWG", "sub",
                    "fatom");
        for (const auto& d : devices) {
            const std::string idx = std::to_string(d.platform_index) + ":" + std::to_string(d.device_index);
            std::printf("%-3s %-5s %-22.22s %-40.40s %-7s %-12.12s %-16.16s %4u %10s %9s %6zu %4s %6s\n",
                        idx == selected_index ? "*" : "", idx.c_str(), d.platform_name.c_str(), d.name.c_str(),
                        d.type.c_str(), d.driver_version.c_str(), d.opencl_c_version.c_str(), d.compute_units,
                        mib(d.global_mem_bytes).c_str(), kib(d.local_mem_bytes).c_str(), d.max_work_group_size,
                        d.subgroups ? "yes" : "no", d.float_atomic_add ? "yes" : "no");
        }
        if (!devices.empty())
            std::cout << (selected_index.empty() ? "no device matches --device '" + selector + "'"
                                                 : "* = selected by --device '" + selector + "'")
                      << "\n";
    }
    if (!select_error.empty()) throw DeviceSelectionError(select_error);
    return 0;
}

}  // namespace

void add_devices_command(CLI::App& app, Action& action) {
    auto* cmd = app.add_subcommand("devices", "List every OpenCL platform and device");
    static std::string device;
    static bool json = false;
    add_device_option(cmd, device);
    cmd->add_flag("--json", json, "Print JSON instead of a table");
    cmd->callback([&action] { action = [] { return run_devices(device, json); }; });
}

}  // namespace vgr::app
