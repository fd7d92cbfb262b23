// Owns: the libFuzzer target of the .npy parser (src/io/npy.cpp): any bytes are parsed in memory and, as
// a file, through read_npy (with its CRC-32); either refuses them with an InputError or returns an array
// whose data holds exactly the product of its shape, the same both ways.
#include <cstdint>
#include <cstring>

#include "fuzz_files.hpp"
#include "io/checksum.hpp"
#include "io/npy.hpp"

using namespace vgr;

extern "C" int LLVMFuzzerTestOneInput(const uint8_t* data, size_t size) {
    io::NpyArray mem;
    const bool ok = fuzz::refuses_cleanly([&] { mem = io::parse_npy(data, size, "fuzz.npy"); });
    if (ok) {
        size_t n = 1;
        for (size_t s : mem.shape) n *= s;
        VGR_FUZZ_REQUIRE(mem.data.size() == n, "the data holds the product of the shape");
        VGR_FUZZ_REQUIRE(mem.size() == n, "NpyArray::size() is the product of the shape");
    }
    // The same bytes as a file: the file reader must agree with the in-memory one.
    const auto f = fuzz::scratch() / "a.npy";
    fuzz::put_file(f, std::string(reinterpret_cast<const char*>(data), size));
    io::NpyArray file;
    uint32_t crc = 0;
    const bool file_ok = fuzz::refuses_cleanly([&] { file = io::read_npy(f.string(), &crc); });
    VGR_FUZZ_REQUIRE(file_ok == ok, "read_npy and parse_npy agree on whether the bytes are an array");
    if (file_ok) {
        VGR_FUZZ_REQUIRE(crc == io::crc32_of(data, size), "read_npy's CRC-32 is that of the bytes");
        VGR_FUZZ_REQUIRE(file.shape == mem.shape, "the same shape");
        VGR_FUZZ_REQUIRE(file.data.size() == mem.data.size() &&
                             (mem.data.empty() ||
                              std::memcmp(file.data.data(), mem.data.data(), mem.data.size() * sizeof(float)) == 0),
                         "the same values");
    }
    return 0;
}
