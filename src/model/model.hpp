// Owns: the fitted Video Gaussian Representation — its configuration, its per-Gaussian parameter arrays on
// the device, and the model folder format the other subcommands read (docs/formats.md): model.json plus one
// .npy per parameter array. Reading and writing go through the host (checkpoints, not training steps).
#pragma once

#include <cmath>
#include <string>
#include <vector>

#include <nlohmann/json.hpp>

#include "vgr/splat.hpp"

namespace vgr {

struct ModelConfig {
    int width = 0, height = 0;  // the working size the model was fitted at
    int frames = 0;             // T: tau = t / (T - 1)
    int P = 8, L = 8;           // trajectory basis
    int Lr = -1;                // the rotation's Fourier terms (0..L; -1: L): rot_coefs [N, P + 2 Lr, 4]
    int labels = 0;             // label channels (object masks)
    int features = 0;           // feature channels
    float background[3] = {0, 0, 0};
    float background_depth = 1.0f;
    int attributes() const { return labels + features; }
    int nb() const { return P + 2 * L; }
    int rot_terms() const { return Lr < 0 ? L : std::min(Lr, L); }
    int nb_rot() const { return P + 2 * rot_terms(); }
    // tau of a (possibly fractional) frame index.
    double tau(double t) const { return frames > 1 ? t / (frames - 1) : 0.0; }
};

// The engine's trajectory sizes for a model (P, L and the rotation's Lr): every engine that draws or fits a
// model takes them from here, so that none misses one (rot_coefs' rows are P + 2 Lr long).
inline void use_basis(SplatConfig& sc, const ModelConfig& c) {
    sc.P = c.P;
    sc.L = c.L;
    sc.Lr = c.rot_terms();
}

// Host copy of every parameter array (shapes as in GaussianBuffers; `extras` holds the attributes [N,A]).
struct HostModel {
    ModelConfig config;
    size_t count = 0;
    std::vector<float> means, quats, log_scales, opacity_logits, colors, pos_coefs, rot_coefs, attributes;
    void resize(size_t n);
};

// The parameter groups, in a fixed order: the order of param_groups(), of the model folder's arrays, of
// Adam's moments and of the optimiser. Use the names, not positions.
enum class Group { Means, Quats, LogScales, Opacity, Colors, PosCoefs, RotCoefs, Attributes };
constexpr int kGroupCount = 8;
// The names and row widths of the parameter groups, in Group order.
struct ParamGroup {
    Group group;
    const char* name;
    int width;  // floats per Gaussian
};
std::vector<ParamGroup> param_groups(const ModelConfig& c);
// The group's buffer inside a GaussianBuffers (attributes live in `extras`).
Buffer<float>& group_buffer(GaussianBuffers& g, Group group);
const Buffer<float>& group_buffer(const GaussianBuffers& g, Group group);
std::vector<float>& group_vector(HostModel& m, Group group);
const std::vector<float>& group_vector(const HostModel& m, Group group);

// The opacity logit of an opacity p in (0, 1): log(p / (1 - p)).
inline float opacity_logit(float p) { return std::log(p / (1.f - p)); }

// The model folder format version save_model writes: 2 records each array's CRC-32 in model.json
// (docs/formats.md); load_model reads 1 (no checksums) and 2.
constexpr int kModelVersion = 2;
// Writes the .npy arrays, then model.json (with their CRC-32s), into `dir` (created; files replaced
// atomically one by one). `durable`: each file flushed to the disk before it is renamed (checkpoints).
void save_model(const std::string& dir, const HostModel& m, const nlohmann::json* extra = nullptr, bool durable = false);
// Reads a model folder; throws InputError on a missing or inconsistent file, or (version 2) an array whose
// bytes do not match their recorded CRC-32 (the message names the file).
HostModel load_model(const std::string& dir);
// The model folder a user names: a fit folder (MODEL_DIR, holding model/) or the model folder itself.
// Throws InputError when neither holds a model.json.
std::string model_folder(const std::string& path);
// The scene a fit folder was fitted to (explicit, else the `fit.scene` a model folder's model.json records,
// as `vgr edit` writes it, else MODEL_DIR/scene, else the `scene` of its summary.json); empty when none is found.
std::string fitted_scene_folder(const std::string& path, const std::string& explicit_scene = {});

// Where Gaussian i is at normalised time tau, on the host: position mu(tau) [3] and the normalised rotation
// quaternion q(tau) (w, x, y, z) (docs/conventions.md). `basis` is trajectory_basis(P, L, tau).
struct GaussianPose {
    double mu[3];
    double q[4];
};
GaussianPose pose_at(const HostModel& m, size_t i, const std::vector<double>& basis);
// The colour-independent part of a pose: position only (cheaper; for depths and centres).
void position_at(const HostModel& m, size_t i, const std::vector<double>& basis, double mu[3]);
// The Gaussians' depths over the clip, sorted: every (count / 4000)-th Gaussian at every (frames / 8)-th
// frame. For statistics fixed for a clip (the depth span of the tracking read-out, render's depth range and
// scene centre).
std::vector<double> sampled_depths(const HostModel& m);

// Device <-> host.
GaussianBuffers upload_model(Runtime& rt, const HostModel& m, size_t capacity);
HostModel download_model(Runtime& rt, const GaussianBuffers& g, const ModelConfig& c);

}  // namespace vgr
