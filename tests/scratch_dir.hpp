// Owns: the tests' temporary folders: an empty folder per test tag and process, under the system's
// temporary directory.
#pragma once

#include <filesystem>
#include <string>
#include <unistd.h>

namespace vgr::test {

inline std::filesystem::path scratch_dir(const std::string& tag) {
    auto p = std::filesystem::temp_directory_path() / ("vgr-test-" + tag + "-" + std::to_string(::getpid()));
    std::filesystem::remove_all(p);
    std::filesystem::create_directories(p);
    return p;
}

}  // namespace vgr::test
