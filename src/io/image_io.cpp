// Owns: the OpenImageIO and OpenCV calls behind image_io.hpp.
#include "io/image_io.hpp"

#include <OpenImageIO/imageio.h>

#include <algorithm>
#include <cmath>
#include <filesystem>
#include <opencv2/imgproc.hpp>
#include <unistd.h>

#include "host/errors.hpp"
#include "host/quiet_stderr.hpp"

namespace vgr::io {

namespace {

// The first line of an OpenImageIO error text, and every pending error cleared (OpenImageIO prints errors
// nobody retrieved when the process exits).
std::string first_error_line(std::string err) {
    while (OIIO::has_error()) OIIO::geterror();
    const size_t nl = err.find('\n');
    if (nl != std::string::npos) err.resize(nl);
    while (!err.empty() && (err.back() == '\r' || err.back() == ' ')) err.pop_back();
    return err;
}

}  // namespace

Image read_image(const std::string& path, bool raw_integers) {
    QuietStderr quiet;  // libpng prints its errors itself
    auto in = OIIO::ImageInput::open(path);
    if (!in) {
        const std::string err = first_error_line(OIIO::geterror());
        throw InputError("cannot read image " + path + (err.empty() ? "" : ": " + err));
    }
    const OIIO::ImageSpec& spec = in->spec();
    if (spec.width <= 0 || spec.height <= 0 || spec.nchannels <= 0 || spec.nchannels > kMaxImageChannels)
        throw InputError(path + ": image has an invalid size (" + std::to_string(spec.width) + "x" + std::to_string(spec.height) +
                         ", " + std::to_string(spec.nchannels) + " channels)");
    if (spec.width > kMaxImageSide || spec.height > kMaxImageSide || (long long)spec.width * spec.height > kMaxImagePixels)
        throw InputError(path + ": image is " + std::to_string(spec.width) + "x" + std::to_string(spec.height) +
                         ", larger than vgr reads (" + std::to_string(kMaxImageSide) + " per side, " +
                         std::to_string(kMaxImagePixels) + " pixels)");
    Image img;
    img.width = spec.width;
    img.height = spec.height;
    img.channels = spec.nchannels;
    img.data.resize((size_t)img.width * img.height * img.channels);
    if (!in->read_image(0, 0, 0, img.channels, OIIO::TypeDesc::FLOAT, img.data.data())) {
        const std::string err = first_error_line(in->geterror());
        throw InputError("cannot decode image " + path + (err.empty() ? "" : ": " + err));
    }
    if (raw_integers) {
        const auto base = spec.format.basetype;
        const float scale = base == OIIO::TypeDesc::UINT8 ? 255.f : base == OIIO::TypeDesc::UINT16 ? 65535.f : 1.f;
        if (scale != 1.f)
            for (auto& v : img.data) v = std::round(v * scale);
    }
    in->close();
    first_error_line({});
    return img;
}

int image_bits(const std::string& path) {
    QuietStderr quiet;
    auto in = OIIO::ImageInput::open(path);
    if (!in) throw InputError("cannot read image " + path + ": " + first_error_line(OIIO::geterror()));
    return (int)in->spec().format.size() * 8;
}

namespace {

// Writes through OpenImageIO into `path`.tmpPID.EXT (the format from the extension) and renames it.
void write_through_oiio(const std::string& path, const std::string& ext, int width, int height, int channels,
                        OIIO::TypeDesc type, const void* data) {
    namespace fs = std::filesystem;
    const std::string tmp = path + ".tmp" + std::to_string(::getpid()) + ext;
    auto out = OIIO::ImageOutput::create(tmp);
    OIIO::ImageSpec spec(width, height, channels, type);
    if (!out || !out->open(tmp, spec) || !out->write_image(type, data) || !out->close()) {
        std::error_code ec;
        fs::remove(tmp, ec);
        throw InputError("cannot write " + path);
    }
    std::error_code ec;
    fs::rename(tmp, path, ec);
    if (ec) {
        fs::remove(tmp, ec);
        throw InputError("cannot write " + path + ": " + ec.message());
    }
}

}  // namespace

void write_png_u8(const std::string& path, int width, int height, int channels, const uint8_t* data) {
    write_through_oiio(path, ".png", width, height, channels, OIIO::TypeDesc::UINT8, data);
}

void write_exr(const std::string& path, int width, int height, int channels, const float* data) {
    write_through_oiio(path, ".exr", width, height, channels, OIIO::TypeDesc::FLOAT, data);
}

void write_png(const std::string& path, const Image& img) {
    std::vector<uint8_t> bytes(img.data.size());
    for (size_t i = 0; i < bytes.size(); ++i)
        bytes[i] = (uint8_t)std::lround(std::clamp(img.data[i], 0.f, 1.f) * 255.f);
    write_png_u8(path, img.width, img.height, img.channels, bytes.data());
}

Image resize(const Image& img, int width, int height, bool nearest) {
    if (img.width == width && img.height == height) return img;
    Image out;
    out.width = width;
    out.height = height;
    out.channels = img.channels;
    out.data.resize((size_t)width * height * img.channels);
    const int type = CV_32FC(img.channels);
    cv::Mat src(img.height, img.width, type, const_cast<float*>(img.data.data()));
    cv::Mat dst(height, width, type, out.data.data());
    const bool shrink = width < img.width && height < img.height;
    const int interp = nearest ? cv::INTER_NEAREST : (shrink ? cv::INTER_AREA : cv::INTER_LINEAR);
    if (img.channels <= 4) {
        cv::resize(src, dst, cv::Size(width, height), 0, 0, interp);
    } else {  // OpenCV resizes at most 4 channels at once for some modes: go plane by plane
        for (int c = 0; c < img.channels; ++c) {
            cv::Mat plane(img.height, img.width, CV_32F), rp;
            for (int i = 0; i < img.width * img.height; ++i) plane.at<float>(i) = img.data[(size_t)i * img.channels + c];
            cv::resize(plane, rp, cv::Size(width, height), 0, 0, interp);
            for (int i = 0; i < width * height; ++i) out.data[(size_t)i * img.channels + c] = rp.at<float>(i);
        }
    }
    return out;
}

Image resize_labels(const Image& img, int width, int height) {
    if (img.channels != 1) throw InputError("resize_labels: a label image has one channel, not " + std::to_string(img.channels));
    if (img.width == width && img.height == height) return img;
    if (!(width <= img.width && height <= img.height)) return resize(img, width, height, true);
    std::vector<int> ids;
    for (float v : img.data)
        if (v != 0.f && std::find(ids.begin(), ids.end(), (int)v) == ids.end()) ids.push_back((int)v);
    std::sort(ids.begin(), ids.end());
    const cv::Size size(width, height);
    const cv::Mat src(img.height, img.width, CV_32F, const_cast<float*>(img.data.data()));
    // The share of every output pixel that some object covers.
    cv::Mat plane, pf, total, cover, thin;
    cv::compare(src, 0.f, plane, cv::CMP_NE);
    plane.convertTo(pf, CV_32F, 1.0 / 255);
    cv::resize(pf, total, size, 0, 0, cv::INTER_AREA);
    // Parts of an id's region thinner than an output pixel: what an opening by the footprint's size removes
    // (erosion by the square, dilation by its reflection: anchors at opposite corners, which morphologyEx
    // is not for an even size).
    const int k = std::max(2, (int)std::ceil(std::max((double)img.width / width, (double)img.height / height)));
    const cv::Mat square = cv::getStructuringElement(cv::MORPH_RECT, cv::Size(k, k));
    Image out;
    out.width = width;
    out.height = height;
    out.channels = 1;
    out.data.assign((size_t)width * height, 0.f);
    std::vector<float> best(out.data.size(), 0.f);
    for (const int id : ids) {  // ascending, so ties go to the lower id
        cv::Mat eroded, opened;
        cv::compare(src, (float)id, plane, cv::CMP_EQ);
        cv::erode(plane, eroded, square, cv::Point(0, 0));
        cv::dilate(eroded, opened, square, cv::Point(k - 1, k - 1));
        plane.convertTo(pf, CV_32F, 1.0 / 255);
        cv::resize(pf, cover, size, 0, 0, cv::INTER_AREA);
        cv::Mat(plane & ~opened).convertTo(pf, CV_32F, 1.0 / 255);
        cv::resize(pf, thin, size, 0, 0, cv::INTER_AREA);
        for (int i = 0; i < width * height; ++i) {
            const float c = cover.at<float>(i);
            if ((total.at<float>(i) >= 0.5f - 1e-4f || thin.at<float>(i) > 0.f) && c > best[(size_t)i])
                best[(size_t)i] = c, out.data[(size_t)i] = (float)id;
        }
    }
    return out;
}

std::vector<float> to_planar(const Image& img) {
    const size_t hw = (size_t)img.width * img.height;
    std::vector<float> p(hw * img.channels);
    for (size_t i = 0; i < hw; ++i)
        for (int c = 0; c < img.channels; ++c) p[c * hw + i] = img.data[i * img.channels + c];
    return p;
}

}  // namespace vgr::io
