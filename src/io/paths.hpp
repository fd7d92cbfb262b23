// Owns: the small file-name conventions shared by the readers and writers: lower-case extensions and the
// numbered frame files of scene folders (00000.png, ...).
#pragma once

#include <cstdio>
#include <filesystem>
#include <string>

namespace vgr::io {

// ".PNG" -> ".png" (with the dot; empty when there is none).
inline std::string lower_extension(const std::filesystem::path& p) {
    std::string e = p.extension().string();
    for (auto& c : e) c = (char)std::tolower((unsigned char)c);
    return e;
}

// Frame i's file name in a scene folder: five digits and the extension, e.g. frame_file_name(3, ".png").
inline std::string frame_file_name(int i, const char* ext) {
    char b[32];
    std::snprintf(b, sizeof b, "%05d%s", i, ext);
    return b;
}

}  // namespace vgr::io
