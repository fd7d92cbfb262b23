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
#include "synth_fit.hpp"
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

namespace {

// A small fitted synthetic clip: `layers` at 64x48, 8 frames, prepared and fitted as in test_evaluate.cpp.
struct FittedClip {
    fs::path dir;
    eval::SynthOptions synth;
    eval::SynthScene scene;
    std::vector<eval::SynthFrame> truth;  // the written frames (colour, id mask)
};

FittedClip fit_small_clip(const fs::path& d) {
    FittedClip c;
    c.dir = d;
    c.synth.name = "layers", c.synth.width = 64, c.synth.height = 48, c.synth.frames = 8, c.synth.seed = 4;
    c.scene = eval::make_synth_scene(c.synth);
    for (int i = 0; i < c.synth.frames; ++i) c.truth.push_back(eval::render_synth_frame(c.scene, i));
    TrainConfig t = test::small_fit_config(1000);
    t.lr_attr = 1e-2f;  // labels start at 0: at the default 1e-3, 300 steps cannot bring them past 0.5
    test::synth_prep_fit(d, c.synth, t);
    return c;
}

int layer_with_role(const eval::SynthScene& s, const std::string& role) {
    for (const auto& l : s.layers)
        if (l.role == role) return l.id;
    return -1;
}

// Colour renders [T] of [3,H,W] of every frame; with flags [N], also the flags blended with the compositing
// weights [T] of [H,W] (non-zero exactly where a flagged Gaussian is drawn).
std::vector<std::vector<float>> render_frames(Runtime& rt, const HostModel& model, const std::vector<float>& flags,
                                              std::vector<std::vector<float>>* flag_maps = nullptr) {
    HostModel m = model;
    m.config.labels = 1, m.config.features = 0;
    m.attributes = flags;
    const GaussianBuffers g = upload_model(rt, m, m.count);
    SplatConfig sc;
    sc.width = m.config.width, sc.height = m.config.height, sc.C = 1;
    use_basis(sc, m.config);
    SplatCamera cam;
    cam.bg = {m.config.background[0], m.config.background[1], m.config.background[2]};
    cam.bg_depth = m.config.background_depth;
    SplatEngine engine(rt, sc);
    std::vector<std::vector<float>> out;
    for (int t = 0; t < m.config.frames; ++t) {
        engine.forward(g, cam, (float)m.config.tau(t));
        out.push_back(rt.read(engine.color()));
        if (flag_maps) flag_maps->push_back(rt.read(engine.extras()));
    }
    return out;
}

// Squared errors of planar [3,H,W] renders against 8-bit interleaved frames, pooled over frames and pixels.
struct PooledError {
    double sum = 0;
    size_t n = 0;
    void add(const std::vector<float>& a, const std::vector<uint8_t>& b, const std::function<bool(size_t)>& use) {
        const size_t hw = b.size() / 3;
        for (size_t p = 0; p < hw; ++p) {
            if (!use(p)) continue;
            for (size_t c = 0; c < 3; ++c) {
                const double d = a[c * hw + p] - b[3 * p + c] / 255.0;
                sum += d * d;
            }
            n += 3;
        }
    }
    double psnr() const { return n ? -10.0 * std::log10(std::max(sum / (double)n, 1e-12)) : 0.0; }
};

void write_planar_png(const fs::path& path, const std::vector<float>& planar, int W, int H) {
    io::Image img;
    img.width = W, img.height = H, img.channels = 3;
    img.data.resize(planar.size());
    const size_t hw = (size_t)W * H;
    for (size_t p = 0; p < hw; ++p)
        for (size_t c = 0; c < 3; ++c) img.data[3 * p + c] = std::clamp(planar[c * hw + p], 0.f, 1.f);
    io::write_png(path.string(), img);
}

void write_mask_png(const fs::path& path, const std::vector<uint8_t>& on, int W, int H) {
    io::Image img;
    img.width = W, img.height = H, img.channels = 1;
    for (uint8_t v : on) img.data.push_back(v ? 1.f : 0.f);
    io::write_png(path.string(), img);
}

nlohmann::json read_json(const fs::path& p) {
    std::ifstream in(p);
    return nlohmann::json::parse(in);
}

std::string run_ok(const std::string& args) {
    int code = 0;
    const std::string out = test::run_cli(args, &code);
    INFO(args << " -> " << out);
    REQUIRE(code == 0);
    return out;
}

std::vector<float> changed_colour_flags(const HostModel& a, const HostModel& b) {
    std::vector<float> f(a.count, 0.f);
    for (size_t i = 0; i < a.count; ++i) f[i] = same_bits(&a.colors[3 * i], &b.colors[3 * i], 3) ? 0.f : 1.f;
    return f;
}

// The fitted clip and what every check below shares.
struct Fitted {
    fs::path d;
    FittedClip clip;
    std::string fit;
    HostModel original;
    std::vector<std::vector<float>> before;  // [T] renders of the unedited model
    int W = 0, H = 0, T = 0;
};

std::vector<uint8_t> object_mask(const eval::SynthFrame& f, int id) {
    std::vector<uint8_t> m(f.mask.size());
    for (size_t p = 0; p < m.size(); ++p) m[p] = f.mask[p] == id;
    return m;
}

void check_removal(Runtime& rt, const Fitted& f) {
    const int L = layer_with_role(f.clip.scene, "leaves");  // moves far: what it hides is seen in other frames
    REQUIRE(L > 0);
    const size_t n_label = serve::select_label(f.original, L).size();
    run_ok("edit " + f.fit + " -o " + (f.d / "removed").string() + " --remove " + std::to_string(L) + " -q");
    const HostModel removed = load_model((f.d / "removed").string());
    CHECK(removed.count == f.original.count - n_label);
    const auto after = render_frames(rt, removed, std::vector<float>(removed.count, 0.f));
    eval::SynthScene without = f.clip.scene;
    without.layers.erase(std::remove_if(without.layers.begin(), without.layers.end(),
                                        [&](const eval::SynthLayer& l) { return l.id == L; }),
                         without.layers.end());
    PooledError on_before, on_after, off_before, off_after;
    for (int t = 0; t < f.T; ++t) {
        const auto& mask = f.clip.truth[t].mask;
        const auto bg = eval::render_synth_frame(without, t);  // the ground truth without the object
        auto on = [&](size_t p) { return mask[p] == L; };
        auto off = [&](size_t p) { return mask[p] != L; };
        on_before.add(f.before[t], bg.rgb, on);
        on_after.add(after[t], bg.rgb, on);
        off_before.add(f.before[t], bg.rgb, off);
        off_after.add(after[t], bg.rgb, off);
    }
    MESSAGE("remove label " << L << ": " << n_label << " of " << f.original.count << " Gaussians; over the " << on_before.n / 3
                            << " pixels it covered in the clip, PSNR against the background without it: unedited "
                            << on_before.psnr() << " dB, edited " << on_after.psnr() << " dB; elsewhere " << off_before.psnr()
                            << " -> " << off_after.psnr() << " dB");
    CHECK(on_before.n / 3 > 300);
    // Measured +4.3 dB (+5.5 before the prior ended tracks inside other masks), +3.4 and +2.8 dB on fits that
    // differ only in float rounding (Adam amplifies it: the same step code, bit-identical after one step); a
    // removal that reveals nothing gains under 1 dB (docs/RESULTS.md "Editing").
    CHECK(on_after.psnr() > on_before.psnr() + 2.0);
    CHECK(off_after.psnr() > 30.0);
}

// Recolours object `id` in frame fa's render; checks the edit reaches the other frames and nothing else moves.
void check_appearance(Runtime& rt, const Fitted& f) {
    const int id = layer_with_role(f.clip.scene, "stays");  // in view in every frame
    REQUIRE(id > 0);
    const size_t hw = (size_t)f.W * f.H;
    int fa = 0;
    size_t most = 0;
    for (int t = 0; t < f.T; ++t) {
        const auto m = object_mask(f.clip.truth[t], id);
        const size_t n = (size_t)std::count(m.begin(), m.end(), (uint8_t)1);
        if (n > most) most = n, fa = t;
    }
    const std::vector<uint8_t> mask = object_mask(f.clip.truth[fa], id);
    const float paint[3] = {0.9f, 0.25f, 0.8f};
    std::vector<float> edited = f.before[fa];
    for (size_t p = 0; p < hw; ++p)
        if (mask[p])
            for (size_t c = 0; c < 3; ++c) edited[c * hw + p] = paint[c];
    write_planar_png(f.d / "edited.png", edited, f.W, f.H);
    write_mask_png(f.d / "mask.png", mask, f.W, f.H);
    const fs::path out = f.d / "painted";
    run_ok("edit " + f.fit + " -o " + out.string() + " --appearance " + std::to_string(fa) + " " + (f.d / "edited.png").string() +
           " --mask " + (f.d / "mask.png").string() + " -q");
    const HostModel painted = load_model(out.string());
    REQUIRE(painted.count == f.original.count);
    for (const auto& g : param_groups(f.original.config)) {
        if (g.group == Group::Colors) continue;
        const auto& a = group_vector(f.original, g.group);
        CHECK_MESSAGE(same_bits(a.data(), group_vector(painted, g.group).data(), a.size()), g.name);
    }
    const std::vector<float> flags = changed_colour_flags(f.original, painted);
    const size_t n_changed = (size_t)std::count(flags.begin(), flags.end(), 1.f);
    const auto record = read_json(out / "model.json").at("fit");
    const auto& e = record.at("edits").at(0);
    CHECK(e.at("op") == "appearance");
    CHECK(e.at("region") == "mask");
    CHECK(e.at("region_pixels").get<size_t>() == most);
    CHECK(n_changed > 0);
    CHECK(n_changed <= e.at("gaussians").get<size_t>());

    // Where no re-coloured Gaussian is drawn, every frame is the same bit for bit; at the object's place in the
    // other frames the colour moves toward the paint.
    std::vector<std::vector<float>> drawn_before, drawn_after;
    const auto before = render_frames(rt, f.original, flags, &drawn_before);
    const auto after = render_frames(rt, painted, flags, &drawn_after);
    size_t untouched = 0, differing = 0;
    double dist_before = 0, dist_after = 0;
    size_t object_px = 0;
    for (int t = 0; t < f.T; ++t) {
        const auto m = object_mask(f.clip.truth[t], id);
        for (size_t p = 0; p < hw; ++p) {
            if (drawn_before[t][p] == 0.f && drawn_after[t][p] == 0.f) {
                ++untouched;
                for (size_t c = 0; c < 3; ++c) differing += before[t][c * hw + p] != after[t][c * hw + p];
            }
            if (t == fa || !m[p]) continue;
            double db = 0, da = 0;
            for (size_t c = 0; c < 3; ++c) {
                db += std::pow(before[t][c * hw + p] - paint[c], 2.0);
                da += std::pow(after[t][c * hw + p] - paint[c], 2.0);
            }
            dist_before += std::sqrt(db), dist_after += std::sqrt(da);
            ++object_px;
        }
    }
    dist_before /= (double)std::max<size_t>(object_px, 1), dist_after /= (double)std::max<size_t>(object_px, 1);
    MESSAGE("appearance edit of frame " << fa << " (" << most << " pixels of object " << id << "): " << n_changed << " of "
                                        << f.original.count << " colours re-fitted; region RMSE " << e["region_rmse_before"]
                                        << " -> " << e["region_rmse_after"] << ", outside " << e["outside_rmse_after"]
                                        << "; other frames, mean colour distance to the paint inside the object "
                                        << dist_before << " -> " << dist_after << " over " << object_px << " pixels; "
                                        << untouched << " of " << hw * f.T << " pixels drawn without a re-fitted Gaussian, "
                                        << differing << " values differ there");
    CHECK(e.at("region_rmse_after").get<double>() < 0.3 * e.at("region_rmse_before").get<double>());
    CHECK(object_px > 300);
    CHECK(dist_after < 0.5 * dist_before);
    CHECK(untouched > hw * f.T / 2);
    CHECK(differing == 0);

    // The edited model keeps its scene, and tracks like any other model.
    CHECK(fs::equivalent(fitted_scene_folder(out.string()), f.d / "scene"));
    CHECK(record.at("edited_from") == fs::absolute(f.d / "fit" / "model").lexically_normal().string());
    run_ok("track " + out.string() + " --grid 16 -o " + (f.d / "painted_tracks.csv").string() + " -q");
    CHECK(fs::exists(f.d / "painted_tracks.csv"));

    // Without a mask, the region is where the repainted frame differs from the render and the scene, dilated.
    run_ok("edit " + f.fit + " -o " + (f.d / "painted2").string() + " --appearance " + std::to_string(fa) + " " +
           (f.d / "edited.png").string() + " --steps 20 -q");
    const auto e2 = read_json(f.d / "painted2" / "model.json").at("fit").at("edits").at(0);
    const auto grown = serve::dilate_region(mask, f.W, f.H, serve::AppearanceOptions{}.dilate);
    CHECK(e2.at("region") == "differs from render and scene");
    CHECK(e2.at("steps") == 20);
    CHECK(e2.at("region_pixels").get<size_t>() == (size_t)std::count(grown.begin(), grown.end(), (uint8_t)1));
}

// Geometry edits through the command line, in command-line order, recorded in model.json.
void check_chains(const Fitted& f) {
    const size_t n1 = serve::select_label(f.original, 1).size();
    const fs::path a = f.d / "chain_a";
    run_ok("edit " + f.fit + " -o " + a.string() + " --duplicate 1 0.2,0,-0.05 --remove 1 -q");
    CHECK(load_model(a.string()).count == f.original.count - n1);  // the copies carry the label: both go
    const auto ea = read_json(a / "model.json").at("fit").at("edits");
    REQUIRE(ea.size() == 2);
    CHECK(ea[0].at("op") == "duplicate");
    CHECK(ea[0].at("gaussians") == n1);
    CHECK(ea[0].at("gaussians_after") == f.original.count + n1);
    CHECK(ea[1].at("op") == "remove");
    CHECK(ea[1].at("gaussians") == 2 * n1);
    // Edits of an edited model are appended to its record.
    const fs::path b = f.d / "chain_b";
    run_ok("edit " + a.string() + " -o " + b.string() + " --scale 2 1.5 --move 2 -0.1,0.05,0 -q");
    const auto eb = read_json(b / "model.json").at("fit").at("edits");
    REQUIRE(eb.size() == 4);
    CHECK(eb[2].at("op") == "scale");
    CHECK(eb[3].at("offset") == nlohmann::json({-0.1, 0.05, 0.0}));
    CHECK(fs::equivalent(fitted_scene_folder(b.string()), f.d / "scene"));
    // Repeated options keep their places among the others.
    const fs::path c = f.d / "chain_c";
    run_ok("edit " + f.fit + " -o " + c.string() + " --move 2 0.25,0,0 --remove 3 --move 2 0,-0.125,0 --scale 1 0.5 --move 1 0,0,0.1 -q");
    const auto ec = read_json(c / "model.json").at("fit").at("edits");
    REQUIRE(ec.size() == 5);
    const char* ops[] = {"move", "remove", "move", "scale", "move"};
    for (size_t k = 0; k < 5; ++k) CHECK(ec[k].at("op") == ops[k]);
    CHECK(ec[2].at("offset") == nlohmann::json({0.0, -0.125, 0.0}));
    CHECK(ec[4].at("label") == 1);
    CHECK(load_model(c.string()).count == f.original.count - serve::select_label(f.original, 3).size());
    // --force replaces an existing model folder.
    run_ok("edit " + f.fit + " -o " + b.string() + " --keep 3 --force -q");
    CHECK(load_model(b.string()).count == serve::select_label(f.original, 3).size());
}

void check_bad_input(const Fitted& f) {
    const fs::path bad = f.d / "bad";
    auto refused = [&](const std::string& args, const std::string& needle) {
        test::check_refused("edit " + f.fit + " -o " + bad.string() + " " + args + " -q", needle, bad);
    };
    const std::string img = (f.d / "edited.png").string(), fr = " --appearance 1 ";
    io::Image small;
    small.width = 32, small.height = 24, small.channels = 3;
    small.data.assign(32 * 24 * 3, 0.5f);
    io::write_png((f.d / "small.png").string(), small);
    write_mask_png(f.d / "empty.png", std::vector<uint8_t>((size_t)f.W * f.H, 0), f.W, f.H);
    refused("", "no edit given");
    refused("--remove 9", "label 9 is unknown");
    refused("--keep x", "'x' is not a label");
    refused("--move 1 0.1,x,0", "dx,dy,dz");
    refused("--move 1 0.1,0", "dx,dy,dz");
    refused("--duplicate 2 1,2,3,4", "dx,dy,dz");
    refused("--scale 1 0", "> 0");
    refused("--scale 1 -2", "> 0");
    refused("--scale 1 nan", "not a scale factor");
    // A missing value at the end of the line (CLI11 takes a required value even when it looks like an option).
    test::check_refused("edit " + f.fit + " -o " + bad.string() + " --move 1", "required", bad);
    test::check_refused("edit " + f.fit + " -o " + bad.string() + " --appearance 1", "required", bad);
    refused("--remove 1 --duplicate 1 0,0,0", "no Gaussian carries label 1 after the edits before it");
    refused("--appearance 99 " + img, "outside the clip");
    refused(fr + (f.d / "none.png").string(), "none.png");
    refused(fr + (f.d / "small.png").string(), "is 32x24, the model's working size is 64x48");
    refused(fr + img + " --mask " + (f.d / "small.png").string(), "32x24");
    refused(fr + img + " --mask " + (f.d / "empty.png").string(), "no non-zero pixel");
    refused("--mask " + img, "must follow the --appearance");
    refused(fr + img + " --steps 0", "--steps");
    test::check_refused("edit " + (f.d / "nothing").string() + " -o " + bad.string() + " --remove 1", "does not exist", bad);
    // An existing folder is not replaced without --force, and --force replaces only a model folder.
    fs::create_directories(f.d / "full");
    std::ofstream(f.d / "full" / "keep.txt") << "mine\n";
    test::check_refused("edit " + f.fit + " -o " + (f.d / "full").string() + " --remove 1", "not empty", f.d / "full" / "model.json");
    test::check_refused("edit " + f.fit + " -o " + (f.d / "full").string() + " --remove 1 --force", "holds no model.json",
                        f.d / "full" / "model.json");
    CHECK(fs::exists(f.d / "full" / "keep.txt"));
}

}  // namespace

TEST_CASE("edit: a fitted synthetic clip — removal reveals the background, an appearance edit reaches every frame") {
    Fitted f;
    f.d = test::scratch_dir("edit-e2e");
    f.clip = fit_small_clip(f.d);
    f.W = f.clip.synth.width, f.H = f.clip.synth.height, f.T = f.clip.synth.frames;
    f.fit = (f.d / "fit").string();
    f.original = load_model(model_folder(f.fit));
    REQUIRE(f.original.config.labels == 3);
    Runtime rt(test::test_devices().front());
    f.before = render_frames(rt, f.original, std::vector<float>(f.original.count, 0.f));
    check_removal(rt, f);
    check_appearance(rt, f);
    check_chains(f);
    check_bad_input(f);
    fs::remove_all(f.d);
}
