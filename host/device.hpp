// Owns: discovery of every OpenCL platform and device, their capabilities, and device selection
// (`--device` / VGR_DEVICE). Knows nothing about splatting.
#pragma once

#include <string>
#include <vector>

#include "host/cl_handle.hpp"

namespace vgr {

struct DeviceInfo {
    cl_platform_id platform = nullptr;
    cl_device_id device = nullptr;
    int platform_index = 0;
    int device_index = 0;
    std::string platform_name;
    std::string platform_vendor;
    std::string name;
    std::string vendor;
    std::string type;  // "gpu", "cpu", "accelerator", "other"
    std::string driver_version;
    std::string device_version;
    std::string opencl_c_version;
    std::string extensions;
    unsigned compute_units = 0;
    unsigned long long global_mem_bytes = 0;
    unsigned long long max_alloc_bytes = 0;
    unsigned long long local_mem_bytes = 0;
    bool local_mem_is_dedicated = false;
    size_t max_work_group_size = 0;
    size_t max_work_item_sizes[3] = {0, 0, 0};
    bool subgroups = false;            // cl_khr_subgroups / cl_intel_subgroups / OpenCL 3.0 feature
    bool float_atomic_add = false;     // native global float atomic add (cl_ext_float_atomics)
    bool int64_atomics = false;        // cl_khr_int64_base_atomics
    bool fp64 = false;                 // cl_khr_fp64
    unsigned preferred_float_width = 1; // CL_DEVICE_PREFERRED_VECTOR_WIDTH_FLOAT (SIMD lanes on CPU devices)
    int opencl_c_major = 1, opencl_c_minor = 2;

    bool has_extension(const std::string& ext) const;
    // "P:D name (platform)" for messages.
    std::string label() const;
    // "pocl", "rusticl", "nvidia", "amd", "intel", "apple", "clover" or the platform name in lower case.
    std::string implementation() const;
};

// Every device of every platform, in platform then device order. Platforms without devices are skipped.
std::vector<DeviceInfo> enumerate_devices();

// Picks one device. Selector: "auto" (first GPU, else the PoCL CPU device, else the first device),
// "cpu", "gpu", an implementation or vendor ("pocl", "rusticl", "nvidia", "amd", "intel", ...) or
// "P:D" indices. Throws DeviceSelectionError listing what exists.
DeviceInfo select_device(const std::string& selector);
DeviceInfo select_device(const std::string& selector, const std::vector<DeviceInfo>& devices);

// The selector to use when none is given: $VGR_DEVICE, else "auto".
std::string default_device_selector();

// An environment override of a device-dependent choice between two kernel variants: -1 when $var is unset
// or empty, 0 for value a, 1 for value b; InputError naming both values otherwise.
int env_choice(const char* var, const char* a, const char* b);

// Makes Mesa's rusticl expose its llvmpipe CPU device (RUSTICL_ENABLE=llvmpipe) unless the user already
// chose what rusticl enables. Must run before the first OpenCL call of the process to have an effect.
void enable_rusticl_llvmpipe();

}  // namespace vgr
