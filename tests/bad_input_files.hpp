// Owns: the small file makers of the bad-input tests (tests/test_bad_input.cpp): bytes in and out, cut and
// damaged copies, hand-written .npy files (any header, shape or dtype), PNGs (valid, or a header that
// declares any size), short videos, and edits of JSON manifests.
#pragma once

#include <cstdint>
#include <cstring>
#include <filesystem>
#include <fstream>
#include <functional>
#include <iterator>
#include <string>
#include <vector>

#include <OpenImageIO/imageio.h>
#include <nlohmann/json.hpp>

#include "io/checksum.hpp"
#include "io/image_io.hpp"
#include "io/npy.hpp"
#include "io/video_writer.hpp"

#include "doctest/doctest.h"

namespace vgr::test {

namespace bad_fs = std::filesystem;

inline std::string file_bytes(const bad_fs::path& f) {
    std::ifstream in(f, std::ios::binary);
    REQUIRE_MESSAGE(in.good(), "cannot open " << f.string());
    return std::string((std::istreambuf_iterator<char>(in)), std::istreambuf_iterator<char>());
}

inline void put_bytes(const bad_fs::path& f, const std::string& b) {
    if (f.has_parent_path()) bad_fs::create_directories(f.parent_path());
    std::ofstream out(f, std::ios::binary | std::ios::trunc);
    out.write(b.data(), (std::streamsize)b.size());
    REQUIRE_MESSAGE(out.good(), "cannot write " << f.string());
}

// Keeps the first `fraction` of the file's bytes.
inline void cut_file(const bad_fs::path& f, double fraction) {
    const std::string b = file_bytes(f);
    put_bytes(f, b.substr(0, (size_t)(b.size() * fraction)));
}

// Overwrites `n` bytes from `at` (a fraction of the size) with `byte`.
inline void smear_file(const bad_fs::path& f, double at, size_t n, char byte) {
    std::string b = file_bytes(f);
    const size_t from = (size_t)(b.size() * at);
    for (size_t i = from; i < b.size() && i < from + n; ++i) b[i] = byte;
    put_bytes(f, b);
}

inline void copy_tree(const bad_fs::path& from, const bad_fs::path& to) {
    bad_fs::create_directories(to.parent_path());
    bad_fs::copy(from, to, bad_fs::copy_options::recursive);
}

inline nlohmann::json json_of(const bad_fs::path& f) { return nlohmann::json::parse(file_bytes(f)); }

inline void edit_json(const bad_fs::path& f, const std::function<void(nlohmann::json&)>& edit) {
    nlohmann::json j = json_of(f);
    edit(j);
    put_bytes(f, j.dump(2));
}

// An .npy of format version 1 with the header dictionary `dict` (padded as NumPy pads it) and raw `data`.
inline std::string npy_with_header(const std::string& dict, const std::string& data) {
    std::string header = dict;
    const size_t total = 10 + header.size() + 1;
    header += std::string((64 - total % 64) % 64, ' ') + "\n";
    std::string out("\x93NUMPY\x01\x00", 8);
    out.push_back((char)(header.size() & 0xff));
    out.push_back((char)(header.size() >> 8));
    return out + header + data;
}

inline std::string floats_bytes(const std::vector<float>& v) {
    return std::string(reinterpret_cast<const char*>(v.data()), v.size() * sizeof(float));
}

inline void write_f32(const bad_fs::path& f, const std::vector<size_t>& shape, const std::vector<float>& v) {
    bad_fs::create_directories(f.parent_path());
    put_bytes(f, io::npy_bytes("<f4", shape, v.data(), v.size() * sizeof(float)));
}

// A float32 array of `shape` holding `value` everywhere, with `special` at element `at` (when at >= 0).
inline void write_filled(const bad_fs::path& f, const std::vector<size_t>& shape, float value, long at = -1,
                         float special = 0) {
    size_t n = 1;
    for (size_t s : shape) n *= s;
    std::vector<float> v(n, value);
    if (at >= 0 && (size_t)at < n) v[(size_t)at] = special;
    write_f32(f, shape, v);
}

// Replaces one element of a float32 .npy (written by vgr: header padded to 64 bytes) by `v`.
inline void poke_f32(const bad_fs::path& f, size_t element, float v) {
    std::string b = file_bytes(f);
    const size_t header = 10 + (size_t)(unsigned char)b[8] + 256 * (size_t)(unsigned char)b[9];
    REQUIRE(b.size() >= header + 4 * (element + 1));
    std::memcpy(&b[header + 4 * element], &v, 4);
    put_bytes(f, b);
}

inline void write_png(const bad_fs::path& f, int w, int h, int channels, uint8_t value) {
    bad_fs::create_directories(f.parent_path());
    std::vector<uint8_t> px((size_t)w * h * channels, value);
    io::write_png_u8(f.string(), w, h, channels, px.data());
}

inline void write_exr(const bad_fs::path& f, int w, int h, int channels, float value, long at = -1, float special = 0) {
    bad_fs::create_directories(f.parent_path());
    std::vector<float> px((size_t)w * h * channels, value);
    if (at >= 0 && (size_t)at < px.size()) px[(size_t)at] = special;
    io::write_exr(f.string(), w, h, channels, px.data());
}

// A single-channel 16-bit PNG.
inline void write_png16(const bad_fs::path& f, int w, int h, const std::vector<uint16_t>& px) {
    bad_fs::create_directories(f.parent_path());
    auto out = OIIO::ImageOutput::create(f.string());
    REQUIRE(out);
    OIIO::ImageSpec spec(w, h, 1, OIIO::TypeDesc::UINT16);
    REQUIRE(out->open(f.string(), spec));
    REQUIRE(out->write_image(OIIO::TypeDesc::UINT16, px.data()));
    REQUIRE(out->close());
}

// A PNG that is only a signature, an IHDR declaring w x h RGB 8-bit, an empty IDAT and IEND: it opens and
// declares its size, and holds no pixel.
inline std::string png_declaring(uint32_t w, uint32_t h) {
    auto be32 = [](uint32_t v) {
        return std::string{(char)(v >> 24), (char)((v >> 16) & 0xff), (char)((v >> 8) & 0xff), (char)(v & 0xff)};
    };
    auto chunk = [&](const std::string& type, const std::string& data) {
        return be32((uint32_t)data.size()) + type + data + be32(io::crc32_of(type + data));
    };
    const std::string ihdr = be32(w) + be32(h) + std::string{8, 2, 0, 0, 0};
    const std::string empty_zlib("\x78\x9c\x03\x00\x00\x00\x00\x01", 8);
    return std::string("\x89PNG\r\n\x1a\n", 8) + chunk("IHDR", ihdr) + chunk("IDAT", empty_zlib) + chunk("IEND", "");
}

// A short video of `frames` grey-gradient frames.
inline void write_video(const bad_fs::path& f, int frames, int w, int h) {
    bad_fs::create_directories(f.parent_path());
    io::VideoWriter v(f.string(), w, h, 10, "test video");
    std::vector<uint8_t> px((size_t)w * h * 3);
    for (int t = 0; t < frames; ++t) {
        for (size_t i = 0; i < px.size(); ++i) px[i] = (uint8_t)((i * 7 + (size_t)t * 20) & 0xff);
        v.write_rgb(px.data());
    }
    v.commit();
}

}  // namespace vgr::test
