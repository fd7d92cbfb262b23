// Owns: the test helper that runs a test body once on every OpenCL device present (or those named in
// $VGR_TEST_DEVICES, a comma-separated list of selectors) and says which device it ran on.
#pragma once

#include <functional>
#include <sstream>
#include <string>
#include <vector>

#include "doctest/doctest.h"
#include "host/runtime.hpp"

namespace vgr::test {

inline std::vector<DeviceInfo> test_devices() {
    auto all = enumerate_devices();
    const char* env = std::getenv("VGR_TEST_DEVICES");
    if (!env || !*env) return all;
    std::vector<DeviceInfo> out;
    std::stringstream ss(env);
    std::string sel;
    while (std::getline(ss, sel, ',')) out.push_back(select_device(sel, all));
    return out;
}

// Runs body(rt) on each device, in a doctest SUBCASE named after it.
inline void for_each_device(const std::function<void(Runtime&)>& body, RuntimeOptions opts = {}) {
    const auto devices = test_devices();
    REQUIRE_MESSAGE(!devices.empty(), "no OpenCL device found (install pocl-opencl-icd)");
    for (const auto& d : devices) {
        SUBCASE(d.label().c_str()) {
            MESSAGE("device: " << d.label());
            Runtime rt(d, opts);
            body(rt);
        }
    }
}

}  // namespace vgr::test
