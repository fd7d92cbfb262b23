// Owns: the up-front memory check of a large request — the bytes it will need on the device and on the host
// against the device's global memory, the machine's physical memory and the process's address-space limit —
// so that a request larger than either is refused in one line before anything is allocated.
#pragma once

#include <string>

namespace vgr {

struct DeviceInfo;

// The host memory a process may use: the physical memory, or less under an address-space or data limit.
unsigned long long host_memory_bytes();

// InputError "WHAT needs about 12.3 GiB of device memory, more than the 8.0 GiB of DEVICE" when `bytes` is
// more than the device's global memory (0 = unknown: no check).
void check_device_memory(const DeviceInfo& device, double bytes, const std::string& what);
// The same against host_memory_bytes().
void check_host_memory(double bytes, const std::string& what);

}  // namespace vgr
