// Owns: the implementation of atomic_file.hpp.
#include "io/atomic_file.hpp"

#include <filesystem>
#include <fstream>
#include <unistd.h>

#include "host/errors.hpp"

namespace vgr::io {

void write_file_atomic(const std::string& path, const std::string& bytes) {
    namespace fs = std::filesystem;
    const fs::path p(path);
    std::error_code ec;
    if (p.has_parent_path()) fs::create_directories(p.parent_path(), ec);
    const std::string tmp = path + ".tmp" + std::to_string(::getpid());
    {
        std::ofstream out(tmp, std::ios::binary);
        out.write(bytes.data(), (std::streamsize)bytes.size());
        out.close();
        if (!out) {
            fs::remove(tmp, ec);
            throw InputError("cannot write " + path);
        }
    }
    fs::rename(tmp, p, ec);
    if (ec) {
        fs::remove(tmp, ec);
        throw InputError("cannot write " + path + ": " + ec.message());
    }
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

void StagedFolder::commit(const std::string& what) {
    std::error_code ec;
    if (std::filesystem::exists(final_, ec)) std::filesystem::remove(final_, ec);  // an empty folder at most
    std::filesystem::rename(tmp_, final_, ec);
    if (ec) throw InputError("cannot move the " + what + " into " + final_.string() + ": " + ec.message());
    committed_ = true;
}

}  // namespace vgr::io
