// Owns: the libFuzzer target of the .npz reader (src/io/npz.cpp: the zip container, zip64 records,
// inflating, CRC-32, members parsed by npy.cpp): any bytes as an .npz file are either refused with an
// InputError or read into members whose data holds exactly the product of their shapes.
#include <cstdint>

#include "fuzz_files.hpp"
#include "io/npz.hpp"

using namespace vgr;

extern "C" int LLVMFuzzerTestOneInput(const uint8_t* data, size_t size) {
    const auto f = fuzz::scratch() / "a.npz";
    fuzz::put_file(f, std::string(reinterpret_cast<const char*>(data), size));
    std::map<std::string, io::NpyArray> members;
    if (!fuzz::refuses_cleanly([&] { members = io::read_npz(f.string()); })) return 0;
    for (const auto& [name, a] : members) {
        size_t n = 1;
        for (size_t s : a.shape) n *= s;
        VGR_FUZZ_REQUIRE(a.data.size() == n, "member '" + name + "' holds the product of its shape");
    }
    return 0;
}
