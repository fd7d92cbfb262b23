// Owns: the standard 3DGS PLY export of a fitted model at one (fractional) frame time — the metric box the
// orthographic NDC space is mapped into, the per-Gaussian rows (position, degree-0 SH colour, opacity logit,
// log scales and rotation re-decomposed in the box), the binary little-endian file, and a sequence of such
// files with its times.json (docs/formats.md, "PLY export").
#pragma once

#include <array>
#include <cstddef>
#include <string>
#include <vector>

#include "model/model.hpp"

namespace vgr::serve {

// Degree-0 spherical-harmonic constant: a viewer shows 0.5 + kShC0 * f_dc.
constexpr double kShC0 = 0.28209479177387814;

// Floats per PLY row, and their property names in file order.
constexpr int kPlyFloats = 17;
const std::array<const char*, kPlyFloats>& ply_property_names();

// The linear map from NDC (x, y, z) to the metric box: X = sx x, Y = sy y, Z = sz z, with
// (sx, sy, sz) = box_scale * (W / H, 1, 1).
struct MetricBox {
    double axis[3];
    bool isotropic() const { return axis[0] == axis[1] && axis[1] == axis[2]; }
};
MetricBox metric_box(const ModelConfig& c, double box_scale);

// The PLY rows of every Gaussian of `m` at frame time t (fractional allowed), row-major [N, kPlyFloats].
std::vector<float> ply_rows(const HostModel& m, double t, const MetricBox& box);
// One Gaussian's row at the trajectory basis `basis` (trajectory_basis at tau(t)); `row` holds kPlyFloats.
void ply_row(const HostModel& m, size_t i, const std::vector<double>& basis, const MetricBox& box, float* row);

// The whole PLY file: header (with `comments`, one per line) and the rows as little-endian float32.
std::string ply_bytes(const std::vector<float>& rows, const std::vector<std::string>& comments);

// Writes the PLY of `m` at time t to `path` atomically (InputError naming the path when it cannot).
void write_ply(const std::string& path, const HostModel& m, double t, double box_scale);

// The file names of a sequence of times, in the order of `times`: "frame_00012.ply" when every time is a
// whole frame, else "t_00002.50.ply" for all of them, with the fewest decimals (1 to 6) that write every time
// exactly (6 when none does; up to 9 if needed to keep names distinct). The integer part has at least five
// digits, so names sort as the times do. InputError when two times are equal.
std::vector<std::string> ply_sequence_names(const std::vector<double>& times, int frames);

// Writes one PLY per time plus times.json into `dir`, through a folder staged beside it (a failure leaves
// nothing). `dir` must not exist or be an empty folder; with `force` a non-empty folder is replaced once
// the new one is complete.
void write_ply_sequence(const std::string& dir, const HostModel& m, const std::vector<double>& times,
                        double box_scale, bool force);

}  // namespace vgr::serve
