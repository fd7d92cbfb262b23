// Owns: the implementation of ply_export.hpp — the per-Gaussian PLY row (covariance mapped into the metric
// box and re-decomposed with Eigen), the file bytes, the sequence names and the staged sequence folder.
#include "serve/ply_export.hpp"

#include <Eigen/Dense>
#include <cmath>
#include <cstdint>
#include <cstdio>
#include <cstring>
#include <filesystem>
#include <limits>
#include <set>
#include <unistd.h>

#include <nlohmann/json.hpp>

#include "host/errors.hpp"
#include "io/atomic_file.hpp"

namespace vgr::serve {

namespace fs = std::filesystem;

const std::array<const char*, kPlyFloats>& ply_property_names() {
    static const std::array<const char*, kPlyFloats> names = {
        "x",       "y",       "z",       "nx",      "ny",      "nz",      "f_dc_0",  "f_dc_1", "f_dc_2",
        "opacity", "scale_0", "scale_1", "scale_2", "rot_0",   "rot_1",   "rot_2",   "rot_3"};
    return names;
}

MetricBox metric_box(const ModelConfig& c, double box_scale) {
    if (c.width <= 0 || c.height <= 0) throw InputError("the model has no image size (width x height)");
    if (!(box_scale > 0 && box_scale <= 1e6)) throw InputError("--box-scale must be a positive number, at most 1e6");
    return {{box_scale * c.width / c.height, box_scale, box_scale}};
}

namespace {

// A Gaussian's shape in the metric box: log scales and the normalised rotation (w, x, y, z), w >= 0.
struct BoxShape {
    double log_scale[3];
    double q[4];
};

// q and -q are the same rotation; the exported one has w >= 0 so that files are reproducible.
void canonical_sign(double q[4]) {
    if (q[0] < 0)
        for (int k = 0; k < 4; ++k) q[k] = -q[k];
}

// A uniform box scale s keeps the rotation and adds log s to every log scale: no re-decomposition.
BoxShape isotropic_shape(const double q[4], const float* log_scales, double s) {
    BoxShape b;
    for (int k = 0; k < 3; ++k) b.log_scale[k] = log_scales[k] + std::log(s);
    for (int k = 0; k < 4; ++k) b.q[k] = q[k];
    canonical_sign(b.q);
    return b;
}

// The covariance A R S S^T R^T A (A = diag(box axes)) of a Gaussian with normalised rotation q.
Eigen::Matrix3d box_covariance(const double q[4], const float* log_scales, const MetricBox& box) {
    const Eigen::Matrix3d R = Eigen::Quaterniond(q[0], q[1], q[2], q[3]).toRotationMatrix();
    Eigen::Vector3d var;
    for (int k = 0; k < 3; ++k) var[k] = std::exp(2.0 * (double)log_scales[k]);
    const Eigen::Matrix3d sigma = R * var.asDiagonal() * R.transpose();
    const Eigen::Vector3d a(box.axis[0], box.axis[1], box.axis[2]);
    return a.asDiagonal() * sigma * a.asDiagonal();
}

// Scales and rotation of a symmetric positive (semi-)definite covariance: its eigen-decomposition, the
// eigenvector matrix made a proper rotation (det +1). A direction with a non-positive eigenvalue (rounding
// of a flat Gaussian) gets the smallest positive double as its variance.
BoxShape decompose_covariance(const Eigen::Matrix3d& cov) {
    const Eigen::SelfAdjointEigenSolver<Eigen::Matrix3d> es(cov);
    Eigen::Matrix3d V = es.eigenvectors();
    if (V.determinant() < 0) V.col(0) = -V.col(0);
    BoxShape b;
    for (int k = 0; k < 3; ++k)
        b.log_scale[k] = 0.5 * std::log(std::max(es.eigenvalues()[k], std::numeric_limits<double>::min()));
    Eigen::Quaterniond q(V);
    q.normalize();
    b.q[0] = q.w();
    b.q[1] = q.x();
    b.q[2] = q.y();
    b.q[3] = q.z();
    canonical_sign(b.q);
    return b;
}

BoxShape box_shape(const double q[4], const float* log_scales, const MetricBox& box) {
    if (box.isotropic()) return isotropic_shape(q, log_scales, box.axis[0]);
    return decompose_covariance(box_covariance(q, log_scales, box));
}

void append_le_float(std::string& out, float v) {
    uint32_t bits;
    std::memcpy(&bits, &v, sizeof bits);
    for (int b = 0; b < 4; ++b) out.push_back((char)((bits >> (8 * b)) & 0xffu));
}

std::string ply_header(size_t count, const std::vector<std::string>& comments) {
    std::string h = "ply\nformat binary_little_endian 1.0\n";
    for (const auto& c : comments) h += "comment " + c + "\n";
    h += "element vertex " + std::to_string(count) + "\n";
    for (const char* name : ply_property_names()) h += std::string("property float ") + name + "\n";
    return h + "end_header\n";
}

std::string number(double v) {
    char b[64];
    std::snprintf(b, sizeof b, "%.10g", v);
    return b;
}

// Provenance lines of a file's header: the time and the metric box.
std::vector<std::string> export_comments(const HostModel& m, double t, const MetricBox& box) {
    const auto& c = m.config;
    return {"vgr export: frame time " + number(t) + " of " + std::to_string(c.frames) + " frames (tau " +
                number(c.tau(t)) + "), fitted at " + std::to_string(c.width) + "x" + std::to_string(c.height),
            "metric box: X = " + number(box.axis[0]) + " x_ndc, Y = " + number(box.axis[1]) + " y_ndc, Z = " +
                number(box.axis[2]) + " z_ndc; camera looks along +Z, X right, Y down (OpenCV)"};
}

}  // namespace

void ply_row(const HostModel& m, size_t i, const std::vector<double>& basis, const MetricBox& box, float* row) {
    const GaussianPose p = pose_at(m, i, basis);
    for (int k = 0; k < 3; ++k) row[k] = (float)(box.axis[k] * p.mu[k]);
    for (int k = 3; k < 6; ++k) row[k] = 0.f;  // normals: unused by splat viewers
    for (int c = 0; c < 3; ++c) row[6 + c] = (float)(((double)m.colors[3 * i + c] - 0.5) / kShC0);
    row[9] = m.opacity_logits[i];
    const BoxShape b = box_shape(p.q, &m.log_scales[3 * i], box);
    for (int k = 0; k < 3; ++k) row[10 + k] = (float)b.log_scale[k];
    for (int k = 0; k < 4; ++k) row[13 + k] = (float)b.q[k];
}

std::vector<float> ply_rows(const HostModel& m, double t, const MetricBox& box) {
    const std::vector<double> basis = trajectory_basis(m.config.P, m.config.L, m.config.tau(t));
    std::vector<float> rows(m.count * kPlyFloats);
    for (size_t i = 0; i < m.count; ++i) ply_row(m, i, basis, box, &rows[i * kPlyFloats]);
    return rows;
}

std::string ply_bytes(const std::vector<float>& rows, const std::vector<std::string>& comments) {
    std::string out = ply_header(rows.size() / kPlyFloats, comments);
    out.reserve(out.size() + rows.size() * 4);
    for (float v : rows) append_le_float(out, v);
    return out;
}

void write_ply(const std::string& path, const HostModel& m, double t, double box_scale) {
    const MetricBox box = metric_box(m.config, box_scale);
    io::write_file_atomic(path, ply_bytes(ply_rows(m, t, box), export_comments(m, t, box)));
}

namespace {

bool all_whole(const std::vector<double>& times) {
    for (double t : times)
        if (t != std::floor(t)) return false;
    return true;
}

int integer_digits(int frames) { return std::max(5, (int)std::to_string(std::max(0, frames - 1)).size()); }

std::vector<std::string> names_with_decimals(const std::vector<double>& times, int width, int decimals) {
    std::vector<std::string> names;
    char b[96];
    for (double t : times) {
        if (decimals == 0) std::snprintf(b, sizeof b, "frame_%0*d.ply", width, (int)t);
        else std::snprintf(b, sizeof b, "t_%0*.*f.ply", width + 1 + decimals, decimals, t);
        names.push_back(b);
    }
    return names;
}

// The fewest decimals, 1 to 6, that write every time exactly (to 1e-9 frames); 6 when none does.
int exact_decimals(const std::vector<double>& times) {
    for (int d = 1; d < 6; ++d) {
        const double p = std::pow(10.0, d);
        bool exact = true;
        for (double t : times) exact = exact && std::fabs(std::round(t * p) / p - t) <= 1e-9;
        if (exact) return d;
    }
    return 6;
}

bool distinct(const std::vector<std::string>& names) {
    return std::set<std::string>(names.begin(), names.end()).size() == names.size();
}

}  // namespace

std::vector<std::string> ply_sequence_names(const std::vector<double>& times, int frames) {
    const int width = integer_digits(frames);
    int d = all_whole(times) ? 0 : exact_decimals(times);
    for (; d <= 9; d = std::max(d + 1, 6)) {
        auto names = names_with_decimals(times, width, d);
        if (distinct(names)) return names;
    }
    throw InputError("the output times are not distinct (to 1e-9 frames)");
}

namespace {

// The folder a user names, absolute and without a trailing separator (so that it has a file name).
fs::path sequence_folder(const std::string& dir) {
    fs::path p = fs::absolute(dir).lexically_normal();
    if (p.filename().empty()) p = p.parent_path();
    return p;
}

std::string times_json(const HostModel& m, const std::vector<double>& times, const std::vector<std::string>& names,
                       const MetricBox& box, double box_scale) {
    nlohmann::json j;
    j["format"] = "vgr-ply-sequence";
    j["version"] = 1;
    j["width"] = m.config.width;
    j["height"] = m.config.height;
    j["frames"] = m.config.frames;
    j["gaussians"] = m.count;
    j["box_scale"] = box_scale;
    j["box"] = {box.axis[0], box.axis[1], box.axis[2]};
    nlohmann::json files = nlohmann::json::object();
    for (size_t k = 0; k < times.size(); ++k) files[names[k]] = times[k];
    j["times"] = files;
    return j.dump(2) + "\n";
}

}  // namespace

void write_ply_sequence(const std::string& dir, const HostModel& m, const std::vector<double>& times,
                        double box_scale, bool force) {
    const fs::path out = sequence_folder(dir);
    const bool replace = io::check_output_folder(out, force, {"times.json"}, "--ply-sequence", "a PLY sequence");
    const MetricBox box = metric_box(m.config, box_scale);
    const std::vector<std::string> names = ply_sequence_names(times, m.config.frames);
    io::StagedFolder staged(out);
    std::error_code ec;
    fs::create_directories(staged.path(), ec);
    if (ec) throw InputError("--ply-sequence: cannot create " + out.string() + ": " + ec.message());
    for (size_t k = 0; k < times.size(); ++k)
        io::write_file_atomic((staged.path() / names[k]).string(),
                              ply_bytes(ply_rows(m, times[k], box), export_comments(m, times[k], box)));
    io::write_file_atomic((staged.path() / "times.json").string(), times_json(m, times, names, box, box_scale));
    staged.commit("PLY sequence", replace);
}

}  // namespace vgr::serve
