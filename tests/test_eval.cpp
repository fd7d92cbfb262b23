// Owns: tests of the evaluation I/O and scoring — .npz archives (every dtype, deflated members, corrupt
// and truncated archives), the track files (npz and CSV, their errors), the TAP-Vid metrics and query
// sampling on hand-computed cases, mask adherence and the Lucas-Kanade baseline on a synthetic translation.
#include <zlib.h>

#include <algorithm>
#include <cmath>
#include <cstdlib>
#include <filesystem>
#include <fstream>
#include <functional>
#include <iterator>
#include <string>
#include <vector>

#include "doctest/doctest.h"
#include "eval/tapvid.hpp"
#include "eval/tracks.hpp"
#include "host/errors.hpp"
#include "io/npy.hpp"
#include "io/npz.hpp"
#include "scratch_dir.hpp"

using namespace vgr;
namespace fs = std::filesystem;

namespace {

std::string slurp(const fs::path& p) {
    std::ifstream in(p, std::ios::binary);
    return std::string((std::istreambuf_iterator<char>(in)), std::istreambuf_iterator<char>());
}

void spit(const fs::path& p, const std::string& bytes) {
    std::ofstream out(p, std::ios::binary);
    out.write(bytes.data(), (std::streamsize)bytes.size());
}

// Expects an InputError of one line containing every needle.
void expect_input_error(const std::function<void()>& f, const std::vector<std::string>& needles) {
    try {
        f();
        FAIL("expected an InputError");
    } catch (const InputError& e) {
        const std::string msg = e.what();
        INFO("message: " << msg);
        for (const auto& n : needles) CHECK(msg.find(n) != std::string::npos);
        CHECK(msg.find('\n') == std::string::npos);
    }
}

// --- a minimal zip writer for archives write_npz does not make (deflated members, numpy's zip64 local
// headers), written independently of npz.cpp --------------------------------------------------------------
void le16(std::string& b, uint32_t v) {
    b.push_back((char)(v & 0xff));
    b.push_back((char)((v >> 8) & 0xff));
}
void le32(std::string& b, uint32_t v) {
    le16(b, v & 0xffff);
    le16(b, v >> 16);
}
void le64(std::string& b, uint64_t v) {
    le32(b, (uint32_t)v);
    le32(b, (uint32_t)(v >> 32));
}

std::string raw_deflate(const std::string& in) {
    z_stream z{};
    REQUIRE(deflateInit2(&z, 9, Z_DEFLATED, -15, 8, Z_DEFAULT_STRATEGY) == Z_OK);
    std::string out(deflateBound(&z, in.size()) + 16, '\0');
    z.next_in = reinterpret_cast<Bytef*>(const_cast<char*>(in.data()));
    z.avail_in = (uInt)in.size();
    z.next_out = reinterpret_cast<Bytef*>(out.data());
    z.avail_out = (uInt)out.size();
    REQUIRE(deflate(&z, Z_FINISH) == Z_STREAM_END);
    out.resize(z.total_out);
    deflateEnd(&z);
    return out;
}

struct RawMember {
    std::string name, bytes;
    bool deflate = false, zip64_local = false;  // zip64_local: as numpy's savez (force_zip64) writes
};

std::string make_zip(const std::vector<RawMember>& members) {
    std::string zip, cd;
    for (const auto& m : members) {
        const std::string data = m.deflate ? raw_deflate(m.bytes) : m.bytes;
        const uint32_t crc = (uint32_t)crc32(0L, reinterpret_cast<const Bytef*>(m.bytes.data()), (uInt)m.bytes.size());
        const uint32_t offset = (uint32_t)zip.size(), method = m.deflate ? 8 : 0;
        le32(zip, 0x04034b50);
        le16(zip, m.zip64_local ? 45 : 20);
        le16(zip, 0);
        le16(zip, method);
        le16(zip, 0);
        le16(zip, 0x21);
        le32(zip, crc);
        le32(zip, m.zip64_local ? 0xffffffffu : (uint32_t)data.size());
        le32(zip, m.zip64_local ? 0xffffffffu : (uint32_t)m.bytes.size());
        le16(zip, (uint32_t)m.name.size());
        le16(zip, m.zip64_local ? 20 : 0);
        zip += m.name;
        if (m.zip64_local) {
            le16(zip, 1);
            le16(zip, 16);
            le64(zip, m.bytes.size());
            le64(zip, data.size());
        }
        zip += data;
        le32(cd, 0x02014b50);
        le16(cd, 20);
        le16(cd, 20);
        le16(cd, 0);
        le16(cd, method);
        le16(cd, 0);
        le16(cd, 0x21);
        le32(cd, crc);
        le32(cd, (uint32_t)data.size());
        le32(cd, (uint32_t)m.bytes.size());
        le16(cd, (uint32_t)m.name.size());
        for (int i = 0; i < 4; ++i) le16(cd, 0);
        le32(cd, 0);
        le32(cd, offset);
        cd += m.name;
    }
    const uint32_t cd_offset = (uint32_t)zip.size();
    zip += cd;
    le32(zip, 0x06054b50);
    le16(zip, 0);
    le16(zip, 0);
    le16(zip, (uint32_t)members.size());
    le16(zip, (uint32_t)members.size());
    le32(zip, (uint32_t)cd.size());
    le32(zip, cd_offset);
    le16(zip, 0);
    return zip;
}

template <class T>
std::string npy_of(const std::string& descr, const std::vector<size_t>& shape, const std::vector<T>& v) {
    return io::npy_bytes(descr, shape, v.data(), v.size() * sizeof(T));
}

// A set of full tracks: N tracks, T frames, pixel size W x H, query rows at each track's frame 0.
eval::TrackSet tracks(size_t N, int T, int W, int H) {
    eval::TrackSet s;
    s.resize(N, T);
    s.width = W;
    s.height = H;
    for (size_t i = 0; i < N; ++i)
        for (int t = 0; t < T; ++t) {
            s.xy[2 * (i * T + t)] = 10.0f + 3.0f * (float)i + 0.5f * (float)t;
            s.xy[2 * (i * T + t) + 1] = 20.0f + 2.0f * (float)i - 0.25f * (float)t;
        }
    for (size_t i = 0; i < N; ++i) {
        s.queries[3 * i] = 0;
        s.queries[3 * i + 1] = s.xy[2 * (i * T)];
        s.queries[3 * i + 2] = s.xy[2 * (i * T) + 1];
    }
    return s;
}

void set_query(eval::TrackSet& s, size_t i, int t) {
    const size_t k = i * (size_t)s.frames + (size_t)t;
    s.queries[3 * i] = (float)t;
    s.queries[3 * i + 1] = s.xy[2 * k];
    s.queries[3 * i + 2] = s.xy[2 * k + 1];
}

void check_same(const eval::TrackSet& a, const eval::TrackSet& b) {
    CHECK(a.frames == b.frames);
    CHECK(a.width == b.width);
    CHECK(a.height == b.height);
    CHECK(a.queries == b.queries);
    CHECK(a.xy == b.xy);
    CHECK(a.occluded == b.occluded);
}

// Grey texture translating by (dx, dy) pixels per frame: I_t(x, y) = f(x - dx t, y - dy t).
std::vector<uint8_t> textured_grey(int W, int H, double dx, double dy, int t) {
    std::vector<uint8_t> v((size_t)W * H);
    for (int y = 0; y < H; ++y)
        for (int x = 0; x < W; ++x) {
            const double u = x - dx * t, w = y - dy * t;
            const double s = 0.5 + 0.25 * std::sin(u * 0.37) * std::cos(w * 0.29) + 0.2 * std::sin((u + 2 * w) * 0.11);
            v[(size_t)y * W + x] = (uint8_t)std::lround(255 * std::clamp(s, 0.0, 1.0));
        }
    return v;
}

}  // namespace

// --- npz -------------------------------------------------------------------------------------------------

TEST_CASE("npz: round trip of f4, b1 and i4 members, empty and multi-dimensional arrays") {
    auto d = test::scratch_dir("npz-roundtrip");
    const auto path = (d / "a.npz").string();
    std::vector<float> cube(2 * 3 * 4);
    for (size_t i = 0; i < cube.size(); ++i) cube[i] = 0.5f * (float)i - 3.25f;
    std::vector<io::NpzMember> members = {
        {"cube", {2, 3, 4}, cube, "f4"},
        {"flags", {5}, {1, 0, 0, 1, 1}, "b1"},
        {"ints", {3, 2}, {-7, 0, 123456, -2147483520.0f, 5, 1}, "i4"},
        {"empty", {0}, {}, "f4"},
        {"empty2d", {0, 3}, {}, "i4"},
        {"scalar", {}, {2.5f}, "f4"},
    };
    io::write_npz(path, members);
    const std::string bytes = slurp(path);
    CHECK(bytes.compare(0, 4, "PK\x03\x04") == 0);
    const auto r = io::read_npz(path);
    REQUIRE(r.size() == members.size());
    for (const auto& m : members) {
        INFO("member " << m.name);
        REQUIRE(r.count(m.name));
        CHECK(r.at(m.name).shape == m.shape);
        CHECK(r.at(m.name).data == m.data);
    }
    // Each member carries the dtype it was asked for.
    CHECK(bytes.find("'descr': '|b1'") != std::string::npos);
    CHECK(bytes.find("'descr': '<i4'") != std::string::npos);
    CHECK(bytes.find("'shape': (0, 3)") != std::string::npos);
    CHECK(bytes.find("'shape': ()") != std::string::npos);
    // Nothing but the archive is left in the folder; a failed write leaves nothing.
    expect_input_error([&] { io::write_npz((d / "b.npz").string(), {{"x", {2}, {1, 2}, "u8"}}); }, {"b.npz", "'x'", "u8"});
    expect_input_error([&] { io::write_npz((d / "c.npz").string(), {{"x", {3}, {1, 2}, "f4"}}); }, {"c.npz", "'x'"});
    size_t files = 0;
    for (const auto& e : fs::directory_iterator(d)) files += e.path().filename() == "a.npz" ? 1 : 100;
    CHECK(files == 1);
    fs::remove_all(d);
}

TEST_CASE("npz: an archive Python's zipfile accepts (numpy.load reads members through it)") {
    if (std::system("python3 -c 'import zipfile' >/dev/null 2>&1") != 0) {
        MESSAGE("python3 is missing: skipped");
        return;
    }
    auto d = test::scratch_dir("npz-python");
    const auto path = (d / "a.npz").string();
    io::write_npz(path, {{"a", {2, 2}, {1, 2, 3, 4}, "f4"}, {"b", {3}, {1, 0, 1}, "b1"}});
    const std::string script = (d / "check.py").string();
    std::ofstream(script) << "import sys, zipfile\n"
                             "z = zipfile.ZipFile(sys.argv[1])\n"
                             "assert z.testzip() is None\n"
                             "assert z.namelist() == ['a.npy', 'b.npy'], z.namelist()\n"
                             "a = z.read('a.npy'); b = z.read('b.npy')\n"
                             "assert a[:6] == b'\\x93NUMPY' and len(a) == 128 + 16, len(a)\n"
                             "assert b\"'descr': '|b1'\" in b and b[-3:] == b'\\x01\\x00\\x01'\n";
    CHECK(std::system(("python3 " + script + " " + path).c_str()) == 0);
    fs::remove_all(d);
}

TEST_CASE("npz: deflated members, numpy's zip64 local headers and every dtype the npy reader knows") {
    auto d = test::scratch_dir("npz-deflate");
    std::vector<float> big(1000);
    for (size_t i = 0; i < big.size(); ++i) big[i] = (float)(i % 17) * 0.25f;
    const std::vector<RawMember> members = {
        {"big.npy", npy_of("<f4", {10, 100}, big), true, false},
        {"f8.npy", npy_of<double>("<f8", {2}, {1.5, -2.25}), true, true},
        {"f2.npy", npy_of<uint16_t>("<f2", {2}, {0x3c00, 0xc100}), false, true},  // 1.0, -2.5
        {"u1.npy", npy_of<uint8_t>("|u1", {3}, {0, 7, 255}), true, false},
        {"b1.npy", npy_of<uint8_t>("|b1", {2, 1}, {1, 0}), false, false},
        {"u2.npy", npy_of<uint16_t>("<u2", {1}, {65535}), false, false},
        {"i1.npy", npy_of<int8_t>("|i1", {2}, {-128, 127}), false, false},
        {"i2.npy", npy_of<int16_t>("<i2", {1}, {-300}), false, false},
        {"i4.npy", npy_of<int32_t>("<i4", {1}, {-70000}), true, false},
        {"i8.npy", npy_of<int64_t>("<i8", {2}, {-5, 1LL << 40}), false, false},
        {"u4.npy", npy_of<uint32_t>("<u4", {1}, {4000000000u}), false, false},
        {"empty.npy", npy_of<float>("<f4", {0, 2}, {}), true, false},
    };
    const std::string zip = make_zip(members);
    CHECK(zip.size() < 4000 + 100 * members.size());  // the 4000-byte member really is deflated
    spit(d / "a.npz", zip);
    const auto r = io::read_npz((d / "a.npz").string());
    REQUIRE(r.size() == members.size());
    CHECK(r.at("big").shape == std::vector<size_t>{10, 100});
    CHECK(r.at("big").data == big);
    CHECK(r.at("f8").data == std::vector<float>{1.5f, -2.25f});
    CHECK(r.at("f2").data == std::vector<float>{1.0f, -2.5f});
    CHECK(r.at("u1").data == std::vector<float>{0, 7, 255});
    CHECK(r.at("b1").shape == std::vector<size_t>{2, 1});
    CHECK(r.at("b1").data == std::vector<float>{1, 0});
    CHECK(r.at("u2").data == std::vector<float>{65535});
    CHECK(r.at("i1").data == std::vector<float>{-128, 127});
    CHECK(r.at("i2").data == std::vector<float>{-300});
    CHECK(r.at("i4").data == std::vector<float>{-70000});
    CHECK(r.at("i8").data == std::vector<float>{-5, (float)(1LL << 40)});
    CHECK(r.at("u4").data == std::vector<float>{4000000000.0f});
    CHECK(r.at("empty").shape == std::vector<size_t>{0, 2});
    CHECK(r.at("empty").data.empty());
    fs::remove_all(d);
}

TEST_CASE("npz: corrupt and truncated archives give one-line InputErrors naming the file") {
    auto d = test::scratch_dir("npz-corrupt");
    std::vector<float> v(300);
    for (size_t i = 0; i < v.size(); ++i) v[i] = (float)i;
    const std::string stored = (d / "stored.npz").string();
    io::write_npz(stored, {{"a", {300}, v, "f4"}, {"b", {2}, {1, 0}, "b1"}});
    const std::string good = slurp(stored);
    const std::string deflated = make_zip({{"a.npy", npy_of("<f4", {300}, v), true, false}});

    const auto bad = (d / "bad.npz").string();
    // Every truncation of either archive.
    for (const std::string* z : {&good, &deflated})
        for (size_t n = 0; n < z->size(); n += 7) {
            spit(bad, z->substr(0, n));
            INFO("truncated to " << n << " bytes");
            expect_input_error([&] { io::read_npz(bad); }, {"bad.npz"});
        }
    // A flipped byte in stored data: the CRC catches it and names the member.
    std::string flipped = good;
    flipped[200] ^= 0x40;
    spit(bad, flipped);
    expect_input_error([&] { io::read_npz(bad); }, {"bad.npz", "'a.npy'", "CRC"});
    // A damaged deflate stream.
    std::string damaged = deflated;
    for (size_t i = 60; i < 90; ++i) damaged[i] = (char)0xff;
    spit(bad, damaged);
    expect_input_error([&] { io::read_npz(bad); }, {"bad.npz", "'a.npy'"});
    // A member that is not an .npy; not a zip at all; no file.
    spit(bad, make_zip({{"a.npy", "hello, not numpy", false, false}}));
    expect_input_error([&] { io::read_npz(bad); }, {"bad.npz", "'a.npy'", "not a .npy"});
    spit(bad, std::string(100, 'x'));
    expect_input_error([&] { io::read_npz(bad); }, {"bad.npz", "not a zip"});
    expect_input_error([&] { io::read_npz((d / "missing.npz").string()); }, {"missing.npz"});
    fs::remove_all(d);
}

// --- track files -----------------------------------------------------------------------------------------

TEST_CASE("tracks: TrackSet resize and scaled") {
    eval::TrackSet s;
    s.resize(2, 3);
    CHECK(s.size() == 2);
    CHECK(s.frames == 3);
    CHECK(s.xy == std::vector<float>(12, 0.0f));
    CHECK(s.occluded == std::vector<uint8_t>(6, 0));
    s.width = 100;
    s.height = 50;
    s.queries = {1, 49.5f, -0.5f, 0, 0, 24.5f};
    s.xy[0] = -0.5f;
    s.xy[1] = 9.5f;
    const auto r = s.scaled(200, 25);
    CHECK(r.width == 200);
    CHECK(r.height == 25);
    CHECK(r.queries == std::vector<float>{1, 99.5f, -0.5f, 0, 0.5f, 12});
    CHECK(r.xy[0] == -0.5f);
    CHECK(r.xy[1] == 4.5f);
    CHECK(r.xy[2] == 0.5f);
    CHECK(r.xy[3] == -0.25f);
    eval::TrackSet unknown;
    CHECK_THROWS_AS(unknown.scaled(10, 10), InputError);
}

TEST_CASE("tracks: npz round trip in the TAP-Vid layout, query-only sets and bad members") {
    auto d = test::scratch_dir("tracks-npz");
    auto s = tracks(3, 5, 640, 480);
    s.occluded[4] = s.occluded[7] = 1;
    set_query(s, 1, 2);
    const auto path = (d / "t.npz").string();
    eval::write_tracks_npz(path, s);
    check_same(eval::read_tracks_npz(path), s);
    // The members as TAP-Vid names and orders them.
    const auto m = io::read_npz(path);
    CHECK(m.at("query_points").shape == std::vector<size_t>{3, 3});
    CHECK(m.at("query_points").data[3] == 2.0f);
    CHECK(m.at("query_points").data[4] == s.queries[5]);  // y
    CHECK(m.at("query_points").data[5] == s.queries[4]);  // x
    CHECK(m.at("tracks").shape == std::vector<size_t>{3, 5, 2});
    CHECK(m.at("occluded").shape == std::vector<size_t>{3, 5});
    CHECK(m.at("size").data == std::vector<float>{640, 480});
    CHECK(slurp(path).find("'descr': '|b1'") != std::string::npos);

    // A query-only set, size unknown: frames come from the hint.
    eval::TrackSet q;
    q.queries = {0, 1.5f, 2.5f, 3, 4, 5};
    eval::write_tracks_npz(path, q);
    const auto rq = eval::read_tracks_npz(path, 9);
    CHECK(rq.queries == q.queries);
    CHECK(rq.frames == 9);
    CHECK(rq.width == 0);
    CHECK_FALSE(rq.has_tracks());

    const auto bad = (d / "bad.npz").string();
    io::write_npz(bad, {{"query_points", {2, 2}, {0, 1, 2, 3}, "f4"}});
    expect_input_error([&] { eval::read_tracks_npz(bad); }, {"bad.npz", "'query_points'"});
    io::write_npz(bad, {{"query_points", {1, 3}, {0, 1, 2}, "f4"}, {"tracks", {1, 4, 2}, std::vector<float>(8), "f4"},
                        {"occluded", {1, 3}, std::vector<float>(3), "b1"}});
    expect_input_error([&] { eval::read_tracks_npz(bad); }, {"bad.npz", "'occluded'", "[1,4]"});
    io::write_npz(bad, {{"query_points", {1, 3}, {0, 1, 2}, "f4"}, {"tracks", {2, 4, 2}, std::vector<float>(16), "f4"},
                        {"occluded", {2, 4}, std::vector<float>(8), "b1"}});
    expect_input_error([&] { eval::read_tracks_npz(bad); }, {"bad.npz", "'tracks'"});
    io::write_npz(bad, {{"tracks", {1, 4, 2}, std::vector<float>(8), "f4"}});
    expect_input_error([&] { eval::read_tracks_npz(bad); }, {"bad.npz", "'query_points'"});
    fs::remove_all(d);
}

TEST_CASE("tracks: CSV round trips, tolerant parsing and errors naming the line") {
    auto d = test::scratch_dir("tracks-csv");
    auto s = tracks(2, 4, 64, 48);
    s.xy[3] = 1.0f / 3.0f;  // needs every digit to round-trip
    s.occluded[5] = 1;
    const auto tpath = (d / "tracks.csv").string();
    eval::write_tracks_csv(tpath, s);
    const std::string text = slurp(tpath);
    CHECK(text.compare(0, 21, "query,t,x,y,occluded\n") == 0);
    CHECK(std::count(text.begin(), text.end(), '\n') == 1 + 2 * 4);
    eval::TrackSet q = s;
    q.xy.clear();
    q.occluded.clear();
    check_same(eval::read_tracks_csv(tpath, q), s);

    const auto qpath = (d / "q.csv").string();
    eval::write_queries_csv(qpath, s);
    CHECK(eval::read_queries_csv(qpath).queries == s.queries);

    // Spaces, CRLF, a BOM and a trailing blank line are fine.
    spit(qpath, "\xEF\xBB\xBF t , x , y \r\n3, 10.5 ,2\r\n 0,1e1,-0.25\r\n\r\n");
    CHECK(eval::read_queries_csv(qpath).queries == std::vector<float>{3, 10.5f, 2, 0, 10, -0.25f});
    // Malformed rows name the file and the 1-based line.
    spit(qpath, "t,x,y\n1,2,3\n1,2\n");
    expect_input_error([&] { eval::read_queries_csv(qpath); }, {"q.csv:3", "3 fields"});
    spit(qpath, "t,x,y\n1,2,3\n\n1.5,2,3\n");
    expect_input_error([&] { eval::read_queries_csv(qpath); }, {"q.csv:4", "frame"});
    spit(qpath, "t,x,y\n1,abc,3\n");
    expect_input_error([&] { eval::read_queries_csv(qpath); }, {"q.csv:2", "'abc'"});
    spit(qpath, "t,x,y\n1,2,nan\n");
    expect_input_error([&] { eval::read_queries_csv(qpath); }, {"q.csv:2", "y"});
    spit(qpath, "x,y,t\n1,2,3\n");
    expect_input_error([&] { eval::read_queries_csv(qpath); }, {"q.csv:1", "header"});
    spit(qpath, "");
    expect_input_error([&] { eval::read_queries_csv(qpath); }, {"q.csv", "header"});
    expect_input_error([&] { eval::read_queries_csv((d / "none.csv").string()); }, {"none.csv"});
    // Tracks CSV errors: a missing (query, frame), a repeated one, a bad occlusion flag.
    spit(tpath, "query,t,x,y,occluded\n0,0,1,1,0\n0,1,1,1,0\n0,2,1,1,0\n0,3,1,1,0\n1,0,1,1,0\n1,1,1,1,0\n1,2,1,1,0\n");
    expect_input_error([&] { eval::read_tracks_csv(tpath, q); }, {"tracks.csv", "query 1 frame 3"});
    spit(tpath, "query,t,x,y,occluded\n0,0,1,1,0\n0,0,1,1,0\n");
    expect_input_error([&] { eval::read_tracks_csv(tpath, q); }, {"tracks.csv:3", "line 2"});
    spit(tpath, "query,t,x,y,occluded\n0,0,1,1,2\n");
    expect_input_error([&] { eval::read_tracks_csv(tpath, q); }, {"tracks.csv:2", "occluded"});
    spit(tpath, "query,t,x,y,occluded\n2,0,1,1,0\n");
    expect_input_error([&] { eval::read_tracks_csv(tpath, q); }, {"tracks.csv:2", "query"});
    fs::remove_all(d);
}

TEST_CASE("tracks: check_queries names the 0-based query row") {
    eval::TrackSet q;
    q.queries = {0, 0, 0, 9, 99.4f, 49.4f, -0.5f + 0.0f, -0.5f, -0.5f};
    CHECK_THROWS_AS(eval::check_queries(q, 10, 100, 50, "q.csv"), InputError);  // t = -0.5
    q.queries[6] = 0;
    CHECK_NOTHROW(eval::check_queries(q, 10, 100, 50, "q.csv"));
    expect_input_error([&] { eval::check_queries(q, 9, 100, 50, "q.csv"); }, {"q.csv", "query 1", "frame 9"});
    q.queries[4] = 99.5f;
    expect_input_error([&] { eval::check_queries(q, 10, 100, 50, "q.csv"); }, {"q.csv", "query 1", "outside"});
    q.queries[4] = 1;
    q.queries[8] = -0.51f;
    expect_input_error([&] { eval::check_queries(q, 10, 100, 50, "q.csv"); }, {"q.csv", "query 2", "outside"});
}

// --- TAP-Vid ---------------------------------------------------------------------------------------------

TEST_CASE("tapvid metrics: a perfect prediction scores 1 everywhere") {
    auto gt = tracks(3, 6, 512, 256);
    gt.occluded[2] = gt.occluded[9] = 1;
    set_query(gt, 2, 3);
    for (auto mode : {eval::QueryMode::First, eval::QueryMode::Strided}) {
        const auto m = eval::tapvid_metrics(gt, gt, mode);
        CHECK(m.aj == 1.0);
        CHECK(m.delta_avg == 1.0);
        CHECK(m.oa == 1.0);
        CHECK(m.median_error == 0.0);
        CHECK(m.queries == 3);
        for (int j = 0; j < 5; ++j) CHECK(m.jaccard[j] == 1.0);
    }
    CHECK(eval::tapvid_metrics(gt, gt, eval::QueryMode::First).scored == 5 + 5 + 2);
    CHECK(eval::tapvid_metrics(gt, gt, eval::QueryMode::Strided).scored == 3 * 5);
}

TEST_CASE("tapvid metrics: an offset of 3 px at 256x256 is within 4, 8 and 16 px only (x and y rescaled apart)") {
    // 512x128: 6 px in x and 1.5 px in y are both 3 px at 256x256.
    for (int axis = 0; axis < 2; ++axis) {
        auto gt = tracks(2, 4, 512, 128);
        auto pred = gt;
        for (size_t k = 0; k < pred.occluded.size(); ++k) pred.xy[2 * k + axis] += axis == 0 ? 6.0f : 1.5f;
        const auto m = eval::tapvid_metrics(gt, pred, eval::QueryMode::First);
        INFO("axis " << axis);
        CHECK(m.within[0] == 0.0);
        CHECK(m.within[1] == 0.0);
        CHECK(m.within[2] == 1.0);
        CHECK(m.within[3] == 1.0);
        CHECK(m.within[4] == 1.0);
        CHECK(m.delta_avg == doctest::Approx(0.6).epsilon(1e-12));
        CHECK(m.aj == doctest::Approx(0.6).epsilon(1e-12));  // jaccard 0 below 3 px: TP 0, FP = every point
        CHECK(m.jaccard[0] == 0.0);
        CHECK(m.jaccard[2] == 1.0);
        CHECK(m.oa == 1.0);
        CHECK(m.median_error == doctest::Approx(axis == 0 ? 6.0 : 1.5));
    }
    // Exactly on a threshold is not within it (tapnet: squared distance < threshold squared).
    auto gt = tracks(1, 3, 512, 256);
    auto pred = gt;
    for (size_t k = 0; k < 3; ++k) pred.xy[2 * k] += 8.0f;  // 4 px at 256x256
    const auto m = eval::tapvid_metrics(gt, pred, eval::QueryMode::First);
    CHECK(m.within[2] == 0.0);
    CHECK(m.within[3] == 1.0);
}

TEST_CASE("tapvid metrics: a hand-computed mix of misses, false positives and occlusion errors") {
    // One track of 5 frames at 256x256, query at frame 0, visible throughout except frame 4.
    auto gt = tracks(1, 5, 256, 256);
    gt.occluded[4] = 1;
    auto pred = gt;
    pred.xy[2 * 2] += 1.5f;   // frame 2: 1.5 px off (within 2, 4, 8, 16 only)
    pred.occluded[3] = 1;     // frame 3: exact but predicted occluded
    pred.occluded[4] = 0;     // frame 4: predicted visible where the ground truth is occluded
    const auto m = eval::tapvid_metrics(gt, pred, eval::QueryMode::First);
    CHECK(m.scored == 4);
    CHECK(m.oa == 0.5);
    CHECK(m.within[0] == doctest::Approx(2.0 / 3.0));  // frames 1 and 3 (occlusion prediction ignored)
    for (int j = 1; j < 5; ++j) CHECK(m.within[j] == 1.0);
    CHECK(m.jaccard[0] == doctest::Approx(1.0 / 5.0));  // TP {1}; FP {2, 4}; gt visible {1, 2, 3}
    for (int j = 1; j < 5; ++j) CHECK(m.jaccard[j] == doctest::Approx(2.0 / 4.0));  // TP {1, 2}; FP {4}
    CHECK(m.aj == doctest::Approx(0.44));
    CHECK(m.delta_avg == doctest::Approx(14.0 / 15.0));
    CHECK(m.median_error == doctest::Approx(0.0));  // errors {0, 1.5, 0}
}

TEST_CASE("tapvid metrics: all predicted occluded gives AJ 0") {
    auto gt = tracks(2, 5, 320, 240);
    gt.occluded[3] = 1;
    auto pred = gt;
    std::fill(pred.occluded.begin(), pred.occluded.end(), 1);
    const auto m = eval::tapvid_metrics(gt, pred, eval::QueryMode::First);
    CHECK(m.aj == 0.0);
    CHECK(m.delta_avg == 1.0);  // positions are still exact
    CHECK(m.oa == doctest::Approx(1.0 / 8.0));
}

TEST_CASE("tapvid metrics: 'first' scores frames after the query, 'strided' every frame but the query") {
    auto gt = tracks(1, 5, 256, 256);
    set_query(gt, 0, 2);
    auto pred = gt;
    pred.occluded[0] = 1;    // frame 0: predicted occluded (gt visible), position exact
    pred.xy[2 * 1] += 20;    // frame 1: visible, 20 px off
    pred.xy[2 * 2] += 50;    // the query frame itself: never scored
    pred.occluded[2] = 1;
    const auto first = eval::tapvid_metrics(gt, pred, eval::QueryMode::First);
    CHECK(first.scored == 2);
    CHECK(first.aj == 1.0);
    CHECK(first.oa == 1.0);
    const auto strided = eval::tapvid_metrics(gt, pred, eval::QueryMode::Strided);
    CHECK(strided.scored == 4);
    CHECK(strided.oa == 0.75);
    CHECK(strided.delta_avg == 0.75);
    CHECK(strided.aj == doctest::Approx(0.4));  // TP {3, 4}; FP {1}; gt visible {0, 1, 3, 4}
    // Mismatched sets are refused.
    auto other = pred;
    other.queries[1] += 1;
    expect_input_error([&] { eval::tapvid_metrics(gt, other, eval::QueryMode::First); }, {"query 0"});
    other = pred;
    other.width = 128;
    CHECK_THROWS_AS(eval::tapvid_metrics(gt, other, eval::QueryMode::First), InputError);
}

TEST_CASE("tapvid_queries: first visible frame per track, or every 5th frame where visible") {
    auto gt = tracks(3, 11, 100, 100);
    for (int t = 0; t < 2; ++t) gt.occluded[0 * 11 + t] = 1;   // track 0 visible from frame 2
    for (int t = 0; t < 11; ++t) gt.occluded[1 * 11 + t] = 1;  // track 1 never visible
    gt.occluded[2 * 11 + 5] = 1;                               // track 2 hidden at frame 5
    const auto first = eval::tapvid_queries(gt, eval::QueryMode::First);
    REQUIRE(first.size() == 2);
    CHECK(first.frames == 11);
    CHECK(first.width == 100);
    CHECK(first.queries == std::vector<float>{2, gt.xy[2 * 2], gt.xy[2 * 2 + 1], 0, gt.xy[2 * 22], gt.xy[2 * 22 + 1]});
    CHECK(std::equal(first.xy.begin(), first.xy.begin() + 22, gt.xy.begin()));
    CHECK(std::equal(first.xy.begin() + 22, first.xy.end(), gt.xy.begin() + 44));
    CHECK(std::equal(first.occluded.begin() + 11, first.occluded.end(), gt.occluded.begin() + 22));

    const auto strided = eval::tapvid_queries(gt, eval::QueryMode::Strided);
    REQUIRE(strided.size() == 4);  // frame 0: track 2; frame 5: track 0; frame 10: tracks 0 and 2
    const std::vector<std::pair<int, int>> rows = {{0, 2}, {5, 0}, {10, 0}, {10, 2}};
    for (size_t r = 0; r < rows.size(); ++r) {
        const auto [t, track] = rows[r];
        INFO("row " << r);
        const size_t k = (size_t)track * 11 + (size_t)t;
        CHECK(strided.queries[3 * r] == (float)t);
        CHECK(strided.queries[3 * r + 1] == gt.xy[2 * k]);
        CHECK(strided.queries[3 * r + 2] == gt.xy[2 * k + 1]);
        CHECK(std::equal(strided.xy.begin() + (std::ptrdiff_t)(22 * r), strided.xy.begin() + (std::ptrdiff_t)(22 * (r + 1)),
                         gt.xy.begin() + 22 * track));
        CHECK(std::equal(strided.occluded.begin() + (std::ptrdiff_t)(11 * r), strided.occluded.begin() + (std::ptrdiff_t)(11 * (r + 1)),
                         gt.occluded.begin() + 11 * track));
    }
    CHECK(eval::tapvid_queries(gt, eval::QueryMode::Strided, 10).size() == 3);
    // Perfect predictions of the sampled queries score 1.
    CHECK(eval::tapvid_metrics(strided, strided, eval::QueryMode::Strided).aj == 1.0);
}

TEST_CASE("mask adherence: later visible positions inside the query's object") {
    const int W = 4, H = 3, T = 3;
    // Object 1 on columns 0-1, object 2 on columns 2-3; frame 2 has object 1 shrunk to column 0.
    std::vector<std::vector<uint8_t>> masks(T, std::vector<uint8_t>((size_t)W * H));
    for (int t = 0; t < T; ++t)
        for (int y = 0; y < H; ++y)
            for (int x = 0; x < W; ++x) masks[t][(size_t)y * W + x] = x < 2 ? (t == 2 && x == 1 ? 0 : 1) : 2;
    masks[0][0] = 0;  // one background pixel in frame 0
    eval::TrackSet p;
    p.resize(3, T);
    p.width = W;
    p.height = H;
    auto put = [&](size_t i, int t, float x, float y, bool occ = false) {
        p.xy[2 * (i * T + t)] = x;
        p.xy[2 * (i * T + t) + 1] = y;
        p.occluded[i * T + t] = occ;
    };
    // Query 0 at frame 0 in object 1: frame 1 still in object 1 (x 1.4 rounds to pixel 1), frame 2 at
    // pixel 1, now background: 1 of 2.
    p.queries = {0, 1.4f, 1.0f, 0, 0.0f, 0.0f, 1, 2.6f, 2.0f};
    put(0, 0, 1.4f, 1.0f);
    put(0, 1, 1.4f, 1.0f);
    put(0, 2, 1.2f, 2.0f);
    // Query 1 on frame 0's background pixel: ignored.
    put(1, 1, 3.0f, 0.0f);
    put(1, 2, 3.0f, 0.0f);
    // Query 2 at frame 1 in object 2: frame 0 (before the query) would be outside; frame 2 occluded.
    put(2, 0, 0.0f, 0.0f);
    put(2, 2, 0.0f, 0.0f, true);
    CHECK(eval::mask_adherence(p, masks, W, H) == 0.5);
    // Query 2's frame 2 made visible, outside the image: 1 of 3.
    put(2, 2, 4.6f, 0.0f);
    CHECK(eval::mask_adherence(p, masks, W, H) == doctest::Approx(1.0 / 3.0));
    // No query inside an object.
    for (auto& m : masks) std::fill(m.begin(), m.end(), 0);
    CHECK(eval::mask_adherence(p, masks, W, H) == -1.0);
    masks.pop_back();
    CHECK_THROWS_AS(eval::mask_adherence(p, masks, W, H), InputError);
}

TEST_CASE("lk_track: a translating texture is tracked forward and backward, points leaving the frame are occluded") {
    const int W = 96, H = 80, T = 8, tq = 3;
    const double dx = 1.5, dy = 0.5;
    std::vector<std::vector<uint8_t>> frames;
    for (int t = 0; t < T; ++t) frames.push_back(textured_grey(W, H, dx, dy, t));
    eval::TrackSet q;
    for (int gy = 0; gy < 4; ++gy)
        for (int gx = 0; gx < 4; ++gx) q.queries.insert(q.queries.end(), {(float)tq, 28.0f + 12 * gx + 0.3f, 22.0f + 10 * gy});
    q.queries.insert(q.queries.end(), {(float)tq, W - 2.5f, 40.0f});  // moves right: out of the image by frame 5
    const auto r = eval::lk_track(frames, W, H, q);
    REQUIRE(r.frames == T);
    REQUIRE(r.size() == 17);
    CHECK(r.width == W);
    CHECK(r.height == H);
    std::vector<double> err;
    size_t lost = 0;
    for (size_t i = 0; i < 16; ++i)
        for (int t = 0; t < T; ++t) {
            const size_t k = i * T + (size_t)t;
            const double ex = q.queries[3 * i + 1] + dx * (t - tq), ey = q.queries[3 * i + 2] + dy * (t - tq);
            lost += r.occluded[k];
            err.push_back(std::hypot(r.xy[2 * k] - ex, r.xy[2 * k + 1] - ey));
        }
    std::nth_element(err.begin(), err.begin() + (std::ptrdiff_t)(err.size() / 2), err.end());
    CHECK(err[err.size() / 2] < 0.5);
    CHECK(lost == 0);
    // The query frame is the query itself; the leaving point is visible there and occluded once outside.
    CHECK(r.xy[2 * (16 * T + tq)] == q.queries[3 * 16 + 1]);
    CHECK(r.occluded[16 * T + tq] == 0);
    CHECK(r.occluded[16 * T + tq - 1] == 0);
    for (int t = 5; t < T; ++t) CHECK(r.occluded[16 * T + (size_t)t] == 1);
    // A forward-backward threshold no round trip meets: every point is lost after its query frame and held
    // there.
    const auto strict = eval::lk_track(frames, W, H, q, -1.0);
    for (size_t i = 0; i < strict.size(); ++i)
        for (int t = 0; t < T; ++t) {
            const size_t k = i * T + (size_t)t;
            CHECK(strict.occluded[k] == (t == tq ? 0 : 1));
            CHECK(strict.xy[2 * k] == q.queries[3 * i + 1]);
            CHECK(strict.xy[2 * k + 1] == q.queries[3 * i + 2]);
        }
    // A query outside the image is refused, naming its row.
    q.queries[3 * 16 + 1] = W;
    expect_input_error([&] { eval::lk_track(frames, W, H, q); }, {"query 16"});
}
