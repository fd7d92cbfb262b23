// Owns: the work-group choice shared by the trainer's kernels (src/train/*): a power of two <= 64 that the
// device and every kernel of a program allow (kernels take it as -DWG=), and the buffer-size check.
#pragma once

#include <algorithm>
#include <string>

#include "host/runtime.hpp"

namespace vgr {

inline size_t pow2_floor(size_t v) {
    size_t p = 1;
    while (p * 2 <= v) p *= 2;
    return p;
}

// The largest power of two <= 64 the device allows for a work-group.
inline size_t loss_work_group(const DeviceInfo& d) {
    size_t lim = 64;
    if (d.max_work_group_size) lim = std::min(lim, d.max_work_group_size);
    if (d.max_work_item_sizes[0]) lim = std::min(lim, d.max_work_item_sizes[0]);
    return pow2_floor(std::max<size_t>(lim, 1));
}

// Builds kernels with build("-DWG=<wg>"), which returns the smallest of their own work-group limits; halves
// wg and rebuilds while that limit is below wg. Returns the wg the kernels were built with.
template <typename Build> size_t build_with_wg(size_t wg, Build&& build) {
    for (;;) {
        const size_t limit = build("-DWG=" + std::to_string(wg));
        if (limit >= wg || wg == 1) return wg;
        wg = pow2_floor(limit);
    }
}

// LaunchError unless a buffer holds at least `want` values.
inline void need_values(const std::string& who, const std::string& name, size_t have, size_t want) {
    if (have < want)
        throw LaunchError(who + ": buffer '" + name + "' holds " + std::to_string(have) + " values, " +
                          std::to_string(want) + " needed");
}

}  // namespace vgr
