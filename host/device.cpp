// Owns: OpenCL platform/device enumeration, capability queries and the device selector grammar.
#include "host/device.hpp"
#include "host/errors.hpp"

#include <algorithm>
#include <cctype>
#include <cstdlib>
#include <sstream>

// cl_ext_float_atomics (not in Debian 12's headers yet).
#ifndef CL_DEVICE_SINGLE_FP_ATOMIC_CAPABILITIES_EXT
#define CL_DEVICE_SINGLE_FP_ATOMIC_CAPABILITIES_EXT 0x4231
#define CL_DEVICE_GLOBAL_FP_ATOMIC_ADD_EXT (1 << 1)
#endif

namespace vgr {
namespace {

std::string lower(std::string s) {
    for (auto& c : s) c = static_cast<char>(std::tolower(static_cast<unsigned char>(c)));
    return s;
}

std::string trim(std::string s) {
    while (!s.empty() && (s.back() == '\0' || std::isspace(static_cast<unsigned char>(s.back())))) s.pop_back();
    size_t i = 0;
    while (i < s.size() && std::isspace(static_cast<unsigned char>(s[i]))) ++i;
    return s.substr(i);
}

std::string platform_string(cl_platform_id p, cl_platform_info what) {
    size_t n = 0;
    if (clGetPlatformInfo(p, what, 0, nullptr, &n) != CL_SUCCESS || n == 0) return {};
    std::string s(n, '\0');
    clGetPlatformInfo(p, what, n, s.data(), nullptr);
    return trim(s);
}

std::string device_string(cl_device_id d, cl_device_info what) {
    size_t n = 0;
    if (clGetDeviceInfo(d, what, 0, nullptr, &n) != CL_SUCCESS || n == 0) return {};
    std::string s(n, '\0');
    clGetDeviceInfo(d, what, n, s.data(), nullptr);
    return trim(s);
}

template <typename T> T device_value(cl_device_id d, cl_device_info what, T fallback = T{}) {
    T v{};
    if (clGetDeviceInfo(d, what, sizeof(T), &v, nullptr) != CL_SUCCESS) return fallback;
    return v;
}

DeviceInfo describe(cl_platform_id p, cl_device_id d, int pi, int di) {
    DeviceInfo info;
    info.platform = p;
    info.device = d;
    info.platform_index = pi;
    info.device_index = di;
    info.platform_name = platform_string(p, CL_PLATFORM_NAME);
    info.platform_vendor = platform_string(p, CL_PLATFORM_VENDOR);
    info.name = device_string(d, CL_DEVICE_NAME);
    info.vendor = device_string(d, CL_DEVICE_VENDOR);
    info.driver_version = device_string(d, CL_DRIVER_VERSION);
    info.device_version = device_string(d, CL_DEVICE_VERSION);
    info.opencl_c_version = device_string(d, CL_DEVICE_OPENCL_C_VERSION);
    info.extensions = device_string(d, CL_DEVICE_EXTENSIONS);
    auto type = device_value<cl_device_type>(d, CL_DEVICE_TYPE);
    info.type = (type & CL_DEVICE_TYPE_GPU)           ? "gpu"
                : (type & CL_DEVICE_TYPE_CPU)         ? "cpu"
                : (type & CL_DEVICE_TYPE_ACCELERATOR) ? "accelerator"
                                                      : "other";
    info.compute_units = device_value<cl_uint>(d, CL_DEVICE_MAX_COMPUTE_UNITS);
    info.global_mem_bytes = device_value<cl_ulong>(d, CL_DEVICE_GLOBAL_MEM_SIZE);
    info.max_alloc_bytes = device_value<cl_ulong>(d, CL_DEVICE_MAX_MEM_ALLOC_SIZE);
    info.local_mem_bytes = device_value<cl_ulong>(d, CL_DEVICE_LOCAL_MEM_SIZE);
    info.local_mem_is_dedicated =
        device_value<cl_device_local_mem_type>(d, CL_DEVICE_LOCAL_MEM_TYPE) == CL_LOCAL;
    info.max_work_group_size = device_value<size_t>(d, CL_DEVICE_MAX_WORK_GROUP_SIZE);
    info.preferred_float_width = device_value<cl_uint>(d, CL_DEVICE_PREFERRED_VECTOR_WIDTH_FLOAT);
    clGetDeviceInfo(d, CL_DEVICE_MAX_WORK_ITEM_SIZES, sizeof(info.max_work_item_sizes), info.max_work_item_sizes,
                    nullptr);
    // "OpenCL C 1.2 PoCL" -> 1, 2
    {
        int maj = 1, min = 2;
        if (std::sscanf(info.opencl_c_version.c_str(), "OpenCL C %d.%d", &maj, &min) == 2) {
            info.opencl_c_major = maj;
            info.opencl_c_minor = min;
        }
    }
    info.fp64 = info.has_extension("cl_khr_fp64");
    info.int64_atomics = info.has_extension("cl_khr_int64_base_atomics");
    info.subgroups = info.has_extension("cl_khr_subgroups") || info.has_extension("cl_intel_subgroups");
    if (!info.subgroups) {
        // OpenCL 3.0 devices may report subgroups as an optional feature only.
        cl_uint n = device_value<cl_uint>(d, CL_DEVICE_MAX_NUM_SUB_GROUPS, 0);
        info.subgroups = n > 0;
    }
    if (info.has_extension("cl_ext_float_atomics")) {
        cl_bitfield caps = device_value<cl_bitfield>(d, CL_DEVICE_SINGLE_FP_ATOMIC_CAPABILITIES_EXT, 0);
        info.float_atomic_add = (caps & CL_DEVICE_GLOBAL_FP_ATOMIC_ADD_EXT) != 0;
    }
    return info;
}

}  // namespace

bool DeviceInfo::has_extension(const std::string& ext) const {
    std::istringstream in(extensions);
    std::string e;
    while (in >> e)
        if (e == ext) return true;
    return false;
}

std::string DeviceInfo::label() const {
    return std::to_string(platform_index) + ":" + std::to_string(device_index) + " " + name + " (" +
           platform_name + ")";
}

std::string DeviceInfo::implementation() const {
    const std::string p = lower(platform_name + " " + platform_vendor);
    const std::string v = lower(vendor);
    if (p.find("portable computing language") != std::string::npos || p.find("pocl") != std::string::npos)
        return "pocl";
    if (p.find("rusticl") != std::string::npos) return "rusticl";
    if (p.find("clover") != std::string::npos) return "clover";
    if (p.find("nvidia") != std::string::npos || v.find("nvidia") != std::string::npos) return "nvidia";
    if (p.find("amd") != std::string::npos || v.find("advanced micro devices") != std::string::npos ||
        v.find("amd") != std::string::npos)
        return "amd";
    if (p.find("intel") != std::string::npos || v.find("intel") != std::string::npos) return "intel";
    if (p.find("apple") != std::string::npos) return "apple";
    return lower(platform_name);
}

std::vector<DeviceInfo> enumerate_devices() {
    cl_uint np = 0;
    cl_int err = clGetPlatformIDs(0, nullptr, &np);
    if (err == CL_PLATFORM_NOT_FOUND_KHR || np == 0) return {};
    check_cl(err, "clGetPlatformIDs");
    std::vector<cl_platform_id> platforms(np);
    check_cl(clGetPlatformIDs(np, platforms.data(), nullptr), "clGetPlatformIDs");
    std::vector<DeviceInfo> out;
    int pi = 0;
    for (auto p : platforms) {
        cl_uint nd = 0;
        err = clGetDeviceIDs(p, CL_DEVICE_TYPE_ALL, 0, nullptr, &nd);
        if (err == CL_DEVICE_NOT_FOUND || nd == 0) {
            ++pi;
            continue;
        }
        check_cl(err, "clGetDeviceIDs");
        std::vector<cl_device_id> devs(nd);
        check_cl(clGetDeviceIDs(p, CL_DEVICE_TYPE_ALL, nd, devs.data(), nullptr), "clGetDeviceIDs");
        for (cl_uint di = 0; di < nd; ++di) out.push_back(describe(p, devs[di], pi, static_cast<int>(di)));
        ++pi;
    }
    return out;
}

DeviceInfo select_device(const std::string& selector) {
    if (lower(selector) == "rusticl") enable_rusticl_llvmpipe();
    return select_device(selector, enumerate_devices());
}

DeviceInfo select_device(const std::string& selector_in, const std::vector<DeviceInfo>& devices) {
    const std::string sel = lower(trim(selector_in.empty() ? std::string("auto") : selector_in));
    auto fail = [&](const std::string& why) -> DeviceSelectionError {
        std::string msg = why + "; devices:";
        if (devices.empty()) msg += " none (is an OpenCL ICD such as pocl-opencl-icd installed?)";
        for (const auto& d : devices) msg += " [" + d.label() + ", " + d.type + ", " + d.implementation() + "]";
        return DeviceSelectionError(msg);
    };
    if (devices.empty()) throw fail("no OpenCL device found for --device '" + selector_in + "'");

    // "P:D"
    int p = -1, d = -1;
    char tail = 0;
    if (std::sscanf(sel.c_str(), "%d:%d%c", &p, &d, &tail) == 2) {
        for (const auto& dev : devices)
            if (dev.platform_index == p && dev.device_index == d) return dev;
        throw fail("no device " + sel);
    }
    auto first = [&](auto pred) -> const DeviceInfo* {
        for (const auto& dev : devices)
            if (pred(dev)) return &dev;
        return nullptr;
    };
    if (sel == "auto") {
        if (auto* g = first([](const DeviceInfo& x) { return x.type == "gpu"; })) return *g;
        if (auto* c = first([](const DeviceInfo& x) { return x.implementation() == "pocl"; })) return *c;
        return devices.front();
    }
    if (sel == "cpu" || sel == "gpu" || sel == "accelerator") {
        if (auto* x = first([&](const DeviceInfo& dv) { return dv.type == sel; })) return *x;
        throw fail("no " + sel + " device");
    }
    if (auto* x = first([&](const DeviceInfo& dv) { return dv.implementation() == sel; })) return *x;
    // Free text: match a device or platform name.
    if (auto* x = first([&](const DeviceInfo& dv) {
            return lower(dv.name).find(sel) != std::string::npos || lower(dv.vendor).find(sel) != std::string::npos;
        }))
        return *x;
    throw fail("unknown device selector '" + selector_in +
               "' (use auto, cpu, gpu, nvidia, amd, intel, pocl, rusticl or P:D)");
}

std::string default_device_selector() {
    const char* env = std::getenv("VGR_DEVICE");
    return (env && *env) ? std::string(env) : std::string("auto");
}

void enable_rusticl_llvmpipe() { setenv("RUSTICL_ENABLE", "llvmpipe", 0); }

int env_choice(const char* var, const char* a, const char* b) {
    const char* env = std::getenv(var);
    if (!env || !*env) return -1;
    const std::string v = env;
    if (v == a) return 0;
    if (v == b) return 1;
    throw InputError(std::string(var) + "='" + v + "' is not '" + a + "' or '" + b + "'");
}

}  // namespace vgr
