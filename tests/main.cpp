// Owns: the doctest entry point. Exposes rusticl's llvmpipe device before any OpenCL call, so every
// device test also runs on Mesa's implementation.
#define DOCTEST_CONFIG_IMPLEMENT
#include "doctest/doctest.h"

#include "host/device.hpp"

int main(int argc, char** argv) {
    vgr::enable_rusticl_llvmpipe();
    doctest::Context ctx(argc, argv);
    return ctx.run();
}
