// Owns: the .npz reader and writer of npz.hpp: the zip container (end of central directory, zip64 records
// as Python's zipfile writes them, local headers), inflating deflated members with zlib and checking every
// member's CRC-32; the members themselves are parsed and serialised by npy.cpp.
#include "io/npz.hpp"

#include "io/atomic_file.hpp"

#include <zlib.h>

#include <cmath>
#include <cstring>
#include <filesystem>
#include <fstream>
#include <iterator>
#include <limits>
#include <unistd.h>

#include "host/errors.hpp"

namespace vgr::io {
namespace {

constexpr uint32_t kLocalSig = 0x04034b50, kCentralSig = 0x02014b50, kEndSig = 0x06054b50;
constexpr uint32_t kZip64EndSig = 0x06064b50, kZip64LocatorSig = 0x07064b50;

uint16_t u16(const std::string& b, size_t at) { return (uint16_t)((unsigned char)b[at] | ((unsigned char)b[at + 1] << 8)); }
uint32_t u32(const std::string& b, size_t at) { return (uint32_t)u16(b, at) | ((uint32_t)u16(b, at + 2) << 16); }
uint64_t u64(const std::string& b, size_t at) { return (uint64_t)u32(b, at) | ((uint64_t)u32(b, at + 4) << 32); }

void put16(std::string& b, uint16_t v) {
    b.push_back((char)(v & 0xff));
    b.push_back((char)(v >> 8));
}
void put32(std::string& b, uint32_t v) {
    put16(b, (uint16_t)(v & 0xffff));
    put16(b, (uint16_t)(v >> 16));
}

uint32_t crc32_of(const std::string& s) {
    uLong c = crc32(0L, Z_NULL, 0);
    size_t at = 0;
    while (at < s.size()) {  // zlib takes uInt lengths
        const uInt n = (uInt)std::min<size_t>(s.size() - at, 1u << 30);
        c = crc32(c, reinterpret_cast<const Bytef*>(s.data() + at), n);
        at += n;
    }
    return (uint32_t)c;
}

// Raw deflate (no zlib header, windowBits -15) of `size` bytes, which must inflate to exactly `expected`.
std::string inflate_raw(const char* data, size_t size, uint64_t expected, const std::string& where) {
    if (expected > (uint64_t(1) << 36)) throw InputError(where + ": member too large");
    // Deflate makes at most 1032 bytes of one (a 258-byte match per 2 bits): a stated size beyond that is a
    // corrupt header, refused before the buffer for it is allocated.
    if (expected > (uint64_t)size * 1032 + 64)
        throw InputError(where + ": states " + std::to_string(expected) + " bytes uncompressed, more than its " +
                         std::to_string(size) + " deflated bytes can hold (corrupt archive)");
    std::string out((size_t)expected + 1, '\0');  // one spare byte reveals data beyond the stated size
    z_stream z{};
    if (inflateInit2(&z, -15) != Z_OK) throw InputError(where + ": cannot start zlib inflate");
    z.next_in = reinterpret_cast<Bytef*>(const_cast<char*>(data));
    z.next_out = reinterpret_cast<Bytef*>(out.data());
    size_t in_left = size, out_left = out.size();
    int rc;
    for (;;) {
        if (z.avail_in == 0 && in_left) {
            z.avail_in = (uInt)std::min<size_t>(in_left, 1u << 30);
            in_left -= z.avail_in;
        }
        if (z.avail_out == 0 && out_left) {
            z.avail_out = (uInt)std::min<size_t>(out_left, 1u << 30);
            out_left -= z.avail_out;
        }
        rc = inflate(&z, Z_NO_FLUSH);
        if (rc == Z_STREAM_END) break;
        const bool stuck = rc == Z_BUF_ERROR && ((z.avail_in == 0 && !in_left) || (z.avail_out == 0 && !out_left));
        if ((rc != Z_OK && rc != Z_BUF_ERROR) || stuck) break;
    }
    const uint64_t produced = z.total_out;
    inflateEnd(&z);
    if (produced > expected) throw InputError(where + ": inflates to more than its stated size");
    if (rc != Z_STREAM_END) throw InputError(where + ": corrupt or truncated deflate data");
    if (produced != expected) throw InputError(where + ": inflates to " + std::to_string(produced) + " bytes, not " + std::to_string(expected));
    out.resize((size_t)expected);
    return out;
}

struct Entry {
    std::string name;
    uint16_t flags = 0, method = 0;
    uint32_t crc = 0;
    uint64_t csize = 0, usize = 0, offset = 0;
};

// Locates the central directory: (offset, entries), through the zip64 records when the classic ones are
// saturated.
std::pair<uint64_t, uint64_t> central_directory(const std::string& b, const std::string& path) {
    if (b.size() < 22) throw InputError(path + ": not a zip archive (too short for an .npz)");
    size_t end = std::string::npos;
    const size_t lowest = b.size() > 22 + 65535 ? b.size() - 22 - 65535 : 0;
    for (size_t at = b.size() - 22 + 1; at-- > lowest;) {
        if (u32(b, at) == kEndSig && at + 22 + u16(b, at + 20) == b.size()) {
            end = at;
            break;
        }
    }
    if (end == std::string::npos) throw InputError(path + ": not a zip archive (no end of central directory; truncated?)");
    if (u16(b, end + 4) != 0 || u16(b, end + 6) != 0) throw InputError(path + ": multi-disk zip archives are not supported");
    uint64_t entries = u16(b, end + 10), size = u32(b, end + 12), offset = u32(b, end + 16);
    if (entries == 0xffff || size == 0xffffffffu || offset == 0xffffffffu) {
        if (end < 20 || u32(b, end - 20) != kZip64LocatorSig) throw InputError(path + ": zip64 archive without its locator");
        const uint64_t z64 = u64(b, end - 20 + 8);
        if (z64 > b.size() || b.size() - z64 < 56 || u32(b, (size_t)z64) != kZip64EndSig)  // no z64 + 56: it may wrap
            throw InputError(path + ": corrupt zip64 end of central directory");
        entries = u64(b, (size_t)z64 + 32);
        size = u64(b, (size_t)z64 + 40);
        offset = u64(b, (size_t)z64 + 48);
    }
    if (offset > b.size() || size > b.size() - offset) throw InputError(path + ": central directory outside the file (truncated?)");
    return {offset, entries};
}

std::vector<Entry> entries_of(const std::string& b, const std::string& path) {
    auto [at, count] = central_directory(b, path);
    std::vector<Entry> out;
    for (uint64_t i = 0; i < count; ++i) {
        if (at + 46 > b.size() || u32(b, (size_t)at) != kCentralSig) throw InputError(path + ": corrupt central directory (entry " + std::to_string(i) + ")");
        const size_t p = (size_t)at;
        Entry e;
        e.flags = u16(b, p + 8);
        e.method = u16(b, p + 10);
        e.crc = u32(b, p + 16);
        e.csize = u32(b, p + 20);
        e.usize = u32(b, p + 24);
        const size_t nlen = u16(b, p + 28), xlen = u16(b, p + 30), clen = u16(b, p + 32);
        e.offset = u32(b, p + 42);
        if (p + 46 + nlen + xlen + clen > b.size()) throw InputError(path + ": corrupt central directory (entry " + std::to_string(i) + ")");
        e.name = b.substr(p + 46, nlen);
        // zip64 extended information: only the saturated fields are present, in this order.
        for (size_t x = p + 46 + nlen; x + 4 <= p + 46 + nlen + xlen;) {
            const uint16_t id = u16(b, x), len = u16(b, x + 2);
            if (x + 4 + len > p + 46 + nlen + xlen) break;
            if (id == 0x0001) {
                size_t f = x + 4;
                auto take = [&](uint64_t& v) {
                    if (v != 0xffffffffu) return;
                    if (f + 8 > x + 4 + len) throw InputError(path + ": member '" + e.name + "': corrupt zip64 field");
                    v = u64(b, f);
                    f += 8;
                };
                take(e.usize);
                take(e.csize);
                take(e.offset);
            }
            x += 4 + len;
        }
        out.push_back(std::move(e));
        at = p + 46 + nlen + xlen + clen;
    }
    return out;
}

}  // namespace

std::map<std::string, NpyArray> read_npz(const std::string& path) {
    std::ifstream in(path, std::ios::binary);
    if (!in) throw InputError("cannot open " + path);
    const std::string b((std::istreambuf_iterator<char>(in)), std::istreambuf_iterator<char>());
    if (in.bad()) throw InputError("cannot read " + path);
    std::map<std::string, NpyArray> out;
    for (const Entry& e : entries_of(b, path)) {
        if (!e.name.empty() && e.name.back() == '/') continue;  // a folder entry
        const std::string where = path + ": member '" + e.name + "'";
        if (e.flags & 1) throw InputError(where + ": encrypted members are not supported");
        // A zip64 offset is any 64-bit value: compared without e.offset + 30, which may wrap.
        if (e.offset > b.size() || b.size() - e.offset < 30 || u32(b, (size_t)e.offset) != kLocalSig)
            throw InputError(where + ": corrupt local header (truncated?)");
        const size_t data = (size_t)e.offset + 30 + u16(b, (size_t)e.offset + 26) + u16(b, (size_t)e.offset + 28);
        if (data > b.size() || e.csize > b.size() - data) throw InputError(where + ": data runs past the end of the file (truncated?)");
        std::string bytes;
        if (e.method == 0) {
            if (e.csize != e.usize) throw InputError(where + ": stored member with differing sizes");
            bytes = b.substr(data, (size_t)e.csize);
        } else if (e.method == 8) {
            bytes = inflate_raw(b.data() + data, (size_t)e.csize, e.usize, where);
        } else {
            throw InputError(where + ": unsupported compression method " + std::to_string(e.method));
        }
        if (crc32_of(bytes) != e.crc) throw InputError(where + ": CRC-32 mismatch (corrupt archive)");
        std::string key = e.name;
        if (key.size() > 4 && key.compare(key.size() - 4, 4, ".npy") == 0) key.resize(key.size() - 4);
        if (out.count(key)) throw InputError(where + ": appears twice");
        out.emplace(key, parse_npy(bytes.data(), bytes.size(), where));
    }
    return out;
}

void write_npz(const std::string& path, const std::vector<NpzMember>& members) {
    if (members.size() >= 0xffff) throw InputError("cannot write " + path + ": too many members");
    std::string zip, central;
    for (const NpzMember& m : members) {
        const std::string name = m.name + ".npy";
        if (m.name.empty() || name.size() > 0xffff) throw InputError("cannot write " + path + ": bad member name '" + m.name + "'");
        size_t n = 1;
        for (auto s : m.shape) n *= s;
        if (m.data.size() != n)
            throw InputError("cannot write " + path + ": member '" + m.name + "' has " + std::to_string(m.data.size()) +
                             " values for its shape");
        std::string npy;
        if (m.dtype == "f4") {
            npy = npy_bytes("<f4", m.shape, m.data.data(), n * 4);
        } else if (m.dtype == "b1") {
            std::vector<uint8_t> v(n);
            for (size_t i = 0; i < n; ++i) v[i] = m.data[i] != 0.0f;
            npy = npy_bytes("|b1", m.shape, v.data(), n);
        } else if (m.dtype == "i4") {
            std::vector<int32_t> v(n);
            for (size_t i = 0; i < n; ++i) {
                const float x = m.data[i];
                if (!std::isfinite(x) || std::fabs(x) > 2147483520.0f)
                    throw InputError("cannot write " + path + ": member '" + m.name + "' holds a value outside int32");
                v[i] = (int32_t)std::lround(x);
            }
            npy = npy_bytes("<i4", m.shape, v.data(), n * 4);
        } else {
            throw InputError("cannot write " + path + ": member '" + m.name + "' has unsupported dtype '" + m.dtype + "'");
        }
        if (npy.size() >= 0xffffffffu || zip.size() >= 0xffffffffu) throw InputError("cannot write " + path + ": archive over 4 GiB");
        const uint32_t crc = crc32_of(npy), size = (uint32_t)npy.size(), offset = (uint32_t)zip.size();
        // Local header: version 2.0, no flags, stored, 1980-01-01 00:00.
        put32(zip, kLocalSig);
        put16(zip, 20);
        put16(zip, 0);
        put16(zip, 0);
        put16(zip, 0);
        put16(zip, 0x21);
        put32(zip, crc);
        put32(zip, size);
        put32(zip, size);
        put16(zip, (uint16_t)name.size());
        put16(zip, 0);
        zip += name;
        zip += npy;
        put32(central, kCentralSig);
        put16(central, 20);  // made by: MS-DOS/FAT attributes, version 2.0
        put16(central, 20);
        put16(central, 0);
        put16(central, 0);
        put16(central, 0);
        put16(central, 0x21);
        put32(central, crc);
        put32(central, size);
        put32(central, size);
        put16(central, (uint16_t)name.size());
        put16(central, 0);  // extra
        put16(central, 0);  // comment
        put16(central, 0);  // disk
        put16(central, 0);  // internal attributes
        put32(central, 0);  // external attributes
        put32(central, offset);
        central += name;
    }
    if (zip.size() + central.size() >= 0xffffffffu) throw InputError("cannot write " + path + ": archive over 4 GiB");
    const uint32_t cd_offset = (uint32_t)zip.size(), cd_size = (uint32_t)central.size();
    zip += central;
    put32(zip, kEndSig);
    put16(zip, 0);
    put16(zip, 0);
    put16(zip, (uint16_t)members.size());
    put16(zip, (uint16_t)members.size());
    put32(zip, cd_size);
    put32(zip, cd_offset);
    put16(zip, 0);

    write_file_atomic(path, zip);
}

}  // namespace vgr::io
