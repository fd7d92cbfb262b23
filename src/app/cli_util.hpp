// Owns: small parsers and writers shared by the subcommands (sizes "WxH", atomic file writes).
#pragma once

#include <string>
#include <vector>

#include <nlohmann/json.hpp>

namespace vgr::app {

// "640x480" -> (640, 480); throws InputError naming the option otherwise.
void parse_size(const std::string& text, const std::string& option, int& w, int& h);
// Output times "A:B:STEP" (frames A to B inclusive every STEP, fractional allowed: 0:9:0.5 is slow motion),
// "A:B" (step 1) or "A", each within [0, frames - 1]; empty text means every frame. Throws InputError
// naming the option on malformed text, an empty or reversed range, a step <= 0, a time outside the clip, or
// more than 100000 times.
std::vector<double> parse_times(const std::string& text, const std::string& option, int frames);
// A count "250000", "250k" or "1M" (> 0, at most 1e10); throws InputError naming the option otherwise.
long long parse_count(const std::string& text, const std::string& option);
// The JSON in the file of option `option` (e.g. --config); throws InputError naming the file when it cannot
// be read or is not valid JSON.
nlohmann::json read_json_file(const std::string& path, const std::string& option);
// Writes `text` to `path` through a temporary file and a rename, so no half-written file is left.
void write_file_atomic(const std::string& path, const std::string& text);

}  // namespace vgr::app
