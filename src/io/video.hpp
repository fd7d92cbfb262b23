// Owns: decoding a video file into frames through OpenCV's FFmpeg backend, with clear errors for files
// that do not open, hold no frames, or end before their container says.
#pragma once

#include <string>
#include <vector>

#include "io/image_io.hpp"

namespace vgr::io {

struct VideoInfo {
    int width = 0, height = 0;
    int frames = 0;  // as the container reports it (0 when unknown)
    double fps = 0;
};

VideoInfo probe_video(const std::string& path);
// Frames first..last (inclusive) every step, RGB in [0,1]. Throws InputError when the file cannot be
// decoded, holds no frames, or is truncated (fewer frames decode than the container reports).
std::vector<Image> decode_video(const std::string& path, int first, int last, int step, VideoInfo* info = nullptr);

}  // namespace vgr::io
