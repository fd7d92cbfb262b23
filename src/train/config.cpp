// Owns: TrainConfig's JSON form (one table of fields, VGR_TRAIN_FIELDS) and its validation (config.hpp).
#include "train/config.hpp"

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <limits>
#include <type_traits>

#include "host/errors.hpp"
#include "io/json_fields.hpp"

namespace vgr {

// Configuration as JSON: one table of fields, used by --config, the checkpoint and summary.json.
#define VGR_TRAIN_FIELDS(X)                                                                              \
    X(iters) X(seed) X(P) X(L) X(L_rot) X(w_render) X(w_depth) X(w_flow) X(w_arap) X(w_label) X(w_feature)       \
    X(use_depth) X(depth_from_masks) X(depth_from_occlusions) X(depth_occluders) X(mask_depth_loss) X(w_mask_depth) X(depth_detached) X(labels_attached) X(deterministic) X(use_flow) X(use_arap) X(use_labels) X(use_features) X(arap_nodes) X(arap_every)        \
    X(arap_radius) X(flow_min_alpha) X(w_gflow) X(use_gflow) X(w_gmask) X(label_balance) X(use_gmask) X(gmask_range) X(w_order) X(use_order) X(order_margin) X(w_smooth) X(pair_near) X(pair_near_range) X(adam_selective) X(init_depth_hold) X(init_extrapolate) X(init_neighbours) X(init_mask_carry) X(init_mask_turn) X(init_mask_snap) X(init_mask_hide) X(init_labels) X(gflow_margin) X(gflow_max_spread) X(lr_pos0) X(lr_pos1) X(lr_color) X(lr_scale) X(lr_rot)   \
    X(lr_opacity) X(lr_attr) X(lr_poly0) X(lr_poly1) X(lr_fourier0) X(lr_fourier1) X(densify_from)      \
    X(densify_every) X(densify_until) X(opacity_reset_every) X(grad_threshold) X(min_opacity)           \
    X(percent_dense) X(max_scale) X(opacity_grace) X(max_gaussians) X(init_gaussians) X(init_opacity) X(log_every)       \
    X(checkpoint_every) X(checkpoint_minutes) X(progress_every)

nlohmann::json TrainConfig::to_json() const {
    nlohmann::json j;
#define X(f) j[#f] = f;
    VGR_TRAIN_FIELDS(X)
#undef X
    j["background"] = {background[0], background[1], background[2]};
    return j;
}

namespace {

// An option's value as T: a bool must be a JSON bool (nlohmann's type_error otherwise, reported as the wrong
// type), an integer an integer within T's range, a float a number within float's range. nlohmann's own
// get<int>() of 1e300 or get<float>() of 1e300 is an undefined conversion, and get<size_t>() of -1 wraps.
template <class T>
T option_value(const nlohmann::json& v, const std::string& key, const std::string& source) {
    if constexpr (std::is_same_v<T, bool>) {
        return v.get<bool>();
    } else if constexpr (std::is_integral_v<T>) {
        const long long hi = std::numeric_limits<T>::max() > (unsigned long long)std::numeric_limits<long long>::max()
                                 ? std::numeric_limits<long long>::max()
                                 : (long long)std::numeric_limits<T>::max();
        return (T)io::json_int_value(v, (long long)std::numeric_limits<T>::min(), hi, "option '" + key + "'", source);
    } else {
        if (!v.is_number() || !(std::fabs(v.get<double>()) <= std::numeric_limits<float>::max()))
            throw InputError(source + ": option '" + key + "' must be a number within float's range (is " + v.dump() + ")");
        return (T)v.get<double>();
    }
}

}  // namespace

void TrainConfig::apply_json(const nlohmann::json& j, const std::string& source) {
    if (!j.is_object()) throw InputError(source + ": expected a JSON object of fit options");
    for (auto it = j.begin(); it != j.end(); ++it) {
        const std::string& k = it.key();
        try {
            bool known = false;
#define X(f)                                     \
    if (k == #f) {                               \
        f = option_value<decltype(f)>(it.value(), k, source); \
        known = true;                            \
    }
            VGR_TRAIN_FIELDS(X)
#undef X
            if (k == "background") {
                if (!it.value().is_array() || it.value().size() != 3) throw InputError(source + ": option 'background' must be 3 numbers");
                for (int c = 0; c < 3; ++c) background[c] = option_value<float>(it.value()[c], k, source);
                known = true;
            }
            if (!known) throw InputError(source + ": unknown option '" + k + "'");
        } catch (const InputError&) {
            throw;
        } catch (const std::exception&) {
            throw InputError(source + ": option '" + k + "' has a value of the wrong type");
        }
    }
}

int auto_fourier_terms(int frames) { return std::clamp((frames - 1) / kAutoFourierDivisor, kAutoFourierMin, kAutoFourierMax); }

void TrainConfig::validate() const {
    auto bad = [](const std::string& m) { throw InputError(m); };
    if (iters < 0) bad("--iters must be >= 0");
    if (P < 0 || L < -1 || P + 2 * (L >= 0 ? L : kAutoFourierMax) > 64)  // -1: auto_fourier_terms
        bad("trajectory degrees need P >= 0, L >= 0 or -1 (by the clip's length, up to 16), and P + 2L <= 64");
    if (L_rot < -1) bad("L_rot (the rotation's Fourier terms) must be >= 0, or -1 for L");
    if (arap_nodes < 1 || arap_every < 1 || !(arap_radius > 0)) bad("ARAP needs arap_nodes, arap_every >= 1 and arap_radius > 0");
    if (!(gflow_margin >= 0) || !(gflow_max_spread >= 0)) bad("gflow_margin and gflow_max_spread must be >= 0");
    if (!(gmask_range > 0) || !std::isfinite(gmask_range)) bad("gmask_range must be finite and > 0");
    if (!(order_margin >= 0) || !std::isfinite(order_margin)) bad("order_margin must be finite and >= 0");
    if (!(label_balance >= 0 && label_balance <= 1)) bad("label_balance must be in [0, 1]");
    if (!(pair_near >= 0 && pair_near <= 1)) bad("pair_near must be in [0, 1]");
    if (pair_near_range < 1) bad("pair_near_range must be >= 1");
    for (float w : {w_render, w_depth, w_flow, w_arap, w_label, w_feature, w_gflow, w_gmask, w_smooth, w_order, w_mask_depth})
        if (!(w >= 0) || !std::isfinite(w)) bad("loss weights must be finite and >= 0");
    for (float lr : {lr_pos0, lr_pos1, lr_color, lr_scale, lr_rot, lr_opacity, lr_attr, lr_poly0, lr_poly1,
                     lr_fourier0, lr_fourier1})
        if (!(lr >= 0) || !std::isfinite(lr)) bad("learning rates must be finite and >= 0");
    if (mask_depth_loss && w_mask_depth > 0)
        bad("mask_depth_loss and w_mask_depth > 0 both ask for a depth term on the masks' layered depth: pick one");
    if (densify_every < 1) bad("densify_every must be >= 1");
    if (init_gaussians < 1 || init_gaussians > max_gaussians)
        bad("init_gaussians (" + std::to_string(init_gaussians) + ") must be in 1..max_gaussians (" + std::to_string(max_gaussians) + ")");
    if (!(init_opacity > 0 && init_opacity < 1)) bad("init_opacity must be in (0, 1)");
    if (log_every < 1 || progress_every < 1 || checkpoint_every < 1) bad("log/progress/checkpoint intervals must be >= 1");
    if (!(checkpoint_minutes >= 0) || !std::isfinite(checkpoint_minutes))
        bad("--checkpoint-minutes must be a finite number of minutes >= 0 (0: checkpoints by steps only)");
}

namespace {

// The shortest "%.Ng" that reads back to the same float.
std::string number_text(float v) {
    char b[64];
    for (int digits = 6; digits <= 9; ++digits) {
        std::snprintf(b, sizeof b, "%.*g", digits, (double)v);
        if (std::strtof(b, nullptr) == v) break;
    }
    return b;
}

template <class T>
std::string field_text(const T& v) {
    if constexpr (std::is_same_v<T, bool>) return v ? "true" : "false";
    else if constexpr (std::is_floating_point_v<T>) return number_text((float)v);
    else return std::to_string(v);
}

}  // namespace

std::vector<std::string> TrainConfig::keys() {
    std::vector<std::string> k;
#define X(f) k.push_back(#f);
    VGR_TRAIN_FIELDS(X)
#undef X
    k.push_back("background");
    return k;
}

std::string TrainConfig::value_text(const std::string& key) const {
#define X(f) \
    if (key == #f) return field_text(f);
    VGR_TRAIN_FIELDS(X)
#undef X
    if (key == "background")
        return "[" + number_text(background[0]) + ", " + number_text(background[1]) + ", " + number_text(background[2]) + "]";
    throw InputError("unknown fit option '" + key + "'");
}

bool TrainConfig::may_change_on_resume(const std::string& key) {
    return key == "log_every" || key == "progress_every" || key == "checkpoint_every" || key == "checkpoint_minutes";
}

}  // namespace vgr
