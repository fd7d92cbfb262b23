// Owns: writing a whole file atomically — into a temporary beside it, then renamed — so a reader never sees
// a half-written file and a failed write leaves nothing behind.
#pragma once

#include <string>

namespace vgr::io {

// Writes `bytes` to `path` (parent folders created); InputError naming the path when it cannot.
void write_file_atomic(const std::string& path, const std::string& bytes);

}  // namespace vgr::io
