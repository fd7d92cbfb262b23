// Owns: writing a whole file or a whole folder atomically — into a temporary beside it, then renamed — so a
// reader never sees a half-written output and a failed write leaves nothing behind.
#pragma once

#include <filesystem>
#include <string>

namespace vgr::io {

// Writes `bytes` to `path` (parent folders created); InputError naming the path when it cannot.
void write_file_atomic(const std::string& path, const std::string& bytes);

// A folder written as `.NAME.tmp-PID` beside its final place and renamed there by commit(); removed on
// destruction unless committed (an error on the way leaves nothing). The final place must not exist or be
// an empty folder.
class StagedFolder {
public:
    explicit StagedFolder(const std::filesystem::path& final_dir);
    ~StagedFolder();
    StagedFolder(const StagedFolder&) = delete;
    StagedFolder& operator=(const StagedFolder&) = delete;
    const std::filesystem::path& path() const { return tmp_; }
    // InputError "cannot move the <what> into <final>: ..." when the rename fails.
    void commit(const std::string& what);

private:
    std::filesystem::path final_, tmp_;
    bool committed_ = false;
};

}  // namespace vgr::io
