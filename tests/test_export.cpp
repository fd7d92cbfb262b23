// Owns: the tests of `vgr export` and src/serve/ply_export.hpp — a PLY reader of the tests' own that reads back
// exactly what the exporter computed, known answers for the metric box (positions, covariances, colours,
// opacities, rotations, --box-scale), the sequence names, and the command line end to end with its refusals.
#include <Eigen/Dense>
#include <algorithm>
#include <cmath>
#include <cstdint>
#include <cstring>
#include <filesystem>
#include <fstream>
#include <iterator>
#include <set>
#include <sstream>

#include <nlohmann/json.hpp>

#include "doctest/doctest.h"
#include "model/model.hpp"
#include "run_cli.hpp"
#include "scratch_dir.hpp"
#include "serve/ply_export.hpp"

namespace fs = std::filesystem;
using namespace vgr;

namespace {

// A small model with every part non-trivial: W != H, unnormalised quaternions, anisotropic scales, and
// trajectories in position and rotation.
HostModel hand_model() {
    HostModel m;
    m.config.width = 40;
    m.config.height = 24;
    m.config.frames = 5;
    m.config.P = 2;
    m.config.L = 1;
    m.resize(4);
    const int NB = m.config.nb();
    for (size_t i = 0; i < m.count; ++i) {
        const double d = (double)i;
        for (int k = 0; k < 3; ++k) {
            m.means[3 * i + k] = (float)(0.4 * std::sin(1.7 * d + k));
            m.colors[3 * i + k] = (float)(0.1 + 0.25 * d * (k + 1) / 3.0);
        }
        m.means[3 * i + 2] = (float)(2.0 + 0.5 * d);  // depth in front of the camera
        const float q[4] = {(float)(1.5 - 0.4 * d), (float)(0.3 + 0.5 * d), (float)(-0.6 + 0.2 * d), (float)(0.8 - 0.3 * d)};
        for (int k = 0; k < 4; ++k) m.quats[4 * i + k] = q[k];
        m.log_scales[3 * i + 0] = (float)(-2.0 - 0.3 * d);
        m.log_scales[3 * i + 1] = (float)(-3.5 + 0.2 * d);
        m.log_scales[3 * i + 2] = (float)(-4.0 - 0.1 * d);
        m.opacity_logits[i] = (float)(-1.0 + 0.8 * d);
        for (int j = 0; j < NB; ++j) {
            for (int k = 0; k < 3; ++k) m.pos_coefs[(i * NB + j) * 3 + k] = (float)(0.1 * std::cos(0.9 * d + 1.3 * j + 0.7 * k));
            for (int k = 0; k < 4; ++k) m.rot_coefs[(i * NB + j) * 4 + k] = (float)(0.3 * std::sin(1.1 * d + 0.5 * j + 0.9 * k));
        }
    }
    return m;
}

// The basis of docs/conventions.md, written out here independently of the library.
std::vector<double> basis_at(int P, int L, double tau) {
    std::vector<double> b;
    for (int j = 0; j < P; ++j) b.push_back(std::pow(tau, j + 1));
    for (int l = 1; l <= L; ++l) {
        b.push_back(std::cos(l * M_PI * tau));
        b.push_back(std::sin(l * M_PI * tau));
    }
    return b;
}

Eigen::Vector3d mean_at(const HostModel& m, size_t i, double t) {
    const auto b = basis_at(m.config.P, m.config.L, t / (m.config.frames - 1));
    Eigen::Vector3d mu;
    for (int k = 0; k < 3; ++k) {
        mu[k] = m.means[3 * i + k];
        for (size_t j = 0; j < b.size(); ++j) mu[k] += b[j] * m.pos_coefs[(i * b.size() + j) * 3 + k];
    }
    return mu;
}

// Rotation matrix of a quaternion (w, x, y, z), normalised here.
Eigen::Matrix3d rotation_of(double w, double x, double y, double z) {
    const double n = std::sqrt(w * w + x * x + y * y + z * z);
    w /= n, x /= n, y /= n, z /= n;
    Eigen::Matrix3d R;
    R << 1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y),  //
        2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x),   //
        2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y);
    return R;
}

// Sigma(t) = R S S^T R^T of Gaussian i in NDC.
Eigen::Matrix3d covariance_at(const HostModel& m, size_t i, double t) {
    const auto b = basis_at(m.config.P, m.config.L, t / (m.config.frames - 1));
    double q[4];
    for (int k = 0; k < 4; ++k) {
        q[k] = m.quats[4 * i + k];
        for (size_t j = 0; j < b.size(); ++j) q[k] += b[j] * m.rot_coefs[(i * b.size() + j) * 4 + k];
    }
    const Eigen::Matrix3d R = rotation_of(q[0], q[1], q[2], q[3]);
    Eigen::Matrix3d S = Eigen::Matrix3d::Zero();
    for (int k = 0; k < 3; ++k) S(k, k) = std::exp((double)m.log_scales[3 * i + k]);
    return R * S * S.transpose() * R.transpose();
}

// The covariance a viewer builds from a PLY row: R(rot) diag(exp(scale))^2 R(rot)^T.
Eigen::Matrix3d covariance_of_row(const float* row) {
    const Eigen::Matrix3d R = rotation_of(row[13], row[14], row[15], row[16]);
    Eigen::Matrix3d S = Eigen::Matrix3d::Zero();
    for (int k = 0; k < 3; ++k) S(k, k) = std::exp((double)row[10 + k]);
    return R * S * S.transpose() * R.transpose();
}

double relative_error(const Eigen::Matrix3d& got, const Eigen::Matrix3d& want) { return (got - want).norm() / want.norm(); }

// A binary little-endian PLY with one float-only vertex element, read by the tests' own parser.
struct PlyFile {
    std::vector<std::string> properties;
    size_t count = 0;
    std::vector<float> values;
};

PlyFile read_ply(const fs::path& path) {
    std::ifstream in(path, std::ios::binary);
    REQUIRE(in.good());
    const std::string bytes((std::istreambuf_iterator<char>(in)), std::istreambuf_iterator<char>());
    const std::string end = "end_header\n";
    const size_t at = bytes.find(end);
    REQUIRE(at != std::string::npos);
    std::istringstream header(bytes.substr(0, at));
    std::string line;
    std::getline(header, line);
    CHECK(line == "ply");
    std::getline(header, line);
    CHECK(line == "format binary_little_endian 1.0");
    PlyFile f;
    int elements = 0;
    while (std::getline(header, line)) {
        std::istringstream words(line);
        std::string kind, a, b;
        words >> kind >> a >> b;
        if (kind == "comment") continue;
        if (kind == "element") {
            CHECK(a == "vertex");
            f.count = std::stoul(b);
            ++elements;
        } else {
            REQUIRE(kind == "property");
            CHECK(a == "float");
            f.properties.push_back(b);
        }
    }
    CHECK(elements == 1);
    const size_t body = bytes.size() - at - end.size();
    REQUIRE(body == f.count * f.properties.size() * 4);
    f.values.resize(f.count * f.properties.size());
    for (size_t k = 0; k < f.values.size(); ++k) {
        const auto* p = reinterpret_cast<const unsigned char*>(bytes.data() + at + end.size() + 4 * k);
        const uint32_t bits = (uint32_t)p[0] | (uint32_t)p[1] << 8 | (uint32_t)p[2] << 16 | (uint32_t)p[3] << 24;
        std::memcpy(&f.values[k], &bits, 4);
    }
    return f;
}

const std::vector<std::string> kStandardProperties = {"x",       "y",       "z",       "nx",      "ny",     "nz",
                                                       "f_dc_0",  "f_dc_1",  "f_dc_2",  "opacity", "scale_0", "scale_1",
                                                       "scale_2", "rot_0",   "rot_1",   "rot_2",   "rot_3"};

bool same_bits(const std::vector<float>& a, const std::vector<float>& b) {
    return a.size() == b.size() && std::memcmp(a.data(), b.data(), a.size() * sizeof(float)) == 0;
}

// The file holds the standard layout and exactly the rows the exporter computes for (m, t, box_scale).
void check_file_matches(const fs::path& path, const HostModel& m, double t, double box_scale) {
    INFO(path.string() << " at t = " << t);
    const PlyFile f = read_ply(path);
    CHECK(f.properties == kStandardProperties);
    CHECK(f.count == m.count);
    CHECK(same_bits(f.values, serve::ply_rows(m, t, serve::metric_box(m.config, box_scale))));
}

}  // namespace

TEST_CASE("export: a PLY file reads back bit for bit as the rows computed in memory") {
    const fs::path d = test::scratch_dir("export-file");
    const HostModel m = hand_model();
    const double t = 2.3;
    serve::write_ply((d / "m.ply").string(), m, t, 1.0);
    check_file_matches(d / "m.ply", m, t, 1.0);
    // A different time gives different rows (the trajectories are exported, not the canonical means).
    const auto rows = serve::ply_rows(m, t, serve::metric_box(m.config, 1.0));
    CHECK(!same_bits(rows, serve::ply_rows(m, 0.0, serve::metric_box(m.config, 1.0))));
    CHECK(std::distance(fs::directory_iterator(d), fs::directory_iterator()) == 1);  // no temporary left
}

TEST_CASE("export: rows are the Gaussians at time t in the metric box") {
    const HostModel m = hand_model();
    const double t = 1.7, aspect = 40.0 / 24.0;
    for (double s : {1.0, 2.5}) {
        INFO("box scale " << s);
        const serve::MetricBox box = serve::metric_box(m.config, s);
        CHECK(box.axis[0] == doctest::Approx(s * aspect));
        CHECK(box.axis[1] == s);
        CHECK(box.axis[2] == s);
        const auto rows = serve::ply_rows(m, t, box);
        const Eigen::Matrix3d A = Eigen::Vector3d(s * aspect, s, s).asDiagonal();
        for (size_t i = 0; i < m.count; ++i) {
            INFO("Gaussian " << i);
            const float* r = &rows[i * serve::kPlyFloats];
            const Eigen::Vector3d want_pos = A * mean_at(m, i, t);
            for (int k = 0; k < 3; ++k) CHECK(r[k] == doctest::Approx(want_pos[k]).epsilon(1e-6));
            for (int k = 3; k < 6; ++k) CHECK(r[k] == 0.f);
            for (int c = 0; c < 3; ++c) CHECK(0.5 + serve::kShC0 * r[6 + c] == doctest::Approx(m.colors[3 * i + c]).epsilon(1e-6));
            CHECK(r[9] == m.opacity_logits[i]);
            const double qn = std::sqrt(r[13] * r[13] + r[14] * r[14] + r[15] * r[15] + r[16] * r[16]);
            CHECK(qn == doctest::Approx(1.0).epsilon(1e-6));
            const Eigen::Matrix3d want = A * covariance_at(m, i, t) * A.transpose();
            const Eigen::Matrix3d got = covariance_of_row(r);
            CHECK(relative_error(got, want) < 1e-5);
            CHECK(relative_error(got.inverse(), want.inverse()) < 1e-5);  // the thin axes too
        }
    }
}

TEST_CASE("export: box scale multiplies positions and scales, and a square image keeps the rotation") {
    HostModel m = hand_model();
    const double t = 3.1;
    const auto one = serve::ply_rows(m, t, serve::metric_box(m.config, 1.0));
    const auto three = serve::ply_rows(m, t, serve::metric_box(m.config, 3.0));
    for (size_t i = 0; i < m.count; ++i) {
        const float *a = &one[i * serve::kPlyFloats], *b = &three[i * serve::kPlyFloats];
        for (int k = 0; k < 3; ++k) CHECK(b[k] == doctest::Approx(3.0 * a[k]).epsilon(1e-6));
        // The same shape three times larger: covariance x 9.
        CHECK(relative_error(covariance_of_row(b), 9.0 * covariance_of_row(a)) < 1e-5);
    }
    // W == H: the box is isotropic, the exported rotation is q(t) itself (up to sign), the scales log s + log_scales.
    m.config.width = m.config.height = 32;
    const auto sq = serve::ply_rows(m, t, serve::metric_box(m.config, 2.0));
    const auto b = trajectory_basis(m.config.P, m.config.L, m.config.tau(t));
    for (size_t i = 0; i < m.count; ++i) {
        const float* r = &sq[i * serve::kPlyFloats];
        const GaussianPose p = pose_at(m, i, b);
        const double sign = p.q[0] < 0 ? -1.0 : 1.0;
        for (int k = 0; k < 4; ++k) CHECK(r[13 + k] == doctest::Approx(sign * p.q[k]).epsilon(1e-6));
        for (int k = 0; k < 3; ++k) CHECK(r[10 + k] == doctest::Approx(m.log_scales[3 * i + k] + std::log(2.0)).epsilon(1e-6));
    }
}

TEST_CASE("export: sequence file names are distinct and sort as the times do") {
    CHECK(serve::ply_sequence_names({0, 1, 12}, 30) == std::vector<std::string>{"frame_00000.ply", "frame_00001.ply", "frame_00012.ply"});
    CHECK(serve::ply_sequence_names({0, 0.5, 1}, 30) == std::vector<std::string>{"t_00000.0.ply", "t_00000.5.ply", "t_00001.0.ply"});
    CHECK(serve::ply_sequence_names({2.25, 2.5}, 30) == std::vector<std::string>{"t_00002.25.ply", "t_00002.50.ply"});
    CHECK(serve::ply_sequence_names({0, 1 / 3.0, 2 / 3.0}, 30) ==
          std::vector<std::string>{"t_00000.000000.ply", "t_00000.333333.ply", "t_00000.666667.ply"});
    CHECK(serve::ply_sequence_names({1, 1 + 1e-7}, 30) == std::vector<std::string>{"t_00001.0000000.ply", "t_00001.0000001.ply"});
    CHECK(serve::ply_sequence_names({3}, 200000) == std::vector<std::string>{"frame_000003.ply"});
    std::vector<double> fine;
    for (int k = 0; k <= 1200; ++k) fine.push_back(k * 0.01);  // 0.01 steps accumulate rounding in parse_times too
    const auto names = serve::ply_sequence_names(fine, 13);
    CHECK(std::is_sorted(names.begin(), names.end()));
    CHECK(std::set<std::string>(names.begin(), names.end()).size() == names.size());
    CHECK(names[250] == "t_00002.50.ply");
    CHECK_THROWS_AS(serve::ply_sequence_names({1, 1}, 5), InputError);
}

TEST_CASE("export: the command line writes a PLY, a sequence with times.json, and refuses bad input") {
    const fs::path d = test::scratch_dir("export-cli");
    const HostModel m = hand_model();
    save_model((d / "fit" / "model").string(), m);
    const std::string fit = (d / "fit").string();
    int code = 0;

    std::string out = test::run_cli("export " + fit + " --ply " + (d / "one.ply").string() + " --time 2.5", &code);
    INFO(out);
    REQUIRE(code == 0);
    CHECK(out.find("export: 4 Gaussians") != std::string::npos);
    CHECK(std::count(out.begin(), out.end(), '\n') == 1);
    check_file_matches(d / "one.ply", m, 2.5, 1.0);

    // The model/ folder itself, the default time, -q.
    out = test::run_cli("export " + fit + "/model --ply " + (d / "zero.ply").string() + " -q", &code);
    REQUIRE(code == 0);
    CHECK(out.empty());
    check_file_matches(d / "zero.ply", m, 0.0, 1.0);

    // A fractional sequence with a box scale: nine files named by time, and times.json.
    out = test::run_cli("export " + fit + " --ply-sequence " + (d / "seq").string() + " --times 0:4:0.5 --box-scale 2 -q", &code);
    REQUIRE(code == 0);
    std::ifstream tj(d / "seq" / "times.json");
    const nlohmann::json j = nlohmann::json::parse(tj);
    CHECK(j["format"] == "vgr-ply-sequence");
    CHECK(j["box_scale"] == 2.0);
    REQUIRE(j["times"].size() == 9);
    CHECK(j["times"]["t_00002.5.ply"] == 2.5);
    for (const auto& [name, time] : j["times"].items()) check_file_matches(d / "seq" / name, m, time.get<double>(), 2.0);
    CHECK(std::distance(fs::directory_iterator(d / "seq"), fs::directory_iterator()) == 10);

    // Whole frames: frame_NNNNN.ply.
    out = test::run_cli("export " + fit + " --ply-sequence " + (d / "ints").string() + " --times 1:3 -q", &code);
    REQUIRE(code == 0);
    for (int t = 1; t <= 3; ++t) check_file_matches(d / "ints" / ("frame_0000" + std::to_string(t) + ".ply"), m, t, 1.0);

    // A non-empty folder is refused; --force replaces only a PLY sequence (a folder holding times.json).
    fs::create_directories(d / "full");
    std::ofstream(d / "full" / "keep.txt") << "x";
    const std::string full = " --ply-sequence " + (d / "full").string() + " --times 1";
    test::check_refused("export " + fit + full, "--force", d / "full" / "frame_00001.ply");
    test::check_refused("export " + fit + full + " --force", "--force replaces only a PLY sequence", d / "full" / "frame_00001.ply");
    CHECK(fs::exists(d / "full" / "keep.txt"));
    std::ofstream(d / "full" / "times.json") << "{}";
    out = test::run_cli("export " + fit + full + " --force -q", &code);
    REQUIRE(code == 0);
    CHECK(!fs::exists(d / "full" / "keep.txt"));
    check_file_matches(d / "full" / "frame_00001.ply", m, 1.0, 1.0);

    // Bad input: one line, non-zero exit, nothing written.
    std::ofstream(d / "afile") << "x";
    const fs::path bad = d / "bad.ply", badseq = d / "badseq";
    const std::string ply = " --ply " + bad.string(), seq = " --ply-sequence " + badseq.string();
    auto refused = [&](const std::string& args, const std::string& needle, const fs::path& target) {
        test::check_refused("export " + args, needle, target);
    };
    refused((d / "nothing").string() + ply, "nothing", bad);
    refused(fit + ply + " --time 4.5", "--time", bad);
    refused(fit + ply + " --time 7", "--time", bad);
    refused(fit + ply + " --time abc", "--time", bad);
    refused(fit + ply + " --time 1:3", "--time", bad);
    refused(fit + seq + " --times 0:x", "--times", badseq);
    refused(fit + seq + " --times 3:1", "--times", badseq);
    refused(fit + seq + " --times 0:9", "--times", badseq);
    refused(fit + seq + " --times 0:4:0", "--times", badseq);
    refused(fit + ply + seq, "exactly one", bad);
    CHECK(!fs::exists(badseq));
    refused(fit, "exactly one", bad);
    refused(fit + " --ply " + (d / "bad.txt").string(), ".ply", d / "bad.txt");
    refused(fit + ply + " --box-scale 0", "--box-scale", bad);
    refused(fit + ply + " --times 0:2", "--times", bad);
    refused(fit + seq + " --time 2", "--time", badseq);
    refused(fit + " --ply " + (d / "afile" / "x.ply").string(), "afile", d / "afile" / "x.ply");
    refused(fit + " --ply-sequence " + (d / "afile" / "s").string(), "afile", d / "afile" / "s");
    refused(fit + " --ply-sequence " + (d / "afile").string(), "not a folder", d / "afile" / "times.json");
    // Nothing half-written anywhere: no temporaries beside the outputs.
    for (const auto& e : fs::directory_iterator(d)) CHECK(e.path().filename().string()[0] != '.');
    for (const auto& e : fs::directory_iterator(d)) CHECK(e.path().filename().string().find(".tmp") == std::string::npos);
}
