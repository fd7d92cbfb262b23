// Owns: reading and writing NumPy .npy files (format 1.0/2.0/3.0, C order): float32, float64, float16,
// uint8, uint16, int32, int64 and bool arrays are read (converted to float32 or kept as bytes); float32 and
// uint8 are written. Errors are one-line InputErrors naming the file.
#pragma once

#include <cstdint>
#include <string>
#include <vector>

namespace vgr::io {

struct NpyArray {
    std::vector<size_t> shape;
    std::vector<float> data;  // converted to float32, C order
    size_t size() const {
        size_t n = 1;
        for (auto s : shape) n *= s;
        return n;
    }
};

// Reads any numeric .npy as float32. Throws InputError on a malformed or truncated file. With `crc32`, also
// the CRC-32 of the file's bytes (io/checksum.hpp), for files whose checksum is recorded.
NpyArray read_npy(const std::string& path, uint32_t* crc32 = nullptr);
// The same parser on an .npy held in memory (an .npz member); `source` begins every error message.
NpyArray parse_npy(const void* bytes, size_t size, const std::string& source);
// The bytes of an .npy file (format 1.0) of dtype `descr` ("<f4", "|u1", "|b1", "<i4") whose C-order data
// is the `bytes` bytes at `data`.
std::string npy_bytes(const std::string& descr, const std::vector<size_t>& shape, const void* data, size_t bytes);
// Writes float32 (dtype '<f4') or uint8 ('|u1'); the file is written through a temporary and renamed.
void write_npy(const std::string& path, const std::vector<size_t>& shape, const float* data);
void write_npy_u8(const std::string& path, const std::vector<size_t>& shape, const uint8_t* data);

}  // namespace vgr::io
