// Owns: FrameTargets (targets.hpp): packing the scene's targets on upload and the launches that expand them.
#include "train/targets.hpp"

#include <algorithm>
#include <cmath>
#include <cstring>

namespace vgr {

uint16_t float_to_half(float f) {
    uint32_t x;
    std::memcpy(&x, &f, 4);
    const uint32_t sign = (x >> 16) & 0x8000u;
    const uint32_t absx = x & 0x7fffffffu;
    if (absx >= 0x7f800000u) return (uint16_t)(sign | 0x7c00u | (absx > 0x7f800000u ? 0x200u : 0u));  // inf, NaN
    if (absx >= 0x477ff000u) return (uint16_t)(sign | 0x7c00u);  // rounds past 65504: inf
    if (absx < 0x38800000u) {  // below the smallest normal half: subnormal (or zero), round to nearest even
        const float a = std::fabs(f) * 16777216.f;  // in units of 2^-24
        const uint32_t q = (uint32_t)std::nearbyint(a);
        return (uint16_t)(sign | q);
    }
    uint32_t mant = absx & 0x7fffffu;
    uint32_t exp = (absx >> 23) - 127 + 15;
    uint32_t h = (exp << 10) | (mant >> 13);
    const uint32_t rest = mant & 0x1fffu;
    if (rest > 0x1000u || (rest == 0x1000u && (h & 1u))) ++h;  // carries into the exponent correctly
    return (uint16_t)(sign | h);
}

float half_to_float(uint16_t h) {
    const uint32_t sign = (uint32_t)(h & 0x8000u) << 16, exp = (h >> 10) & 0x1fu, mant = h & 0x3ffu;
    float f;
    if (exp == 0) f = std::ldexp((float)mant, -24);
    else if (exp == 31) f = mant ? std::nanf("") : INFINITY;
    else f = std::ldexp((float)(mant | 0x400u), (int)exp - 25);
    uint32_t x;
    std::memcpy(&x, &f, 4);
    x |= sign;
    std::memcpy(&f, &x, 4);
    return f;
}

FrameTargets::FrameTargets(Runtime& rt, const Scene& s, int labels, bool features) : rt_(rt), W_(s.width), H_(s.height) {
    wg_ = std::min<size_t>(64, rt.device().max_work_group_size);
    k_rgb_ = rt.kernel("train/targets.cl", "unpack_rgb8");
    const size_t hw = (size_t)W_ * H_;
    std::vector<uint8_t> q(3 * hw);
    for (int t = 0; t < s.frames; ++t) {
        const auto& im = s.images[(size_t)t];
        for (size_t i = 0; i < 3 * hw; ++i) q[i] = (uint8_t)std::lround(std::clamp(im[i], 0.f, 1.f) * 255.f);
        rgb8_.push_back(rt.upload(q, "frame.rgb8"));
        resident_ += (long long)q.size();
    }
    frame_ = rt.alloc<float>(3 * hw, "frame");
    if (labels > 0 && !s.label_ids.empty()) {
        objects_ = labels;
        k_labels_ = rt.kernel("train/targets.cl", "unpack_labels");
        for (int t = 0; t < s.frames; ++t) {
            ids_.push_back(rt.upload(s.label_ids[(size_t)t], "labels.ids"));
            resident_ += (long long)hw;
        }
        labels_ = rt.alloc<float>((size_t)objects_ * hw, "labels");
    }
    if (features && s.feature_channels > 0 && !s.features.empty()) {
        D_ = s.feature_channels;
        fw_ = s.feature_width > 0 ? s.feature_width : W_;
        fh_ = s.feature_height > 0 ? s.feature_height : H_;
        k_feat_ = rt.kernel("train/targets.cl", "sample_features");
        std::vector<uint16_t> h((size_t)D_ * fw_ * fh_);
        for (int t = 0; t < s.frames; ++t) {
            const auto& f = s.features[(size_t)t];
            for (size_t i = 0; i < h.size(); ++i) h[i] = float_to_half(f[i]);
            feat16_.push_back(rt.upload(h, "features.f16"));
            resident_ += (long long)(2 * h.size());
        }
        features_ = rt.alloc<float>((size_t)D_ * hw, "features");
    }
}

const Buffer<float>& FrameTargets::frame(int t) {
    if (t != frame_t_) {
        const uint32_t n = (uint32_t)(3 * (size_t)W_ * H_);
        k_rgb_.args(n, rgb8_.at((size_t)t), frame_);
        rt_.launch(k_rgb_, Range(round_up(n, wg_)), Range(wg_));
        frame_t_ = t;
    }
    return frame_;
}

const Buffer<float>& FrameTargets::labels(int t) {
    if (t != labels_t_) {
        const uint32_t hw = (uint32_t)((size_t)W_ * H_);
        k_labels_.args(hw, objects_, ids_.at((size_t)t), labels_);
        rt_.launch(k_labels_, Range(round_up(hw, wg_)), Range(wg_));
        labels_t_ = t;
    }
    return labels_;
}

const Buffer<float>& FrameTargets::features(int t) {
    if (t != features_t_) {
        k_feat_.args(W_, H_, fw_, fh_, D_, feat16_.at((size_t)t), features_);
        rt_.launch(k_feat_, Range((size_t)W_, (size_t)H_));
        features_t_ = t;
    }
    return features_;
}

}  // namespace vgr
