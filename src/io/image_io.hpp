// Owns: host images (float, interleaved HWC) and their file I/O: reading PNG/JPEG/EXR/TIFF/... through
// OpenImageIO, writing 8-bit PNG atomically, and bilinear/area resampling through OpenCV.
#pragma once

#include <cstdint>
#include <string>
#include <vector>

namespace vgr::io {

struct Image {
    int width = 0, height = 0, channels = 0;
    std::vector<float> data;  // [H,W,C], values as stored: 8/16-bit formats scaled to [0,1], float kept
    float at(int x, int y, int c) const { return data[((size_t)y * width + x) * channels + c]; }
};

// The largest image read_image takes (a header may declare any size; a frame of a clip is far smaller).
constexpr int kMaxImageSide = 16384;
constexpr long long kMaxImagePixels = 1LL << 26;
constexpr int kMaxImageChannels = 1024;

// Reads any format OpenImageIO knows. raw_integers: 8/16-bit data as integers (0..255 / 0..65535) instead
// of [0,1] (for label and 16-bit depth PNGs). Throws InputError naming the file (in one line: the
// libraries' own complaints on stderr are silenced), also for an image larger than the limits above.
Image read_image(const std::string& path, bool raw_integers = false);
// Bit depth of the file's first channel (8, 16, 32...), for checks.
int image_bits(const std::string& path);
// 8-bit PNG (values in [0,1] scaled to 0..255), through a temporary file and a rename.
void write_png(const std::string& path, const Image& img);
// Same, from 8-bit data [H,W,C].
void write_png_u8(const std::string& path, int width, int height, int channels, const uint8_t* data);

// 32-bit float OpenEXR, interleaved [H,W,C], written the same way.
void write_exr(const std::string& path, int width, int height, int channels, const float* data);
// Resampled copy: area averaging when shrinking, bilinear otherwise; nearest for label images.
Image resize(const Image& img, int width, int height, bool nearest = false);
// A label image (one channel of integer ids, 0 = background) at another size. Shrinking, a pixel takes the
// id that covers most of its footprint where the non-zero ids together cover at least half of it, or where
// a part of an id's region thinner than an output pixel touches it (else 0): blobs keep about their area, and
// thin structures stay whole, a pixel wide (nearest sampling breaks a 1 px line of an 854x480 mask into
// dashes at 427x240; a majority vote alone into pieces). Enlarging, nearest.
Image resize_labels(const Image& img, int width, int height);

// Planar [C,H,W] copy of an interleaved image.
std::vector<float> to_planar(const Image& img);

}  // namespace vgr::io
