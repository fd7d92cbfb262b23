// Owns: the tests' way to run the `vgr` command line: its combined stdout and stderr, its exit code, and the
// check that bad input is refused with one line and no output.
#pragma once

#include <algorithm>
#include <cstdio>
#include <filesystem>
#include <string>
#include <sys/wait.h>

#include "doctest/doctest.h"

namespace vgr::test {

inline std::string run_cli(const std::string& args, int* code) {
    const std::string cmd = std::string(VGR_CLI_PATH) + " " + args + " 2>&1";
    FILE* p = popen(cmd.c_str(), "r");
    std::string out;
    char buf[512];
    while (p && fgets(buf, sizeof buf, p)) out += buf;
    const int st = p ? pclose(p) : -1;
    *code = WIFEXITED(st) ? WEXITSTATUS(st) : -1;
    return out;
}

// Bad input: the command exits non-zero with one line that contains `needle`, and `must_not_exist` (its
// output) is not there.
inline void check_refused(const std::string& args, const std::string& needle, const std::filesystem::path& must_not_exist) {
    int code = 0;
    const std::string o = run_cli(args, &code);
    INFO(args << " -> " << o);
    CHECK(code != 0);
    CHECK(o.find(needle) != std::string::npos);
    CHECK(std::count(o.begin(), o.end(), '\n') == 1);
    CHECK(!std::filesystem::exists(must_not_exist));
}

}  // namespace vgr::test
