// Owns: the .npy parser and writer of npy.hpp (in memory, so that npz.cpp reads and writes members with them).
#include "io/npy.hpp"

#include <cstring>
#include <filesystem>
#include <fstream>
#include <iterator>
#include <sstream>
#include <unistd.h>

#include "host/errors.hpp"
#include "io/atomic_file.hpp"
#include "io/checksum.hpp"

namespace vgr::io {
namespace {

float half_to_float(uint16_t h) {
    const uint32_t s = (h >> 15) & 1, e = (h >> 10) & 31, m = h & 1023;
    uint32_t bits;
    if (e == 0) {
        if (m == 0) bits = s << 31;
        else {  // subnormal
            int ee = -1;
            uint32_t mm = m;
            do {
                ++ee;
                mm <<= 1;
            } while (!(mm & 1024));
            bits = (s << 31) | ((uint32_t)(127 - 15 - ee) << 23) | ((mm & 1023) << 13);
        }
    } else if (e == 31) bits = (s << 31) | 0x7f800000u | (m << 13);
    else bits = (s << 31) | ((e + 112) << 23) | (m << 13);
    float f;
    std::memcpy(&f, &bits, 4);
    return f;
}

std::string field(const std::string& header, const std::string& key, const std::string& path) {
    const auto k = header.find("'" + key + "'");
    if (k == std::string::npos) throw InputError(path + ": .npy header has no '" + key + "'");
    auto c = header.find(':', k);
    if (c == std::string::npos) throw InputError(path + ": malformed .npy header");
    ++c;
    while (c < header.size() && header[c] == ' ') ++c;
    if (c >= header.size()) throw InputError(path + ": malformed .npy header");
    if (header[c] == '\'') {
        const auto e = header.find('\'', c + 1);
        if (e == std::string::npos) throw InputError(path + ": malformed .npy header");
        return header.substr(c + 1, e - c - 1);
    }
    if (header[c] == '(') {
        const auto e = header.find(')', c);
        if (e == std::string::npos) throw InputError(path + ": malformed .npy header");
        return header.substr(c + 1, e - c - 1);
    }
    auto e = header.find_first_of(",}", c);
    return header.substr(c, e - c);
}

void write_raw(const std::string& path, const std::string& descr, const std::vector<size_t>& shape, const void* data,
               size_t bytes) {
    const std::string file = npy_bytes(descr, shape, data, bytes);
    const std::string tmp = path + ".tmp" + std::to_string(::getpid());
    {
        std::ofstream out(tmp, std::ios::binary);
        out.write(file.data(), (std::streamsize)file.size());
        out.close();
        if (!out) {
            std::filesystem::remove(tmp);
            throw InputError("cannot write " + path);
        }
    }
    std::error_code ec;
    std::filesystem::rename(tmp, path, ec);
    if (ec) throw InputError("cannot write " + path + ": " + ec.message());
}

}  // namespace

std::string npy_bytes(const std::string& descr, const std::vector<size_t>& shape, const void* data, size_t bytes) {
    std::string sh = "(";
    for (size_t i = 0; i < shape.size(); ++i) sh += std::to_string(shape[i]) + (shape.size() == 1 ? "," : (i + 1 < shape.size() ? ", " : ""));
    sh += ")";
    std::string header = "{'descr': '" + descr + "', 'fortran_order': False, 'shape': " + sh + ", }";
    const size_t total = 10 + header.size() + 1;
    header += std::string((64 - total % 64) % 64, ' ') + "\n";
    std::string out;
    out.reserve(10 + header.size() + bytes);
    out.append("\x93NUMPY\x01\x00", 8);
    const uint16_t hl = (uint16_t)header.size();
    out.push_back((char)(hl & 0xff));
    out.push_back((char)(hl >> 8));
    out += header;
    if (bytes) out.append(static_cast<const char*>(data), bytes);
    return out;
}

NpyArray parse_npy(const void* bytes, size_t size, const std::string& path) {
    const auto* p = static_cast<const unsigned char*>(bytes);
    if (size < 8 || std::memcmp(p, "\x93NUMPY", 6) != 0) throw InputError(path + ": not a .npy file");
    const int major = p[6];
    uint32_t hlen = 0;
    size_t pos = 8;
    if (major == 1) {
        if (size < 10) throw InputError(path + ": truncated .npy header");
        hlen = (uint32_t)p[8] | ((uint32_t)p[9] << 8);
        pos = 10;
    } else if (major == 2 || major == 3) {
        if (size < 12) throw InputError(path + ": truncated .npy header");
        hlen = (uint32_t)p[8] | ((uint32_t)p[9] << 8) | ((uint32_t)p[10] << 16) | ((uint32_t)p[11] << 24);
        pos = 12;
    } else {
        throw InputError(path + ": unsupported .npy version " + std::to_string(major));
    }
    if (hlen > (1u << 20)) throw InputError(path + ": .npy header too large");
    if (size - pos < hlen) throw InputError(path + ": truncated .npy header");
    const std::string header(reinterpret_cast<const char*>(p + pos), hlen);
    pos += hlen;
    const std::string descr = field(header, "descr", path);
    const std::string fortran = field(header, "fortran_order", path);
    if (fortran.find("True") != std::string::npos) throw InputError(path + ": Fortran-order .npy arrays are not supported");
    NpyArray a;
    std::stringstream ss(field(header, "shape", path));
    std::string tok;
    size_t n = 1;
    while (std::getline(ss, tok, ',')) {
        const auto q = tok.find_first_not_of(" ");
        if (q == std::string::npos) continue;
        char* end = nullptr;
        const long long v = std::strtoll(tok.c_str() + q, &end, 10);
        if (v < 0 || end == tok.c_str() + q) throw InputError(path + ": bad shape in .npy header");
        a.shape.push_back((size_t)v);
        if (v > 0 && n > (size_t(1) << 34) / (size_t)v) throw InputError(path + ": array too large");
        n *= (size_t)v;
    }
    if (n > (size_t(1) << 34)) throw InputError(path + ": array too large");
    if (descr.size() < 3) throw InputError(path + ": unsupported dtype '" + descr + "'");
    const char order = descr[0], kind = descr[1];
    const int width = std::atoi(descr.c_str() + 2);
    if (order == '>' && width > 1) throw InputError(path + ": big-endian .npy arrays are not supported");
    if (width <= 0 || width > 8) throw InputError(path + ": unsupported dtype '" + descr + "'");
    if (size - pos < n * (size_t)width) throw InputError(path + ": truncated .npy data");
    const unsigned char* raw = p + pos;
    a.data.resize(n);
    auto conv = [&](auto tag) {
        using T = decltype(tag);
        for (size_t i = 0; i < n; ++i) {
            T v;
            std::memcpy(&v, raw + i * sizeof(T), sizeof(T));
            a.data[i] = (float)v;
        }
    };
    if (kind == 'f' && width == 4) conv(float{});
    else if (kind == 'f' && width == 8) conv(double{});
    else if (kind == 'f' && width == 2) {
        for (size_t i = 0; i < n; ++i) {
            uint16_t h;
            std::memcpy(&h, raw + 2 * i, 2);
            a.data[i] = half_to_float(h);
        }
    } else if (kind == 'u' && width == 1) conv(uint8_t{});
    else if (kind == 'b' && width == 1) conv(uint8_t{});
    else if (kind == 'u' && width == 2) conv(uint16_t{});
    else if (kind == 'i' && width == 1) conv(int8_t{});
    else if (kind == 'i' && width == 2) conv(int16_t{});
    else if (kind == 'i' && width == 4) conv(int32_t{});
    else if (kind == 'i' && width == 8) conv(int64_t{});
    else if (kind == 'u' && width == 4) conv(uint32_t{});
    else throw InputError(path + ": unsupported dtype '" + descr + "'");
    return a;
}

NpyArray read_npy(const std::string& path, uint32_t* crc32) {
    const std::string bytes = read_file(path);
    if (crc32) *crc32 = crc32_of(bytes);
    return parse_npy(bytes.data(), bytes.size(), path);
}

void write_npy(const std::string& path, const std::vector<size_t>& shape, const float* data) {
    size_t n = 1;
    for (auto s : shape) n *= s;
    write_raw(path, "<f4", shape, data, n * 4);
}

void write_npy_u8(const std::string& path, const std::vector<size_t>& shape, const uint8_t* data) {
    size_t n = 1;
    for (auto s : shape) n *= s;
    write_raw(path, "|u1", shape, data, n);
}

}  // namespace vgr::io
