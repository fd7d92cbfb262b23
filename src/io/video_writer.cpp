// Owns: the implementation of video_writer.hpp.
#include "io/video_writer.hpp"

#include <filesystem>
#include <opencv2/imgproc.hpp>
#include <opencv2/videoio.hpp>
#include <unistd.h>

#include "host/errors.hpp"
#include "host/quiet_stderr.hpp"
#include "io/paths.hpp"

namespace vgr::io {

namespace fs = std::filesystem;

namespace {

int fourcc_of(const std::string& ext) {
    if (ext == ".mp4" || ext == ".mov" || ext == ".m4v") return cv::VideoWriter::fourcc('m', 'p', '4', 'v');
    if (ext == ".avi" || ext == ".mkv") return cv::VideoWriter::fourcc('M', 'J', 'P', 'G');
    return 0;
}

}  // namespace

bool is_video_path(const std::string& path) { return fourcc_of(lower_extension(path)) != 0; }

struct VideoWriter::Impl {
    fs::path final_path, tmp;
    std::string what;
    int width = 0, height = 0;
    cv::VideoWriter vw;
    bool committed = false;
};

VideoWriter::VideoWriter(const std::string& path, int width, int height, double fps, const std::string& what)
    : p_(std::make_unique<Impl>()) {
    const std::string ext = lower_extension(path);
    const int fourcc = fourcc_of(ext);
    if (fourcc == 0) throw InputError(what + ": use a .mp4, .mov, .m4v, .avi or .mkv file name");
    p_->final_path = path;
    p_->what = what;
    p_->width = width;
    p_->height = height;
    std::error_code ec;
    if (p_->final_path.has_parent_path()) fs::create_directories(p_->final_path.parent_path(), ec);
    p_->tmp = p_->final_path.parent_path() / ("." + p_->final_path.stem().string() + ".tmp-" + std::to_string(::getpid()) + ext);
    {
        QuietStderr quiet;  // FFmpeg and OpenCV print their own complaints
        p_->vw.open(p_->tmp.string(), cv::CAP_FFMPEG, fourcc, fps > 0 ? fps : 10.0, cv::Size(width, height));
    }
    if (!p_->vw.isOpened()) {
        fs::remove(p_->tmp, ec);
        throw InputError(what + ": cannot write a " + std::to_string(width) + "x" + std::to_string(height) + " video to " + path +
                         " (the encoder refuses the size, or the folder cannot be written)");
    }
}

VideoWriter::~VideoWriter() {
    if (p_ && !p_->committed) {
        p_->vw.release();
        std::error_code ec;
        fs::remove(p_->tmp, ec);
    }
}

void VideoWriter::write_rgb(const uint8_t* rgb) {
    cv::Mat in(p_->height, p_->width, CV_8UC3, const_cast<uint8_t*>(rgb)), bgr;
    cv::cvtColor(in, bgr, cv::COLOR_RGB2BGR);
    p_->vw.write(bgr);
}

void VideoWriter::commit() {
    p_->vw.release();
    std::error_code ec;
    fs::rename(p_->tmp, p_->final_path, ec);
    if (ec) {
        fs::remove(p_->tmp, ec);
        throw InputError(p_->what + ": cannot write " + p_->final_path.string() + ": " + ec.message());
    }
    p_->committed = true;
}

}  // namespace vgr::io
