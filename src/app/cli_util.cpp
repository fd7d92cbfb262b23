// Owns: the helpers of cli_util.hpp.
#include "app/cli_util.hpp"

#include <cstdio>
#include <filesystem>
#include <fstream>
#include <unistd.h>

#include "host/errors.hpp"
#include "io/atomic_file.hpp"

namespace vgr::app {

void parse_size(const std::string& text, const std::string& option, int& w, int& h) {
    char tail = 0;
    if (std::sscanf(text.c_str(), "%dx%d%c", &w, &h, &tail) != 2 || w <= 0 || h <= 0 || w > 16384 || h > 16384)
        throw InputError(option + " '" + text + "' is not a size WxH with 1 <= W, H <= 16384");
}

void write_file_atomic(const std::string& path, const std::string& text) { io::write_file_atomic(path, text); }

}  // namespace vgr::app
