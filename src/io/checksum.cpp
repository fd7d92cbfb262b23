// Owns: the implementation of checksum.hpp (zlib's CRC-32).
#include "io/checksum.hpp"

#include <algorithm>
#include <cstdio>
#include <zlib.h>

#include "host/errors.hpp"

namespace vgr::io {

uint32_t crc32_of(const void* data, size_t size) {
    uLong c = crc32(0L, Z_NULL, 0);
    const auto* p = static_cast<const Bytef*>(data);
    while (size > 0) {  // zlib takes uInt lengths
        const uInt n = (uInt)std::min<size_t>(size, 1u << 30);
        c = crc32(c, p, n);
        p += n;
        size -= n;
    }
    return (uint32_t)c;
}

std::string crc32_hex(uint32_t crc) {
    char b[16];
    std::snprintf(b, sizeof b, "%08x", (unsigned)crc);
    return b;
}

void check_crc32(const std::string& file, uint32_t actual, const std::string& expected_hex) {
    if (crc32_hex(actual) == expected_hex) return;
    throw InputError(file + ": checksum mismatch (crc32 " + expected_hex + " recorded, " + crc32_hex(actual) +
                     " read): the file is damaged");
}

}  // namespace vgr::io
