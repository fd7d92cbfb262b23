// Owns: what the libFuzzer targets of tests/fuzz share: the bundle format that turns one fuzz input into a
// folder of files (a manifest plus named sections), the per-process scratch folder it is written into, the
// rule that a reader may only fail with vgr::InputError, and the invariant check that stops the fuzzer.
//
// A bundle is the manifest's bytes, then any number of sections, each "\n#@ NAME\n" followed by the file's
// bytes up to the next "\n#@ " or the end. NAME is a relative path of [A-Za-z0-9_.-] parts joined by '/'
// (no "..", at most 3 parts, 80 characters); a section with another name is dropped. tests/fuzz/corpus
// holds bundles written by fuzz_make_corpus from the library's own writers.
#pragma once

#include <cstdint>
#include <cstdio>
#include <cstdlib>
#include <exception>
#include <filesystem>
#include <fstream>
#include <string>
#include <string_view>
#include <unistd.h>
#include <utility>
#include <vector>

#include "host/errors.hpp"

namespace vgr::fuzz {

namespace fs = std::filesystem;

inline constexpr std::string_view kSection = "\n#@ ";

struct Bundle {
    std::string manifest;
    std::vector<std::pair<std::string, std::string>> files;  // name, bytes
};

inline bool safe_name(const std::string& name) {
    if (name.empty() || name.size() > 80 || name.front() == '/' || name.back() == '/') return false;
    int parts = 1;
    std::string part;
    for (size_t i = 0; i <= name.size(); ++i) {
        if (i == name.size() || name[i] == '/') {
            if (part.empty() || part == "." || part == "..") return false;
            part.clear();
            ++parts;
            continue;
        }
        const char c = name[i];
        if (!((c >= 'a' && c <= 'z') || (c >= 'A' && c <= 'Z') || (c >= '0' && c <= '9') || c == '_' || c == '.' ||
              c == '-'))
            return false;
        part += c;
    }
    return parts - 1 <= 3;
}

inline Bundle split_bundle(const uint8_t* data, size_t size) {
    const std::string_view all(reinterpret_cast<const char*>(data), size);
    Bundle b;
    size_t at = all.find(kSection);
    b.manifest = std::string(all.substr(0, at));
    while (at != std::string_view::npos) {
        const size_t name_from = at + kSection.size();
        const size_t eol = all.find('\n', name_from);
        if (eol == std::string_view::npos) break;
        const size_t next = all.find(kSection, eol);  // the bytes may begin with the '\n' of a section mark
        const std::string name(all.substr(name_from, eol - name_from));
        const size_t body_from = eol + 1;
        const size_t body_to = next == std::string_view::npos ? all.size() : std::max(next, body_from);
        if (safe_name(name)) b.files.emplace_back(name, std::string(all.substr(body_from, body_to - body_from)));
        at = next;
    }
    return b;
}

inline std::string join_bundle(const Bundle& b) {
    std::string out = b.manifest;
    for (const auto& [name, bytes] : b.files) out += std::string(kSection) + name + "\n" + bytes;
    return out;
}

// The scratch folder of this process: $VGR_FUZZ_TMP (else the temporary folder) / vgr-fuzz-PID, removed
// at exit. Never destroyed itself, so that the exit handler may still use it.
inline const fs::path& scratch_path() {
    static const fs::path* dir = [] {
        const char* base = std::getenv("VGR_FUZZ_TMP");
        auto* d = new fs::path(fs::path(base && *base ? base : fs::temp_directory_path().string()) /
                               ("vgr-fuzz-" + std::to_string(::getpid())));
        std::atexit([] {
            std::error_code ec;
            fs::remove_all(scratch_path(), ec);
        });
        return d;
    }();
    return *dir;
}

// The scratch folder, emptied.
inline const fs::path& scratch() {
    const fs::path& dir = scratch_path();
    std::error_code ec;
    fs::remove_all(dir, ec);
    fs::create_directories(dir);
    return dir;
}

inline void put_file(const fs::path& path, const std::string& bytes) {
    if (path.has_parent_path()) fs::create_directories(path.parent_path());
    std::ofstream out(path, std::ios::binary | std::ios::trunc);
    out.write(bytes.data(), (std::streamsize)bytes.size());
    if (!out) {
        std::fprintf(stderr, "fuzz: cannot write %s\n", path.c_str());
        std::abort();
    }
}

// Writes the bundle's manifest as `manifest_name` and its sections into `dir`. A section that names a folder
// already written as a file (or the reverse) is dropped.
inline void write_bundle(const Bundle& b, const fs::path& dir, const std::string& manifest_name) {
    put_file(dir / manifest_name, b.manifest);
    for (const auto& [name, bytes] : b.files) {
        std::error_code ec;
        const fs::path p = dir / name;
        if (p == dir / manifest_name) continue;
        bool blocked = fs::is_directory(p, ec);
        for (fs::path q = p.parent_path(); !blocked && q != dir && q.has_relative_path(); q = q.parent_path())
            blocked = fs::is_regular_file(q, ec);
        if (!blocked) put_file(p, bytes);
    }
}

// A reader's result that breaks what its callers rely on: a finding, like a crash.
[[noreturn]] inline void broken(const std::string& what) {
    std::fprintf(stderr, "fuzz: invariant broken: %s\n", what.c_str());
    std::abort();
}
#define VGR_FUZZ_REQUIRE(cond, what)                                   \
    do {                                                               \
        if (!(cond)) ::vgr::fuzz::broken(std::string(#cond) + ": " + (what)); \
    } while (0)

// Runs a reader: returns normally when it succeeds or throws InputError (bad input is refused with one
// line); any other exception is a finding and aborts, naming it. An InputError must say something.
// VGR_FUZZ_VERBOSE=1 prints every refusal (to check what a seed reaches).
template <class F>
bool refuses_cleanly(F&& f) {
    try {
        f();
        return true;
    } catch (const vgr::InputError& e) {
        if (std::string(e.what()).empty()) broken("an InputError without a message");
        static const bool verbose = std::getenv("VGR_FUZZ_VERBOSE") != nullptr;
        if (verbose) std::fprintf(stderr, "fuzz: refused: %s\n", e.what());
        return false;
    } catch (const std::exception& e) {
        std::fprintf(stderr, "fuzz: a reader threw something other than InputError: %s\n", e.what());
        std::abort();
    } catch (...) {
        std::fprintf(stderr, "fuzz: a reader threw a non-std exception\n");
        std::abort();
    }
}

}  // namespace vgr::fuzz
