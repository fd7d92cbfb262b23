// Owns: the tracking visualisation (`vgr track --viz`): the clip with every track drawn as a coloured dot
// and a fading trail, occluded points hollow, written as a video through OpenCV's FFmpeg backend.
#pragma once

#include <string>
#include <vector>

#include "eval/tracks.hpp"

namespace vgr::eval {

// frames: [T] of planar RGB [3,H,W] in [0,1] at the tracks' size. The file's extension picks the codec
// (.mp4/.mov: mp4v, .avi/.mkv: MJPG); written through a temporary file and renamed. InputError when the
// video cannot be written.
void write_track_video(const std::string& path, const std::vector<std::vector<float>>& frames, int W, int H,
                       const TrackSet& tracks, double fps = 10.0, int trail = 8);

}  // namespace vgr::eval
