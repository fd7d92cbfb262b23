// Owns: the tests' way to run the `vgr` command line: its combined stdout and stderr, and its exit code.
#pragma once

#include <cstdio>
#include <string>
#include <sys/wait.h>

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

}  // namespace vgr::test
