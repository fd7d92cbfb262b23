// Owns: what every `vgr bench` workload shares — min/median/max of repeated timings, the device block of a
// result's JSON, and the side-by-side table of several results (one column per device or file) with the
// ratios of `--compare`.
#pragma once

#include <string>
#include <vector>

#include <nlohmann/json.hpp>

#include "host/runtime.hpp"

namespace vgr::bench {

struct Stats {
    double min = 0, median = 0, max = 0;
};
Stats stats(std::vector<double> v);
nlohmann::json to_json(const Stats& s);

// {"name", "platform", "driver_version", "implementation", "compute_units", "global_mem_bytes"} of rt's device.
nlohmann::json device_json(const Runtime& rt);

// Rows "key: value per result" for the numeric leaves the results share (nested keys joined with '.',
// arrays of objects keyed by their "name"/"stage" fields), columns headed by `labels`. With ratios, a last
// column gives each value of the second result over the first.
std::string side_by_side(const std::vector<nlohmann::json>& results, const std::vector<std::string>& labels,
                         bool ratios);

// The numeric leaves of a result as "path" -> value (the rows side_by_side prints).
std::vector<std::pair<std::string, double>> numeric_leaves(const nlohmann::json& j);

}  // namespace vgr::bench
