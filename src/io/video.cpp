// Owns: the OpenCV VideoCapture calls behind video.hpp.
#include "io/video.hpp"

#include <cstdlib>
#include <filesystem>
#include <opencv2/imgproc.hpp>
#include <opencv2/videoio.hpp>

#include "host/errors.hpp"
#include "host/quiet_stderr.hpp"

namespace vgr::io {
namespace {

cv::VideoCapture open(const std::string& path) {
    // FFmpeg prints its decoder complaints to stderr; vgr reports problems itself, in one line.
    // VGR_VERBOSE=1 keeps FFmpeg's messages.
    if (!std::getenv("VGR_VERBOSE")) setenv("OPENCV_FFMPEG_LOGLEVEL", "-8", 0);
    if (!std::filesystem::is_regular_file(path)) throw InputError("video " + path + " does not exist");
    QuietStderr quiet;  // OpenCV's own logging of what FFmpeg cannot open
    cv::VideoCapture cap(path, cv::CAP_FFMPEG);
    if (!cap.isOpened()) throw InputError("cannot decode video " + path + " (not a video FFmpeg can read)");
    return cap;
}

}  // namespace

VideoInfo probe_video(const std::string& path) {
    auto cap = open(path);
    VideoInfo v;
    v.width = (int)cap.get(cv::CAP_PROP_FRAME_WIDTH);
    v.height = (int)cap.get(cv::CAP_PROP_FRAME_HEIGHT);
    v.frames = std::max(0, (int)cap.get(cv::CAP_PROP_FRAME_COUNT));
    v.fps = cap.get(cv::CAP_PROP_FPS);
    return v;
}

std::vector<Image> decode_video(const std::string& path, int first, int last, int step, VideoInfo* info_out) {
    auto cap = open(path);
    VideoInfo info;
    info.width = (int)cap.get(cv::CAP_PROP_FRAME_WIDTH);
    info.height = (int)cap.get(cv::CAP_PROP_FRAME_HEIGHT);
    info.frames = std::max(0, (int)cap.get(cv::CAP_PROP_FRAME_COUNT));
    info.fps = cap.get(cv::CAP_PROP_FPS);
    std::vector<Image> out;
    cv::Mat bgr, rgb;
    int index = 0;
    int decoded = 0;
    while (last < 0 || index <= last) {
        if (!cap.read(bgr) || bgr.empty()) break;
        ++decoded;
        if (index >= first && (index - first) % step == 0) {
            if (bgr.channels() != 3) cv::cvtColor(bgr, bgr, bgr.channels() == 1 ? cv::COLOR_GRAY2BGR : cv::COLOR_BGRA2BGR);
            cv::cvtColor(bgr, rgb, cv::COLOR_BGR2RGB);
            Image img;
            img.width = rgb.cols;
            img.height = rgb.rows;
            img.channels = 3;
            img.data.resize((size_t)img.width * img.height * 3);
            const cv::Mat f(img.height, img.width, CV_32FC3, img.data.data());
            rgb.convertTo(f, CV_32FC3, 1.0 / 255.0);
            out.push_back(std::move(img));
        }
        ++index;
    }
    if (decoded == 0) throw InputError("video " + path + " holds no decodable frames");
    // A container that announces more frames than decode (beyond a small allowance for inexact counts)
    // is truncated or damaged.
    const int wanted_end = last < 0 ? info.frames : std::min(info.frames, last + 1);
    if (info.frames > 0 && decoded < wanted_end && decoded < (int)(0.98 * wanted_end))
        throw InputError("video " + path + " is truncated or damaged: decoded " + std::to_string(decoded) +
                         " frames, the container announces " + std::to_string(info.frames));
    info.frames = std::max(info.frames, decoded);
    if (info_out) *info_out = info;
    return out;
}

}  // namespace vgr::io
