// Owns: the doctest entry point. Exposes rusticl's llvmpipe device before any OpenCL call, so every
// device test also runs on Mesa's implementation; and fails a run whose --test-case filter matches no test
// case (ctest runs one case per process by its name, and a name cut short — CMake splits the names that
// doctest_discover_tests reads at ';' — once made 13 cases run nothing and pass).
#define DOCTEST_CONFIG_IMPLEMENT
#include "doctest/doctest.h"

#include <iostream>
#include <sstream>
#include <string>
#include <vector>

#include "host/device.hpp"

int main(int argc, char** argv) {
    vgr::enable_rusticl_llvmpipe();
    bool filtered = false;
    for (int i = 1; i < argc; ++i) {
        const std::string a = argv[i];
        filtered = filtered || a.rfind("--test-case=", 0) == 0 || a.rfind("-tc=", 0) == 0;
    }
    if (filtered) {
        std::vector<char*> args(argv, argv + argc);
        std::string flag = "--count";
        args.push_back(flag.data());
        doctest::Context count((int)args.size(), args.data());
        std::ostringstream os;
        count.setCout(&os);
        count.run();
        if (os.str().find("passing the current filters: 0\n") != std::string::npos) {
            std::cerr << "vgr_tests: no test case matches the --test-case filter (a name with ';' is cut short by ctest)\n";
            return 1;
        }
    }
    doctest::Context ctx(argc, argv);
    return ctx.run();
}
