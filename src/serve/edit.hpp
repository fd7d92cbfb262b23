// Owns: geometry edits of a fitted model by label (docs/editing.md) — selecting an object's Gaussians,
// removing them or keeping only them, moving them, scaling them about their moving centroid, duplicating
// them with an offset — on the host copy of a model; the description of one edit of `vgr edit` (geometry or
// appearance) and its record in an edited model folder (docs/formats.md); the check of a whole edit list
// before any work.
#pragma once

#include <array>
#include <string>
#include <vector>

#include <nlohmann/json.hpp>

#include "model/model.hpp"

namespace vgr::serve {

// Gaussian i carries label L (mask object id 1..K, attribute channel L - 1) when that channel exceeds this.
constexpr float kLabelThreshold = 0.5f;

enum class EditKind { Remove, Keep, Move, Scale, Duplicate, Appearance };
// The option name without dashes: "remove", "keep", "move", "scale", "duplicate", "appearance".
const char* edit_name(EditKind k);

// One edit as the user asked for it.
struct Edit {
    EditKind kind = EditKind::Remove;
    int label = 0;                   // geometry edits: the object id 1..K
    std::array<double, 3> offset{};  // Move, Duplicate: dx, dy, dz in model units (NDC x, y; depth z)
    double factor = 1;               // Scale: s > 0
    // Appearance: the frame, the repainted frame's file, an optional mask file, the Adam steps.
    int frame = 0;
    std::string image, mask;
    int steps = 300;

    bool is_geometry() const { return kind != EditKind::Appearance; }
    // The edit's record in model.json (docs/formats.md), without its results.
    nlohmann::json to_json() const;
};

// Throws InputError naming the label unless the model has a label channel for it (1..config.labels).
void check_label(const ModelConfig& c, int label);
// Whether Gaussian i carries the label (channel label - 1 > kLabelThreshold); the label must be valid.
bool carries_label(const HostModel& m, size_t i, int label);
// Indices (increasing) of the Gaussians carrying the label; InputError naming it when the label is unknown
// or no Gaussian carries it.
std::vector<size_t> select_label(const HostModel& m, int label);

// Each returns how many Gaussians it touched (removed, kept, moved, scaled, or copies appended).
size_t remove_label(HostModel& m, int label);
size_t keep_label(HostModel& m, int label);
// Adds d to the selected means: the whole trajectory shifts by d at every time.
size_t move_label(HostModel& m, int label, const std::array<double, 3>& d);
// Scales the selected Gaussians by s about their centroid at every time (docs/editing.md): with c(tau) the
// mean of their trajectories, mu'(tau) = c(tau) + s (mu(tau) - c(tau)); log_scales += log s. s must be > 0.
size_t scale_label(HostModel& m, int label, double s);
// Appends a copy of every selected Gaussian (all its parameters and attributes, labels included) with its
// trajectory shifted by d; the originals stay.
size_t duplicate_label(HostModel& m, int label, const std::array<double, 3>& d);
// One of the above, by kind (not Appearance).
size_t apply_geometry_edit(HostModel& m, const Edit& e);

// The mean trajectory of a set of Gaussians: c(tau) = mean + sum_j basis_j(tau) coefs[j] (coefs [NB,3]).
struct CentroidTrajectory {
    std::array<double, 3> mean{};
    std::vector<double> coefs;
};
CentroidTrajectory centroid_trajectory(const HostModel& m, const std::vector<size_t>& ids);

// Checks every label of the list against the model as the earlier edits leave it (removes, keeps and
// duplicates change which Gaussians carry which label; nothing else does), without editing anything:
// InputError naming the edit and the label at the first one that is unknown or selects no Gaussian.
void check_edit_labels(const HostModel& m, const std::vector<Edit>& edits);

}  // namespace vgr::serve
