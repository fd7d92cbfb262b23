// Owns: the implementation of atomic_file.hpp.
#include "io/atomic_file.hpp"

#include <cerrno>
#include <cstring>
#include <fcntl.h>
#include <filesystem>
#include <fstream>
#include <iterator>
#include <unistd.h>

#include "host/errors.hpp"

namespace vgr::io {
namespace {

// Writes all of `bytes` to a new file `path` (0644), fsync'ed when `durable`; false on any failure.
bool write_all(const std::string& path, const std::string& bytes, bool durable) {
    const int fd = ::open(path.c_str(), O_WRONLY | O_CREAT | O_TRUNC | O_CLOEXEC, 0644);
    if (fd < 0) return false;
    size_t done = 0;
    bool ok = true;
    while (ok && done < bytes.size()) {
        const ssize_t n = ::write(fd, bytes.data() + done, bytes.size() - done);
        if (n < 0 && errno == EINTR) continue;
        if (n <= 0) ok = false;
        else done += (size_t)n;
    }
    if (ok && durable && ::fsync(fd) != 0) ok = false;
    if (::close(fd) != 0) ok = false;
    return ok;
}

}  // namespace

void write_file_atomic(const std::string& path, const std::string& bytes, bool durable) {
    namespace fs = std::filesystem;
    const fs::path p(path);
    std::error_code ec;
    if (p.has_parent_path()) fs::create_directories(p.parent_path(), ec);
    const std::string tmp = path + ".tmp" + std::to_string(::getpid());
    if (!write_all(tmp, bytes, durable)) {
        const std::string why = std::strerror(errno);
        fs::remove(tmp, ec);
        throw InputError("cannot write " + path + ": " + why);
    }
    fs::rename(tmp, p, ec);
    if (ec) {
        std::error_code ignored;
        fs::remove(tmp, ignored);
        throw InputError("cannot write " + path + ": " + ec.message());
    }
    if (durable) sync_folder(p.has_parent_path() ? p.parent_path() : fs::path("."));
}

void sync_folder(const std::filesystem::path& dir) {
    const int fd = ::open(dir.c_str(), O_RDONLY | O_DIRECTORY | O_CLOEXEC);
    if (fd < 0) return;
    ::fsync(fd);
    ::close(fd);
}

std::string read_file(const std::string& path) {
    std::ifstream in(path, std::ios::binary);
    if (!in) throw InputError("cannot open " + path);
    std::string bytes((std::istreambuf_iterator<char>(in)), std::istreambuf_iterator<char>());
    if (in.bad()) throw InputError("cannot read " + path);
    return bytes;
}

StagedFolder::StagedFolder(const std::filesystem::path& final_dir) : final_(final_dir) {
    tmp_ = final_.parent_path() / ("." + final_.filename().string() + ".tmp-" + std::to_string(::getpid()));
    std::error_code ec;
    std::filesystem::remove_all(tmp_, ec);
}

StagedFolder::~StagedFolder() {
    std::error_code ec;
    if (!committed_) std::filesystem::remove_all(tmp_, ec);
}

void StagedFolder::commit(const std::string& what, bool replace) {
    namespace fs = std::filesystem;
    std::error_code ec;
    replace = replace && fs::is_directory(final_, ec) && !fs::is_empty(final_, ec);
    const fs::path old = final_.parent_path() / ("." + final_.filename().string() + ".old-" + std::to_string(::getpid()));
    if (replace) {
        fs::remove_all(old, ec);
        fs::rename(final_, old, ec);
        if (ec) throw InputError("cannot replace " + final_.string() + ": " + ec.message());
    } else if (fs::exists(final_, ec)) {
        fs::remove(final_, ec);  // an empty folder at most
    }
    fs::rename(tmp_, final_, ec);
    if (ec) {
        const std::string why = ec.message();
        if (replace) fs::rename(old, final_, ec);
        throw InputError("cannot move the " + what + " into " + final_.string() + ": " + why);
    }
    committed_ = true;
    if (replace) fs::remove_all(old, ec);
}

bool check_output_folder(const std::filesystem::path& out, bool force, const std::vector<std::string>& markers,
                         const std::string& option, const std::string& kind) {
    namespace fs = std::filesystem;
    std::error_code ec;
    if (!fs::exists(out, ec)) return false;
    if (!fs::is_directory(out, ec)) throw InputError(option + " " + out.string() + " exists and is not a folder");
    if (fs::is_empty(out, ec)) return false;
    if (!force) throw InputError(option + " " + out.string() + " exists and is not empty (--force replaces it)");
    for (const auto& m : markers)
        if (fs::exists(out / m, ec)) return true;
    std::string names;
    for (const auto& m : markers) names += (names.empty() ? "" : ", ") + m;
    throw InputError("--force replaces only " + kind + ", and " + out.string() +
                     (markers.size() == 1 ? " holds no " + names : " holds none of " + names));
}

}  // namespace vgr::io
