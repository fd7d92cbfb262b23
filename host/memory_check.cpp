// Owns: the checks of memory_check.hpp.
#include "host/memory_check.hpp"

#include <algorithm>
#include <cstdio>
#include <sys/resource.h>
#include <unistd.h>

#include "host/device.hpp"
#include "host/errors.hpp"

namespace vgr {
namespace {

std::string gib(double bytes) {
    char b[32];
    std::snprintf(b, sizeof b, "%.1f GiB", bytes / (1024.0 * 1024.0 * 1024.0));
    return b;
}

}  // namespace

unsigned long long host_memory_bytes() {
    const long pages = ::sysconf(_SC_PHYS_PAGES), page = ::sysconf(_SC_PAGE_SIZE);
    unsigned long long m = pages > 0 && page > 0 ? (unsigned long long)pages * (unsigned long long)page : ~0ull;
    for (int which : {RLIMIT_AS, RLIMIT_DATA}) {
        rlimit r{};
        if (::getrlimit(which, &r) == 0 && r.rlim_cur != RLIM_INFINITY) m = std::min<unsigned long long>(m, r.rlim_cur);
    }
    return m;
}

void check_device_memory(const DeviceInfo& device, double bytes, const std::string& what) {
    const double have = (double)device.global_mem_bytes;
    if (have > 0 && bytes > have)
        throw InputError(what + " needs about " + gib(bytes) + " of device memory, more than the " + gib(have) + " of " +
                         device.label());
}

void check_host_memory(double bytes, const std::string& what) {
    const double have = (double)host_memory_bytes();
    if (bytes > have)
        throw InputError(what + " needs about " + gib(bytes) + " of host memory, more than the " + gib(have) + " this process may use");
}

}  // namespace vgr
