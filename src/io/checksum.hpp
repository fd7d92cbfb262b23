// Owns: the checksums of vgr's own binary files (model and checkpoint arrays, docs/formats.md): CRC-32
// (zlib's, the one Python's zlib.crc32 and `crc32` compute) written as 8 lower-case hex digits, and the
// one-line error for a file whose bytes no longer match.
#pragma once

#include <cstddef>
#include <cstdint>
#include <string>

namespace vgr::io {

uint32_t crc32_of(const void* data, size_t size);
inline uint32_t crc32_of(const std::string& bytes) { return crc32_of(bytes.data(), bytes.size()); }
// "0a1b2c3d"
std::string crc32_hex(uint32_t crc);
// Throws InputError "FILE: checksum mismatch (crc32 X recorded, Y read): the file is damaged" unless the
// bytes' CRC-32 is `expected_hex`.
void check_crc32(const std::string& file, uint32_t actual, const std::string& expected_hex);

}  // namespace vgr::io
