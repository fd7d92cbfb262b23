// Owns: small parsers and writers shared by the subcommands (sizes "WxH", atomic file writes).
#pragma once

#include <string>

namespace vgr::app {

// "640x480" -> (640, 480); throws InputError naming the option otherwise.
void parse_size(const std::string& text, const std::string& option, int& w, int& h);
// Writes `text` to `path` through a temporary file and a rename, so no half-written file is left.
void write_file_atomic(const std::string& path, const std::string& text);

}  // namespace vgr::app
