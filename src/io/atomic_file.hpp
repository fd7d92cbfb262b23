// Owns: writing a whole file or a whole folder atomically — into a temporary beside it, then renamed — so a
// reader never sees a half-written output and a failed write leaves nothing behind; the durable variant
// (data and folder entries flushed to the disk before and after the rename) for files that must survive a
// crash of the machine (checkpoints); reading a whole file.
#pragma once

#include <filesystem>
#include <string>
#include <vector>

namespace vgr::io {

// Writes `bytes` to `path` (parent folders created); InputError naming the path when it cannot. With
// `durable` the temporary is fsync'ed before the rename and the folder after it.
void write_file_atomic(const std::string& path, const std::string& bytes, bool durable = false);

// fsync of a folder, so that the entries created or renamed in it are on the disk (errors ignored: some
// file systems refuse to sync a folder).
void sync_folder(const std::filesystem::path& dir);

// The bytes of a file; InputError "cannot open PATH" / "cannot read PATH".
std::string read_file(const std::string& path);

// A folder written as `.NAME.tmp-PID` beside its final place and renamed there by commit(); removed on
// destruction unless committed (an error on the way leaves nothing). The final place must not exist or be
// an empty folder, or be replaced (commit's `replace`).
class StagedFolder {
public:
    explicit StagedFolder(const std::filesystem::path& final_dir);
    ~StagedFolder();
    StagedFolder(const StagedFolder&) = delete;
    StagedFolder& operator=(const StagedFolder&) = delete;
    const std::filesystem::path& path() const { return tmp_; }
    // InputError "cannot move the <what> into <final>: ..." when the rename fails. With `replace`, an existing
    // non-empty final folder (one check_output_folder allowed) is moved aside first and removed only once the
    // new folder is in place (put back when the rename fails).
    void commit(const std::string& what, bool replace = false);

private:
    std::filesystem::path final_, tmp_;
    bool committed_ = false;
};

// Where a command may write its output folder `out`: a place that does not exist, or an empty folder; with
// `force` also a folder the same command wrote before, recognised by holding one of `markers` (file or folder
// names), which is then to be replaced (returns true). Anything else is an InputError naming `option` and
// the path: "... exists and is not a folder", "... exists and is not empty (--force replaces it)", or
// "--force replaces only <kind>, and P holds no M" — so --force never deletes a folder
// the user did not get from vgr.
bool check_output_folder(const std::filesystem::path& out, bool force, const std::vector<std::string>& markers,
                         const std::string& option, const std::string& kind);

}  // namespace vgr::io
