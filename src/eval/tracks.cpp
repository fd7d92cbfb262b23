// Owns: the TrackSet helpers and the track files of tracks.hpp — TAP-Vid style .npz through io/npz, the
// queries CSV and the tracks CSV (parsing with line-numbered errors, writing through a temporary file).
#include "eval/tracks.hpp"

#include <charconv>
#include <cmath>
#include <cstdio>
#include <filesystem>
#include <fstream>
#include <sstream>
#include <unistd.h>

#include "host/errors.hpp"
#include "io/atomic_file.hpp"
#include "io/npz.hpp"

namespace vgr::eval {
namespace {

// The farthest a track position may lie from the image (pixels): beyond it a file is broken, and rescaling
// could overflow.
constexpr float kMaxTrackPixels = 1e6f;

std::string shape_str(const std::vector<size_t>& s) {
    std::string r = "[";
    for (size_t i = 0; i < s.size(); ++i) r += (i ? "," : "") + std::to_string(s[i]);
    return r + "]";
}

std::string trim(const std::string& s) {
    const auto a = s.find_first_not_of(" \t\r\n");
    if (a == std::string::npos) return "";
    const auto b = s.find_last_not_of(" \t\r\n");
    return s.substr(a, b - a + 1);
}

// A line of a file for a message: at most 60 characters, bytes that are not printable ASCII as '?'.
std::string printable(std::string s) {
    if (s.size() > 60) s = s.substr(0, 57) + "...";
    for (char& c : s)
        if ((unsigned char)c < 32 || (unsigned char)c > 126) c = '?';
    return s;
}

std::vector<std::string> split_fields(const std::string& line) {
    std::vector<std::string> out;
    std::string cur;
    std::stringstream ss(line);
    while (std::getline(ss, cur, ',')) out.push_back(trim(cur));
    if (!line.empty() && line.back() == ',') out.push_back("");
    return out;
}

// A finite number filling the whole field, or false.
bool parse_number(const std::string& f, double& v) {
    if (f.empty()) return false;
    char* end = nullptr;
    v = std::strtod(f.c_str(), &end);
    return end == f.c_str() + f.size() && std::isfinite(v);
}

std::string fmt(float v) {
    char buf[32];
    const auto r = std::to_chars(buf, buf + sizeof buf, v);
    return std::string(buf, r.ptr);
}

// Reads a CSV file as lines with their 1-based numbers, skipping blank ones (a trailing newline, CRLF and a
// UTF-8 byte-order mark are tolerated).
std::vector<std::pair<size_t, std::string>> csv_lines(const std::string& path) {
    std::ifstream in(path, std::ios::binary);
    if (!in) throw InputError("cannot open " + path);
    std::vector<std::pair<size_t, std::string>> out;
    std::string line;
    size_t no = 0;
    while (std::getline(in, line)) {
        ++no;
        if (no == 1 && line.compare(0, 3, "\xEF\xBB\xBF") == 0) line.erase(0, 3);
        if (trim(line).empty()) continue;
        out.emplace_back(no, line);
    }
    if (in.bad()) throw InputError("cannot read " + path);
    return out;
}

void expect_header(const std::vector<std::pair<size_t, std::string>>& lines, const std::vector<std::string>& want,
                   const std::string& path) {
    std::string joined;
    for (size_t i = 0; i < want.size(); ++i) joined += (i ? "," : "") + want[i];
    if (lines.empty()) throw InputError(path + ": empty file, expected the header '" + joined + "'");
    auto f = split_fields(lines[0].second);
    for (auto& s : f)
        for (auto& c : s) c = (char)std::tolower((unsigned char)c);
    if (f != want)
        throw InputError(path + ":" + std::to_string(lines[0].first) + ": expected the header '" + joined + "', found '" +
                         printable(trim(lines[0].second)) + "'");
}

void write_text(const std::string& path, const std::string& text) { io::write_file_atomic(path, text); }

void check_consistent(const TrackSet& s, const std::string& what) {
    if (s.queries.size() % 3) throw InputError(what + ": queries are not [N,3]");
    if (s.has_tracks() && (s.frames <= 0 || s.xy.size() != s.size() * (size_t)s.frames * 2 ||
                           s.occluded.size() != s.size() * (size_t)s.frames))
        throw InputError(what + ": tracks are not [N,T,2] with occlusion [N,T] for N = " + std::to_string(s.size()) +
                         ", T = " + std::to_string(s.frames));
}

}  // namespace

void TrackSet::resize(size_t n, int T) {
    frames = T;
    queries.assign(n * 3, 0.0f);
    xy.assign(n * (size_t)std::max(T, 0) * 2, 0.0f);
    occluded.assign(n * (size_t)std::max(T, 0), 0);
}

TrackSet TrackSet::scaled(int w2, int h2) const {
    if (width <= 0 || height <= 0) throw InputError("cannot rescale tracks whose pixel size is unknown");
    if (w2 <= 0 || h2 <= 0) throw InputError("cannot rescale tracks to " + std::to_string(w2) + "x" + std::to_string(h2));
    TrackSet r = *this;
    r.width = w2;
    r.height = h2;
    const double sx = (double)w2 / width, sy = (double)h2 / height;
    for (size_t i = 0; i < size(); ++i) {
        r.queries[3 * i + 1] = (float)((queries[3 * i + 1] + 0.5) * sx - 0.5);
        r.queries[3 * i + 2] = (float)((queries[3 * i + 2] + 0.5) * sy - 0.5);
    }
    for (size_t i = 0; i + 1 < xy.size(); i += 2) {
        r.xy[i] = (float)((xy[i] + 0.5) * sx - 0.5);
        r.xy[i + 1] = (float)((xy[i + 1] + 0.5) * sy - 0.5);
    }
    for (float v : r.xy)
        if (!std::isfinite(v)) throw InputError("tracks rescaled to " + std::to_string(w2) + "x" + std::to_string(h2) + " overflow");
    for (float v : r.queries)
        if (!std::isfinite(v)) throw InputError("queries rescaled to " + std::to_string(w2) + "x" + std::to_string(h2) + " overflow");
    return r;
}

TrackSet read_tracks_npz(const std::string& path, int frames_hint) {
    const auto m = io::read_npz(path);
    auto member = [&](const char* name) -> const io::NpyArray* {
        auto it = m.find(name);
        return it == m.end() ? nullptr : &it->second;
    };
    auto bad = [&](const char* name, const io::NpyArray& a, const std::string& want) {
        return InputError(path + ": member '" + name + "' has shape " + shape_str(a.shape) + ", expected " + want);
    };
    const io::NpyArray* q = member("query_points");
    if (!q) throw InputError(path + ": no member 'query_points'");
    if (q->shape.size() != 2 || q->shape[1] != 3) throw bad("query_points", *q, "[N,3] (t, y, x)");
    const size_t N = q->shape[0];
    TrackSet s;
    s.queries.resize(N * 3);
    for (size_t i = 0; i < N; ++i) {
        const float t = q->data[3 * i], y = q->data[3 * i + 1], x = q->data[3 * i + 2];
        if (!std::isfinite(t) || !std::isfinite(x) || !std::isfinite(y) || t != std::round(t) || t < 0 || t > 1e9 ||
            std::abs(x) > kMaxTrackPixels || std::abs(y) > kMaxTrackPixels)
            throw InputError(path + ": member 'query_points' row " + std::to_string(i) +
                             " is not (integer t >= 0, finite y, x within 1e6 px)");
        s.queries[3 * i] = t;
        s.queries[3 * i + 1] = x;
        s.queries[3 * i + 2] = y;
    }
    if (const io::NpyArray* sz = member("size")) {
        if (sz->shape.size() != 1 || sz->shape[0] != 2) throw bad("size", *sz, "[2] (width, height)");
        const float w = sz->data[0], h = sz->data[1];
        if (!(w >= 1 && h >= 1 && w < 1e6f && h < 1e6f) || w != std::round(w) || h != std::round(h))
            throw InputError(path + ": member 'size' is not a positive integer width, height");
        s.width = (int)w;
        s.height = (int)h;
    }
    const io::NpyArray* tr = member("tracks");
    const io::NpyArray* oc = member("occluded");
    if (!tr && !oc) {
        s.frames = frames_hint;
        return s;
    }
    if (!tr) throw InputError(path + ": member 'occluded' without 'tracks'");
    if (!oc) throw InputError(path + ": member 'tracks' without 'occluded'");
    if (tr->shape.size() != 3 || tr->shape[0] != N || tr->shape[2] != 2 || tr->shape[1] == 0 || tr->shape[1] > 1000000)
        throw bad("tracks", *tr, "[" + std::to_string(N) + ",T,2] (x, y)");
    const size_t T = tr->shape[1];
    if (oc->shape != std::vector<size_t>{N, T}) throw bad("occluded", *oc, "[" + std::to_string(N) + "," + std::to_string(T) + "]");
    for (float v : tr->data)
        if (!std::isfinite(v)) throw InputError(path + ": member 'tracks' holds NaN or Inf");
    for (float v : tr->data)
        if (std::abs(v) > kMaxTrackPixels) throw InputError(path + ": member 'tracks' holds a position beyond 1e6 px");
    for (size_t i = 0; i < N; ++i)
        if (s.queries[3 * i] >= (float)T)
            throw InputError(path + ": member 'query_points' row " + std::to_string(i) + " is at frame " + fmt(s.queries[3 * i]) +
                             ", outside the " + std::to_string(T) + " frames of 'tracks'");
    s.frames = (int)T;
    s.xy = tr->data;
    s.occluded.resize(N * T);
    for (size_t i = 0; i < N * T; ++i) s.occluded[i] = oc->data[i] != 0.0f;
    return s;
}

void write_tracks_npz(const std::string& path, const TrackSet& s) {
    check_consistent(s, "cannot write " + path);
    const size_t N = s.size();
    std::vector<io::NpzMember> members;
    io::NpzMember q{"query_points", {N, 3}, std::vector<float>(N * 3), "f4"};
    for (size_t i = 0; i < N; ++i) {
        q.data[3 * i] = s.queries[3 * i];
        q.data[3 * i + 1] = s.queries[3 * i + 2];
        q.data[3 * i + 2] = s.queries[3 * i + 1];
    }
    members.push_back(std::move(q));
    if (s.has_tracks()) {
        const size_t T = (size_t)s.frames;
        members.push_back({"tracks", {N, T, 2}, s.xy, "f4"});
        members.push_back({"occluded", {N, T}, std::vector<float>(s.occluded.begin(), s.occluded.end()), "b1"});
    }
    if (s.width > 0 && s.height > 0) members.push_back({"size", {2}, {(float)s.width, (float)s.height}, "i4"});
    io::write_npz(path, members);
}

TrackSet read_queries_csv(const std::string& path) {
    const auto lines = csv_lines(path);
    expect_header(lines, {"t", "x", "y"}, path);
    TrackSet s;
    for (size_t i = 1; i < lines.size(); ++i) {
        const auto& [no, line] = lines[i];
        const std::string where = path + ":" + std::to_string(no);
        const auto f = split_fields(line);
        if (f.size() != 3) throw InputError(where + ": expected 3 fields t,x,y, found " + std::to_string(f.size()));
        double t, x, y;
        if (!parse_number(f[0], t) || t != std::round(t) || t < 0 || t > 1e9)
            throw InputError(where + ": t '" + f[0] + "' is not a frame index");
        if (!parse_number(f[1], x)) throw InputError(where + ": x '" + f[1] + "' is not a finite number");
        if (!parse_number(f[2], y)) throw InputError(where + ": y '" + f[2] + "' is not a finite number");
        s.queries.insert(s.queries.end(), {(float)t, (float)x, (float)y});
    }
    return s;
}

void write_queries_csv(const std::string& path, const TrackSet& s) {
    check_consistent(s, "cannot write " + path);
    std::string text = "t,x,y\n";
    for (size_t i = 0; i < s.size(); ++i)
        text += fmt(s.queries[3 * i]) + "," + fmt(s.queries[3 * i + 1]) + "," + fmt(s.queries[3 * i + 2]) + "\n";
    write_text(path, text);
}

void write_tracks_csv(const std::string& path, const TrackSet& s) {
    check_consistent(s, "cannot write " + path);
    if (!s.has_tracks()) throw InputError("cannot write " + path + ": the set has no tracks");
    const size_t T = (size_t)s.frames;
    std::string text = "query,t,x,y,occluded\n";
    for (size_t i = 0; i < s.size(); ++i)
        for (size_t t = 0; t < T; ++t) {
            const size_t k = i * T + t;
            text += std::to_string(i) + "," + std::to_string(t) + "," + fmt(s.xy[2 * k]) + "," + fmt(s.xy[2 * k + 1]) + "," +
                    (s.occluded[k] ? "1" : "0") + "\n";
        }
    write_text(path, text);
}

TrackSet read_tracks_csv(const std::string& path, const TrackSet& queries) {
    check_consistent(queries, path);
    const auto lines = csv_lines(path);
    expect_header(lines, {"query", "t", "x", "y", "occluded"}, path);
    const size_t N = queries.size();
    struct Row {
        size_t q, t;
        float x, y;
        uint8_t occ;
        size_t line;
    };
    std::vector<Row> rows;
    size_t T = queries.frames > 0 ? (size_t)queries.frames : 0;
    for (size_t i = 1; i < lines.size(); ++i) {
        const auto& [no, line] = lines[i];
        const std::string where = path + ":" + std::to_string(no);
        const auto f = split_fields(line);
        if (f.size() != 5) throw InputError(where + ": expected 5 fields query,t,x,y,occluded, found " + std::to_string(f.size()));
        double q, t, x, y, o;
        if (!parse_number(f[0], q) || q != std::round(q) || q < 0 || q >= (double)N)
            throw InputError(where + ": query '" + f[0] + "' is not a query row in [0, " + std::to_string(N) + ")");
        if (!parse_number(f[1], t) || t != std::round(t) || t < 0 || (queries.frames > 0 && t >= queries.frames) || t > 1e6)
            throw InputError(where + ": t '" + f[1] + "' is not a frame index" +
                             (queries.frames > 0 ? " in [0, " + std::to_string(queries.frames) + ")" : ""));
        if (!parse_number(f[2], x)) throw InputError(where + ": x '" + f[2] + "' is not a finite number");
        if (!parse_number(f[3], y)) throw InputError(where + ": y '" + f[3] + "' is not a finite number");
        if (!parse_number(f[4], o) || (o != 0 && o != 1)) throw InputError(where + ": occluded '" + f[4] + "' is not 0 or 1");
        rows.push_back({(size_t)q, (size_t)t, (float)x, (float)y, (uint8_t)(o != 0), no});
        if (queries.frames <= 0) T = std::max(T, (size_t)t + 1);
    }
    TrackSet s = queries;
    s.resize(N, (int)T);
    s.queries = queries.queries;
    std::vector<size_t> seen(N * T, 0);
    for (const Row& r : rows) {
        const size_t k = r.q * T + r.t;
        if (seen[k])
            throw InputError(path + ":" + std::to_string(r.line) + ": query " + std::to_string(r.q) + " frame " + std::to_string(r.t) +
                             " already given on line " + std::to_string(seen[k]));
        seen[k] = r.line;
        s.xy[2 * k] = r.x;
        s.xy[2 * k + 1] = r.y;
        s.occluded[k] = r.occ;
    }
    for (size_t k = 0; k < N * T; ++k)
        if (!seen[k])
            throw InputError(path + ": no row for query " + std::to_string(k / T) + " frame " + std::to_string(k % T));
    return s;
}

void check_queries(const TrackSet& q, int T, int W, int H, const std::string& source) {
    if (q.queries.size() % 3) throw InputError(source + ": queries are not [N,3]");
    for (size_t i = 0; i < q.size(); ++i) {
        const float t = q.queries[3 * i], x = q.queries[3 * i + 1], y = q.queries[3 * i + 2];
        const std::string row = source + ": query " + std::to_string(i);
        if (!(t >= 0 && t < T) || t != std::round(t))
            throw InputError(row + ": frame " + fmt(t) + " is outside [0, " + std::to_string(T) + ")");
        if (!(x >= -0.5f && x < W - 0.5f && y >= -0.5f && y < H - 0.5f))
            throw InputError(row + ": point (" + fmt(x) + ", " + fmt(y) + ") is outside the " + std::to_string(W) + "x" +
                             std::to_string(H) + " image");
    }
}

}  // namespace vgr::eval
