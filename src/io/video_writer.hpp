// Owns: encoding a video file frame by frame through OpenCV's FFmpeg backend, into a temporary file beside
// the output that is renamed when the last frame is in (a failure or an early exit leaves nothing).
#pragma once

#include <cstdint>
#include <memory>
#include <string>

namespace vgr::io {

// True for the video file names the writer takes: .mp4, .mov, .m4v (mp4v), .avi, .mkv (MJPG).
bool is_video_path(const std::string& path);

class VideoWriter {
public:
    // Opens `path` (parent folders created) for width x height frames at `fps`. InputError naming `what`
    // (e.g. "-o out.mp4") when the name has no known video extension or the file cannot be written.
    VideoWriter(const std::string& path, int width, int height, double fps, const std::string& what);
    ~VideoWriter();
    VideoWriter(const VideoWriter&) = delete;
    VideoWriter& operator=(const VideoWriter&) = delete;
    // One frame, 8-bit RGB interleaved [H,W,3].
    void write_rgb(const uint8_t* rgb);
    // Closes the stream and renames it into place; InputError when that fails.
    void commit();

private:
    struct Impl;
    std::unique_ptr<Impl> p_;
};

}  // namespace vgr::io
