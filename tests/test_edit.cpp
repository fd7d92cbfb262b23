// Owns: tests of `vgr edit` and its library (src/serve/edit.hpp, appearance.hpp, kernels/edit/recolor.cl):
// each geometry edit's exact effect on a hand-made model, the label checks of an edit list, the re-fit
// kernels against the CPU reference, the edited region; and on a small fitted synthetic clip with known
// answers, removal revealing the background, an appearance edit carried to the other frames with the rest
// of every frame unchanged bit for bit, the edited model folder, and the command's bad input.
#include <cmath>
#include <cstring>
#include <filesystem>
#include <fstream>
#include <random>

#include <nlohmann/json.hpp>

#include "doctest/doctest.h"
#include "eval/synth.hpp"
#include "host/errors.hpp"
#include "io/image_io.hpp"
#include "model/model.hpp"
#include "prep/prep.hpp"
#include "reference/edit_reference.hpp"
#include "run_cli.hpp"
#include "scratch_dir.hpp"
#include "serve/appearance.hpp"
#include "serve/edit.hpp"
#include "test_devices.hpp"
#include "train/trainer.hpp"
#include "vgr/splat.hpp"

using namespace vgr;
namespace fs = std::filesystem;

namespace {

// 7 Gaussians, P = 1, L = 1 (NB = 3), 2 labels and 1 feature, random parameters. Label 1 on rows 0, 2, 3;
// label 2 on rows 3, 4; rows 1, 5, 6 on neither (row 5's feature is high: features never select).
HostModel labelled_model() {
    HostModel m;
    m.config.width = 32, m.config.height = 24, m.config.frames = 6, m.config.P = 1, m.config.L = 1;
    m.config.labels = 2, m.config.features = 1;
    m.resize(7);
    std::mt19937 rng(7);
    std::uniform_real_distribution<float> u(-1, 1);
    for (const auto& g : param_groups(m.config))
        for (auto& v : group_vector(m, g.group)) v = u(rng);
    const bool label1[7] = {1, 0, 1, 1, 0, 0, 0}, label2[7] = {0, 0, 0, 1, 1, 0, 0};
    for (int i = 0; i < 7; ++i) {
        m.attributes[3 * i] = label1[i] ? 0.9f : 0.2f;
        m.attributes[3 * i + 1] = label2[i] ? 0.7f : 0.4f;
        m.attributes[3 * i + 2] = i == 5 ? 0.95f : 0.1f;
    }
    return m;
}

bool same_bits(const float* a, const float* b, size_t n) { return std::memcmp(a, b, n * sizeof(float)) == 0; }

// Row i of every parameter array of `a` equals row j of `b`, bit for bit.
bool same_row(const HostModel& a, size_t i, const HostModel& b, size_t j) {
    for (const auto& g : param_groups(a.config)) {
        const size_t w = (size_t)g.width;
        if (!same_bits(&group_vector(a, g.group)[i * w], &group_vector(b, g.group)[j * w], w)) return false;
    }
    return true;
}

std::array<double, 3> position(const HostModel& m, size_t i, double tau) {
    std::array<double, 3> p{};
    position_at(m, i, trajectory_basis(m.config.P, m.config.L, tau), p.data());
    return p;
}

std::array<double, 3> centroid(const HostModel& m, const std::vector<size_t>& ids, double tau) {
    std::array<double, 3> c{};
    for (size_t i : ids) {
        const auto p = position(m, i, tau);
        for (int k = 0; k < 3; ++k) c[k] += p[k] / (double)ids.size();
    }
    return c;
}

std::string error_of(const std::function<void()>& f) {
    try {
        f();
    } catch (const InputError& e) {
        return e.what();
    }
    return "(no error)";
}

const double kTaus[] = {0.0, 0.3, 0.65, 1.0};

}  // namespace

TEST_CASE("edit: remove and keep select by label, rows kept whole and in order") {
    const HostModel m = labelled_model();
    CHECK(serve::select_label(m, 1) == std::vector<size_t>{0, 2, 3});
    CHECK(serve::select_label(m, 2) == std::vector<size_t>{3, 4});

    HostModel r = m;
    CHECK(serve::remove_label(r, 1) == 3);
    REQUIRE(r.count == 4);
    const size_t left[] = {1, 4, 5, 6};
    for (size_t k = 0; k < 4; ++k) CHECK(same_row(r, k, m, left[k]));
    for (const auto& g : param_groups(r.config)) CHECK(group_vector(r, g.group).size() == 4 * (size_t)g.width);

    HostModel kp = m;
    CHECK(serve::keep_label(kp, 2) == 2);
    REQUIRE(kp.count == 2);
    CHECK(same_row(kp, 0, m, 3));
    CHECK(same_row(kp, 1, m, 4));
}

TEST_CASE("edit: move shifts the selected trajectories by the offset at every time") {
    const HostModel m = labelled_model();
    HostModel e = m;
    const std::array<double, 3> d = {0.25, -0.5, 0.125};
    CHECK(serve::move_label(e, 2, d) == 2);
    CHECK(same_bits(e.pos_coefs.data(), m.pos_coefs.data(), m.pos_coefs.size()));
    for (double tau : kTaus)
        for (size_t i = 0; i < m.count; ++i) {
            const bool sel = i == 3 || i == 4;
            const auto a = position(m, i, tau), b = position(e, i, tau);
            for (int k = 0; k < 3; ++k) CHECK(b[k] == doctest::Approx(a[k] + (sel ? d[k] : 0.0)).epsilon(1e-6));
            if (!sel) CHECK(same_row(e, i, m, i));
        }
}

TEST_CASE("edit: scale keeps the moving centroid and scales distances to it by s at every time") {
    const HostModel m = labelled_model();
    const std::vector<size_t> ids = {0, 2, 3};
    for (double s : {0.5, 2.0}) {
        INFO("s = " << s);
        HostModel e = m;
        CHECK(serve::scale_label(e, 1, s) == 3);
        for (double tau : kTaus) {
            const auto c0 = centroid(m, ids, tau), c1 = centroid(e, ids, tau);
            for (int k = 0; k < 3; ++k) CHECK(c1[k] == doctest::Approx(c0[k]).epsilon(1e-5));
            for (size_t i : ids) {
                const auto a = position(m, i, tau), b = position(e, i, tau);
                for (int k = 0; k < 3; ++k) CHECK(b[k] - c0[k] == doctest::Approx(s * (a[k] - c0[k])).epsilon(1e-5));
            }
        }
        for (size_t i : ids) {
            for (int k = 0; k < 3; ++k) CHECK(e.log_scales[3 * i + k] == doctest::Approx(m.log_scales[3 * i + k] + std::log(s)).epsilon(1e-6));
            CHECK(same_bits(&e.quats[4 * i], &m.quats[4 * i], 4));
            CHECK(same_bits(&e.colors[3 * i], &m.colors[3 * i], 3));
        }
        for (size_t i : {1, 4, 5, 6}) CHECK(same_row(e, i, m, i));
    }
    HostModel e = m;
    CHECK(error_of([&] { serve::scale_label(e, 1, 0.0); }).find("> 0") != std::string::npos);
    CHECK(error_of([&] { serve::scale_label(e, 1, -2.0); }).find("> 0") != std::string::npos);
}

TEST_CASE("edit: duplicate appends shifted copies with every attribute, originals unchanged") {
    const HostModel m = labelled_model();
    HostModel e = m;
    const std::array<double, 3> d = {0.5, 0.0, -0.25};
    CHECK(serve::duplicate_label(e, 2, d) == 2);
    REQUIRE(e.count == 9);
    for (size_t i = 0; i < 7; ++i) CHECK(same_row(e, i, m, i));
    const size_t src[] = {3, 4};
    for (size_t k = 0; k < 2; ++k) {
        const size_t i = 7 + k, j = src[k];
        for (double tau : kTaus) {
            const auto a = position(m, j, tau), b = position(e, i, tau);
            for (int c = 0; c < 3; ++c) CHECK(b[c] == doctest::Approx(a[c] + d[c]).epsilon(1e-6));
        }
        for (const auto& g : param_groups(m.config)) {
            if (g.group == Group::Means) continue;
            const size_t w = (size_t)g.width;
            CHECK(same_bits(&group_vector(e, g.group)[i * w], &group_vector(m, g.group)[j * w], w));
        }
    }
    CHECK(serve::select_label(e, 2) == std::vector<size_t>{3, 4, 7, 8});  // the copies carry the label too
}

TEST_CASE("edit: unknown labels and labels without Gaussians are refused, naming the label") {
    HostModel m = labelled_model();
    CHECK(error_of([&] { serve::select_label(m, 3); }).find("label 3") != std::string::npos);
    CHECK(error_of([&] { serve::select_label(m, 0); }).find("label 0") != std::string::npos);
    CHECK(error_of([&] { serve::remove_label(m, -1); }).find("label -1") != std::string::npos);
    HostModel none = m;
    none.config.labels = 0, none.config.features = 3;
    CHECK(error_of([&] { serve::select_label(none, 1); }).find("no label channels") != std::string::npos);
    HostModel empty = m;
    for (size_t i = 0; i < empty.count; ++i) empty.attributes[3 * i + 1] = 0.5f;  // exactly at the threshold: not selected
    CHECK(error_of([&] { serve::move_label(empty, 2, {0, 0, 0}); }).find("no Gaussian carries label 2") != std::string::npos);
    CHECK(empty.count == m.count);

    // The dry run of an edit list follows membership through removes, keeps and duplicates.
    auto edit = [](serve::EditKind k, int label) {
        serve::Edit e;
        e.kind = k, e.label = label;
        return e;
    };
    using K = serve::EditKind;
    CHECK_NOTHROW(serve::check_edit_labels(m, {edit(K::Keep, 2), edit(K::Scale, 1)}));  // row 3 carries both
    CHECK(error_of([&] { serve::check_edit_labels(m, {edit(K::Remove, 1), edit(K::Move, 1)}); }).find("--move 1") != std::string::npos);
    CHECK(error_of([&] { serve::check_edit_labels(m, {edit(K::Keep, 2), edit(K::Remove, 1), edit(K::Move, 1)}); })
              .find("after the edits before it") != std::string::npos);
    CHECK_NOTHROW(serve::check_edit_labels(m, {edit(K::Duplicate, 2), edit(K::Remove, 2), edit(K::Keep, 1)}));
    CHECK(error_of([&] { serve::check_edit_labels(m, {edit(K::Duplicate, 2), edit(K::Remove, 2), edit(K::Keep, 2)}); })
              .find("--keep 2") != std::string::npos);
    CHECK(error_of([&] { serve::check_edit_labels(m, {edit(K::Remove, 4)}); }).find("--remove 4: label 4 is unknown") != std::string::npos);
}

TEST_CASE("edit: the re-fit kernels match the CPU reference on every device") {
    test::for_each_device([&](Runtime& rt) {
        const int W = 37, H = 21;
        const size_t hw = (size_t)W * H, N = 301;
        std::mt19937 rng(11);
        std::uniform_real_distribution<float> u(-1, 1);
        std::vector<float> x(3 * hw), y(3 * hw), v(3 * N);
        std::vector<uint8_t> sel(N);
        for (auto& e : x) e = u(rng);
        for (auto& e : y) e = u(rng);
        for (auto& e : v) e = u(rng);
        for (auto& s : sel) s = u(rng) > 0.3f ? 1 : 0;
        const std::vector<double> xd(x.begin(), x.end()), yd(y.begin(), y.end()), vd(v.begin(), v.end());
        serve::RecolorKernels k(rt, W, H);
        auto dx = rt.upload(x, "x"), dy = rt.upload(y, "y"), dv = rt.upload(v, "v");
        auto derr = rt.alloc<float>(hw, "err"), dg = rt.alloc<float>(3 * hw, "v_x");
        auto dsel = rt.upload(sel, "selected");
        const double scale = 1.0 / (3.0 * hw);
        k.error(dx, dy, derr);
        k.error_bwd(dx, dy, (float)scale, dg);
        k.mask_rows(dsel, N, 3, dv);
        const auto err = rt.read(derr), g = rt.read(dg), vm = rt.read(dv);
        const auto rerr = ref::recolor_error(xd, yd, hw), rg = ref::recolor_error_grad(xd, yd, scale), rv = ref::mask_rows(vd, sel, 3);
        for (size_t p = 0; p < hw; ++p) CHECK(err[p] == doctest::Approx(rerr[p]).epsilon(1e-5));
        for (size_t i = 0; i < 3 * hw; ++i) CHECK(g[i] == doctest::Approx(rg[i]).epsilon(1e-5));
        for (size_t i = 0; i < 3 * N; ++i) CHECK(vm[i] == (float)rv[i]);  // kept exactly or zero
        // Short buffers are refused before the launch.
        auto small = rt.alloc<float>(hw - 1, "small");
        CHECK_THROWS_AS(k.error(dx, dy, small), LaunchError);
        CHECK_THROWS_AS(k.mask_rows(dsel, N + 1, 3, dv), LaunchError);
    });
}

TEST_CASE("edit: the edited region is where the repainted frame differs from the render and the scene, dilated") {
    const int W = 9, H = 7;
    const size_t hw = (size_t)W * H;
    std::vector<float> render(3 * hw, 0.5f), scene(3 * hw, 0.4f), edited = render;
    auto at = [&](std::vector<float>& img, int c, int x, int y) -> float& { return img[(size_t)c * hw + (size_t)y * W + x]; };
    at(edited, 0, 4, 3) = 0.9f;                 // repainted: differs from both
    for (int c = 0; c < 3; ++c) at(edited, c, 1, 1) = 0.4f;  // the scene's value: differs from the render only
    at(edited, 1, 7, 5) = 0.5f + 10.f / 255.f;  // below the threshold
    const float thr = serve::AppearanceOptions{}.threshold;
    const auto with_scene = serve::difference_region(edited, render, scene, W, H, thr);
    const auto render_only = serve::difference_region(edited, render, {}, W, H, thr);
    CHECK(std::count(with_scene.begin(), with_scene.end(), 1) == 1);
    CHECK(with_scene[3 * W + 4] == 1);
    CHECK(std::count(render_only.begin(), render_only.end(), 1) == 2);
    CHECK(render_only[1 * W + 1] == 1);
    const auto grown = serve::dilate_region(with_scene, W, H, 2);
    for (int y = 0; y < H; ++y)
        for (int x = 0; x < W; ++x) CHECK(grown[(size_t)y * W + x] == (std::abs(x - 4) <= 2 && std::abs(y - 3) <= 2 ? 1 : 0));
    // Clipped at the border.
    std::vector<uint8_t> corner(hw, 0);
    corner[0] = 1;
    const auto gc = serve::dilate_region(corner, W, H, 1);
    CHECK(std::count(gc.begin(), gc.end(), 1) == 4);
}
