// Owns: the splatting engine's correctness tests — device forward maps, tile lists and gradients of every
// parameter against the double-precision CPU reference, on hard random scenes, on every device.
#include "splat/random_gaussians.hpp"
#include "splat_scene.hpp"
#include "test_devices.hpp"

using namespace vgr;
using namespace vgr::test;

namespace {

struct Case {
    std::string name;
    ref::SceneSpec spec;
    ref::Camera cam;
    bool depth_detached = false;
    int record_groups = 0;  // SplatConfig::record_groups
    int att_first = 0, att_count = 0;  // SplatConfig::attached_first, attached_count
};

Case make_case(const char* name, int n, int W, int H, int P, int L, int C, uint32_t seed, bool view, double tau) {
    Case c;
    c.name = name;
    c.spec.n = n;
    c.spec.width = W;
    c.spec.height = H;
    c.spec.P = P;
    c.spec.L = L;
    c.spec.C = C;
    c.spec.seed = seed;
    c.spec.tau = tau;
    c.cam.width = W;
    c.cam.height = H;
    c.cam.bg[0] = 0.25;
    c.cam.bg[1] = 0.5;
    c.cam.bg[2] = 0.75;
    c.cam.bg_depth = 1.0;
    if (view) {  // a small rotation about y and a shift: a novel-view camera
        const double a = 0.05, ca = (double)(float)std::cos(a), sa = (double)(float)std::sin(a);
        const double R[9] = {ca, 0, sa, 0, 1, 0, -sa, 0, ca};
        for (int i = 0; i < 9; ++i) c.cam.Rv[i] = R[i];
        c.cam.tv[0] = 0.03125;
        c.cam.tv[2] = 0.0625;
    }
    return c;
}

// The reference side of a case, computed once for every device and variant.
struct Expected {
    ref::Gaussians g;
    ref::Forward fr;
    ref::Upstream up;
    ref::Grads rg;
};

Expected expected(const Case& cs) {
    Expected e;
    e.g = ref::random_scene(cs.spec, cs.cam);
    e.fr = ref::render(e.g, cs.cam, cs.spec.tau);
    e.up = random_upstream(cs.spec.width, cs.spec.height, cs.spec.C, cs.spec.seed + 101);
    e.rg = ref::vjp(e.g, cs.cam, cs.spec.tau, e.up, cs.depth_detached, cs.att_first, cs.att_count);
    return e;
}

void check_case(Runtime& rt, const Case& cs, const Expected& ex, RasterVariant variant, GradReduce reduce,
                int lanes = 0) {
    const std::string vname = std::string(variant == RasterVariant::Tile ? "tile (" + (lanes ? std::to_string(lanes) : std::string("the device's")) + " lanes)" : "pixel") +
                              (reduce == GradReduce::Atomic ? ", atomic" : ", records");
    INFO("scene " << cs.name << ", " << vname << " rasterizer");
    const auto& g = ex.g;
    const auto& fr = ex.fr;
    const auto& up = ex.up;
    const auto& rg = ex.rg;
    const double tau = cs.spec.tau;

    SplatConfig cfg{cs.spec.width, cs.spec.height, cs.spec.P, cs.spec.L, cs.spec.C, variant, reduce};
    cfg.depth_detached = cs.depth_detached;
    cfg.record_groups = cs.record_groups;
    cfg.attached_first = cs.att_first;
    cfg.attached_count = cs.att_count;
    cfg.tile_lanes = lanes;
    cfg.Lr = cs.spec.Lr;
    SplatEngine eng(rt, cfg);
    if (reduce == GradReduce::Records && cs.record_groups > 0) CHECK(eng.record_groups() == cs.record_groups);
    auto params = upload_scene(rt, g, cfg);
    const auto cam = to_device_camera(cs.cam);
    eng.forward(params, cam, (float)tau);

    // Tile lists and counts: exactly equal.
    const auto lists = eng.tile_lists();
    REQUIRE(lists.size() == fr.tile_lists.size());
    size_t entries = 0, mismatched = 0;
    for (size_t t = 0; t < lists.size(); ++t) {
        entries += fr.tile_lists[t].size();
        std::vector<int> dl(lists[t].begin(), lists[t].end());
        if (dl != fr.tile_lists[t]) ++mismatched;
    }
    CHECK(mismatched == 0);
    CHECK(eng.intersections() == entries);
    const size_t hw = (size_t)cfg.width * cfg.height;
    MESSAGE(cs.name << " (" << vname << "): " << g.n << " Gaussians, " << entries << " intersections, "
                    << (double)entries / (double)lists.size() << " entries per tile, backward batch "
                    << eng.backward_batch());
    {
        const auto nc = rt.read(eng.n_contrib());
        size_t diff = 0;
        for (size_t i = 0; i < hw; ++i) diff += nc[i] != (uint32_t)fr.n_contrib[i];
        CHECK(diff == 0);
    }

    // Forward maps.
    std::string freport = "forward max abs error:";
    auto fwd = [&](const char* what, const std::vector<double>& r, const Buffer<float>& b, double tol) {
        const auto d = compare(r, rt.read(b));
        INFO(std::string(what) << ": max abs " << d.max_abs << " at " << d.worst << ", rel l2 " << d.rel_l2);
        CHECK(d.max_abs <= tol);
        freport += std::string(" ") + what + " " + std::to_string(d.max_abs);
    };
    fwd("color", fr.image.color, eng.color(), 5e-5);
    fwd("depth", fr.image.depth, eng.depth(), 5e-5);
    fwd("alpha", fr.image.alpha, eng.alpha(), 5e-5);
    if (cfg.C > 0) fwd("extras", fr.image.extras, eng.extras(), 5e-5);

    MESSAGE(freport);

    // Gradients from random upstream gradients.
    RenderGrads dup = RenderGrads::allocate(rt, cfg);
    rt.write(dup.color, to_f(up.color));
    rt.write(dup.depth, to_f(up.depth));
    rt.write(dup.alpha, to_f(up.alpha));
    rt.write(dup.extras, to_f(up.extras));
    auto grads = GaussianBuffers::allocate(rt, cfg, (size_t)g.n, "grad");
    auto g2d = rt.alloc<float>((size_t)g.n, "grad2d_norm");
    eng.backward(params, dup, grads, g2d);
    std::string report = "gradient rel l2:";
    auto bwd = [&](const char* what, const std::vector<double>& r, const Buffer<float>& b, double tol) {
        const auto d = compare(r, rt.read(b));
        INFO("v_" << std::string(what) << ": rel l2 " << d.rel_l2 << ", max abs " << d.max_abs << " at " << d.worst << " (ref norm "
                  << d.ref_norm << ")");
        CHECK(d.rel_l2 <= tol);
        report += std::string(" v_") + what + " " + std::to_string(d.rel_l2);
    };
    bwd("means", rg.means, grads.means, 1e-4);
    bwd("quats", rg.quats, grads.quats, 1e-4);
    bwd("log_scales", rg.log_scales, grads.log_scales, 1e-4);
    bwd("opacity_logits", rg.opacity_logits, grads.opacity_logits, 1e-4);
    bwd("colors", rg.colors, grads.colors, 2e-5);
    bwd("pos_coefs", rg.pos_coefs, grads.pos_coefs, 1e-4);
    bwd("rot_coefs", rg.rot_coefs, grads.rot_coefs, 1e-4);
    if (cfg.C > 0) bwd("extras", rg.extras, grads.extras, 2e-5);
    bwd("grad2d_norm", rg.grad2d_norm, g2d, 1e-4);

    MESSAGE(report);
    // Accumulation adds exactly the same gradients again.
    eng.backward(params, dup, grads, g2d, true);
    const auto once = rt.read(grads.colors);
    std::vector<double> twice(rg.colors.size());
    for (size_t i = 0; i < twice.size(); ++i) twice[i] = 2.0 * rg.colors[i];
    CHECK(compare(twice, once).rel_l2 <= 1e-4);
}

// Both rasterizer variants (wherever the device supports them), each with both gradient reductions.
void check_case(Runtime& rt, const Case& cs, const Expected& ex) {
    for (auto v : {RasterVariant::Pixel, RasterVariant::Tile}) {
        if (!raster_variant_supported(rt.device(), v, cs.spec.C)) {
            MESSAGE("skipping the " << std::string(v == RasterVariant::Tile ? "tile" : "pixel") << " rasterizer on "
                                    << rt.device().label() << " (known driver bug, docs/devices.md)");
            continue;
        }
        for (auto r : {GradReduce::Records, GradReduce::Atomic}) check_case(rt, cs, ex, v, r);
    }
}

}  // namespace

TEST_CASE("splat: device forward, tile lists and gradients match the reference (C = 3)") {
    const auto c = make_case("128x96, 2500 Gaussians, P=2 L=1 C=3", 2500, 128, 96, 2, 1, 3, 11, false, 0.37);
    const auto ex = expected(c);
    for_each_device([&](Runtime& rt) { check_case(rt, c, ex); });
}

TEST_CASE("splat: non-square image, no extra channels, full P=L=8 trajectories, moved camera") {
    const auto c = make_case("200x72, 3000 Gaussians, P=8 L=8 C=0, view", 3000, 200, 72, 8, 8, 0, 23, true, 0.81);
    const auto ex = expected(c);
    for_each_device([&](Runtime& rt) { check_case(rt, c, ex); });
}

TEST_CASE("splat: a rotation with fewer Fourier terms (Lr) than the position matches the reference") {
    // P = 8, L = 7, Lr = 1: rot_coefs [N, 10, 4] against pos_coefs [N, 22, 3], the rotation's basis the
    // position's first 10 values. Both trajectory sums run their vector passes and their tails (22 = 2 x 8
    // + 6 in traj_sum3, 10 = 2 x 4 + 2 in traj_sum4).
    auto c = make_case("120x80, 1200 Gaussians, P=8 L=7 Lr=1 C=2", 1200, 120, 80, 8, 7, 2, 31, false, 0.43);
    c.spec.Lr = 1;
    const auto ex = expected(c);
    for_each_device([&](Runtime& rt) {
        check_case(rt, c, ex);
        SplatConfig bad{120, 80, 8, 7, 2};
        bad.Lr = 8;
        CHECK_THROWS_WITH_AS(SplatEngine(rt, bad), doctest::Contains("rotation's Fourier terms"), InputError);
    });
}

TEST_CASE("splat: depth detached — the depth map's gradient reaches each Gaussian's depth only") {
    auto c = make_case("96x64, 1500 Gaussians, P=2 L=2 C=2, depth detached", 1500, 96, 64, 2, 2, 2, 23, false, 0.61);
    c.depth_detached = true;
    const auto ex = expected(c);
    // Against the reference's full derivative, with an upstream on the depth map only: every array but the
    // depth (z) columns gets nothing, and the z columns get exactly the full derivative (z moves the blended
    // depth values, not the weights).
    ref::Upstream only_depth = ex.up;
    std::fill(only_depth.color.begin(), only_depth.color.end(), 0.0);
    std::fill(only_depth.alpha.begin(), only_depth.alpha.end(), 0.0);
    std::fill(only_depth.extras.begin(), only_depth.extras.end(), 0.0);
    const auto full = ref::vjp(ex.g, c.cam, c.spec.tau, only_depth, false);
    const auto det = ref::vjp(ex.g, c.cam, c.spec.tau, only_depth, true);
    double zmax = 0, other = 0, full_other = 0;
    for (size_t i = 0; i < det.means.size(); ++i) {
        if (i % 3 == 2) {
            CHECK(det.means[i] == doctest::Approx(full.means[i]).epsilon(1e-12));
            zmax = std::max(zmax, std::abs(det.means[i]));
        } else {
            other = std::max(other, std::abs(det.means[i]));
            full_other = std::max(full_other, std::abs(full.means[i]));
        }
    }
    for (double v : det.opacity_logits) other = std::max(other, std::abs(v));
    for (double v : det.log_scales) other = std::max(other, std::abs(v));
    MESSAGE("depth-only upstream: max |v_z| " << zmax << ", detached max |v_xy, v_opacity, v_scale| " << other
                                              << " (full: max |v_xy| " << full_other << ")");
    CHECK(zmax > 0);
    CHECK(other == 0.0);
    CHECK(full_other > 0);
    for_each_device([&](Runtime& rt) { check_case(rt, c, ex); });
}

TEST_CASE("splat: 32 extra channels") {
    const auto c = make_case("72x56, 1200 Gaussians, P=3 L=2 C=32", 1200, 72, 56, 3, 2, 32, 5, false, 0.0);
    const auto ex = expected(c);
    for_each_device([&](Runtime& rt) { check_case(rt, c, ex); });
}

TEST_CASE("splat: attached extra channels — their gradient reaches the weights, as the reference's") {
    auto c = make_case("96x64, 1500 Gaussians, P=2 L=2 C=5, channels 2-4 attached", 1500, 96, 64, 2, 2, 5, 31, false, 0.45);
    c.att_first = 2;
    c.att_count = 3;
    const auto ex = expected(c);
    // The attachment changes the reference's gradients (else the device check below says nothing about it).
    const auto detached = ref::vjp(ex.g, c.cam, c.spec.tau, ex.up, false);
    double diff = 0;
    for (size_t i = 0; i < detached.opacity_logits.size(); ++i)
        diff = std::max(diff, std::abs(detached.opacity_logits[i] - ex.rg.opacity_logits[i]));
    CHECK(diff > 1e-3);
    for_each_device([&](Runtime& rt) { check_case(rt, c, ex); });
}

TEST_CASE("splat: gradient records split in 3 buffers by channel groups") {
    auto c = make_case("72x56, 1200 Gaussians, P=3 L=2 C=32, 3 record groups", 1200, 72, 56, 3, 2, 32, 5, false, 0.0);
    c.record_groups = 3;  // 11, 11 and 10 channels
    const auto ex = expected(c);
    for_each_device([&](Runtime& rt) { check_case(rt, c, ex); });
}

// A forward at tau and a backward of random upstream gradients (from `seed`): the forward's maps, then every
// gradient buffer, read back; *groups <- the record groups the engine used.
std::vector<std::vector<float>> maps_and_grads(Runtime& rt, const SplatConfig& sc, const HostGaussians& host, float tau,
                                               uint32_t seed = 5, int* groups = nullptr) {
    SplatEngine eng(rt, sc);
    auto params = upload(rt, sc, host, "g");
    eng.forward(params, SplatCamera{}, tau);
    std::vector<std::vector<float>> out = {rt.read(eng.color()), rt.read(eng.depth()), rt.read(eng.alpha()),
                                           rt.read(eng.extras())};
    RenderGrads up = RenderGrads::allocate(rt, sc);
    const size_t hw = (size_t)sc.width * sc.height;
    std::mt19937 rng(seed);
    std::uniform_real_distribution<float> u(-1, 1);
    auto fill = [&](Buffer<float>& b, size_t n) {
        std::vector<float> v(n);
        for (auto& x : v) x = u(rng);
        rt.write(b, v);
    };
    fill(up.color, 3 * hw), fill(up.depth, hw), fill(up.alpha, hw), fill(up.extras, (size_t)sc.C * hw);
    auto grads = GaussianBuffers::allocate(rt, sc, host.n, "grad");
    auto g2d = rt.alloc<float>(host.n, "g2d");
    eng.backward(params, up, grads, g2d);
    if (groups) *groups = eng.record_groups();
    for (const Buffer<float>* b : {&grads.means, &grads.quats, &grads.log_scales, &grads.opacity_logits, &grads.colors,
                                   &grads.pos_coefs, &grads.rot_coefs, &grads.extras, &g2d})
        out.push_back(rt.read(*b));
    return out;
}

TEST_CASE("splat: records past the device's largest allocation are split, with the same gradients bit for bit") {
    SplatConfig sc;
    sc.width = 96, sc.height = 64, sc.C = 20, sc.P = 2, sc.L = 1;
    sc.grad_reduce = GradReduce::Records;
    const auto host = random_gaussians(sc, 3000, 9);
    for (auto info : test::test_devices()) {
        // One engine with the device's limit, one with a limit that [M, 30] records pass but [M, 10 + 7] do not.
        std::vector<std::vector<float>> got[2];
        int groups[2] = {0, 0};
        for (int k = 0; k < 2; ++k) {
            if (k == 1) {
                Runtime probe(info);
                SplatEngine e0(probe, sc);
                auto p0 = upload(probe, sc, host, "g");
                e0.forward(p0, SplatCamera{}, 0.3f);
                const size_t m = e0.intersections();
                info.max_alloc_bytes = (unsigned long long)(m * 1.6) * 4 * 17;  // above 1.5 m rows of 17 floats
            }
            Runtime rt(info);
            got[k] = maps_and_grads(rt, sc, host, 0.3f, 3, &groups[k]);
        }
        MESSAGE("record groups: " << groups[0] << " with the device's limit, " << groups[1] << " with the small one");
        CHECK(groups[0] == 1);
        CHECK(groups[1] == 3);  // 2 groups of 10 channels need 20 floats a row, 3 groups of 7 need 17
        CHECK(got[0] == got[1]);
    }
}

double abs_sum(const std::vector<float>& v) {
    double s = 0;
    for (float x : v) s += std::fabs(x);
    return s;
}

TEST_CASE("splat: records summed apart give the gradients of the inline sums, bit for bit") {
    SplatConfig base;
    base.width = 80, base.height = 56, base.C = 6, base.P = 2, base.L = 1;
    base.grad_reduce = GradReduce::Records;
    base.attached_first = 4, base.attached_count = 1;
    const auto host = random_gaussians(base, 2500, 17);
    for_each_device([&](Runtime& rt) {
        for (const auto raster : {RasterVariant::Pixel, RasterVariant::Tile}) {
            if (!raster_variant_supported(rt.device(), raster, base.C)) continue;
            for (const int groups : {1, 3}) {
                INFO((raster == RasterVariant::Tile ? "tile" : "pixel") << " rasterizer, " << groups << " record groups");
                std::vector<std::vector<float>> got[2];
                for (const auto sum : {RecordSum::Inline, RecordSum::Apart}) {
                    SplatConfig sc = base;
                    sc.raster = raster, sc.record_groups = groups, sc.record_sum = sum;
                    CHECK(SplatEngine(rt, sc).record_sum() == sum);
                    got[sum == RecordSum::Apart] = maps_and_grads(rt, sc, host, 0.6f);
                }
                CHECK(got[0] == got[1]);
                CHECK(abs_sum(got[0][4]) > 0);  // the means' gradients are not all zero
            }
        }
    });
}

TEST_CASE("splat: the tile rasterizer's 8- and 16-lane row segments give the same maps bit for bit, the same gradients") {
    // Both lane widths against the reference, then against each other (a device picks one; both must be right).
    // The forward is the same bit for bit; the backward sums an entry's segments into one accumulator per
    // lane (registers, lanes.h), so the two widths add the same terms in another order: to 1e-5 of the largest.
    auto c = make_case("72x40, 1200 Gaussians, P=2 L=1 C=3, channel 1 attached", 1200, 72, 40, 2, 1, 3, 41, false, 0.55);
    c.att_first = 1;
    c.att_count = 1;
    const auto ex = expected(c);
    SplatConfig base{c.spec.width, c.spec.height, c.spec.P, c.spec.L, c.spec.C, RasterVariant::Tile, GradReduce::Records};
    base.attached_first = 1, base.attached_count = 1;
    const auto host = random_gaussians(base, 3000, 23);
    for_each_device([&](Runtime& rt) {
        if (!raster_variant_supported(rt.device(), RasterVariant::Tile, base.C)) return;
        std::vector<std::vector<float>> got[2];
        for (const int lanes : {8, 16}) {
            check_case(rt, c, ex, RasterVariant::Tile, GradReduce::Records, lanes);
            SplatConfig sc = base;
            sc.tile_lanes = lanes;
            got[lanes == 16] = maps_and_grads(rt, sc, host, 0.4f);
        }
        for (size_t k = 0; k < 4; ++k) CHECK(got[0][k] == got[1][k]);  // colour, depth, alpha, extras
        for (size_t k = 4; k < got[0].size(); ++k) {
            REQUIRE(got[0][k].size() == got[1][k].size());
            float scale = 0.f, worst = 0.f;
            for (size_t i = 0; i < got[0][k].size(); ++i) {
                scale = std::max(scale, std::fabs(got[0][k][i]));
                worst = std::max(worst, std::fabs(got[0][k][i] - got[1][k][i]));
            }
            INFO("gradient array " << k << ": largest " << scale << ", largest difference " << worst);
            CHECK(worst <= 1e-5f * scale);
        }
        CHECK(abs_sum(got[0][4]) > 0);
    });
}

TEST_CASE("splat: empty scene and fully culled scene render the background") {
    for_each_device([&](Runtime& rt) {
        SplatConfig cfg{40, 24, 1, 1, 2};
        SplatEngine eng(rt, cfg);
        SplatCamera cam;
        cam.bg = {0.1f, 0.2f, 0.3f};
        auto params = GaussianBuffers::allocate(rt, cfg, 4, "empty");
        for (size_t n : {size_t(0), size_t(4)}) {  // 4 Gaussians at z = 0: all culled by the near plane
            params.count = n;
            eng.forward(params, cam, 0.5f);
            CHECK(eng.intersections() == 0);
            const auto col = rt.read(eng.color());
            CHECK(col[0] == doctest::Approx(0.1));
            CHECK(col[40 * 24] == doctest::Approx(0.2));
            CHECK(rt.read(eng.alpha())[5] == 0.0f);
            CHECK(rt.read(eng.depth())[7] == 1.0f);
            auto up = RenderGrads::allocate(rt, cfg);
            rt.fill(up.color, 1.0f);
            auto grads = GaussianBuffers::allocate(rt, cfg, 4, "g");
            auto g2d = rt.alloc<float>(4, "g2d");
            grads.count = n;
            eng.backward(params, up, grads, g2d);
            for (float v : rt.read(grads.means)) CHECK(v == 0.0f);
        }
    });
}

TEST_CASE("splat: renders without a count read-back match the synchronised one, overflow grows the capacity") {
    for_each_device([&](Runtime& rt) {
        SplatConfig cfg{96, 64, 2, 1, 0};
        SplatEngine eng(rt, cfg);
        SplatCamera cam;
        auto h = random_gaussians(cfg, 1500, 3);
        auto params = upload(rt, cfg, h, "a");
        eng.forward(params, cam, 0.3f);  // first render: exact count
        const auto first = rt.read(eng.color());
        const size_t m = eng.intersections();
        eng.forward(params, cam, 0.3f);  // same size: capacity kept, count read asynchronously
        CHECK(rt.read(eng.color()) == first);
        CHECK(eng.intersections() == m);
        CHECK(eng.overflows() == 0);
        // Same count of bigger Gaussians: more intersections than the capacity holds.
        for (auto& s : h.log_scales) s += 1.0f;
        auto big = upload(rt, cfg, h, "b");
        eng.forward(big, cam, 0.3f);
        const size_t m2 = eng.intersections();
        CHECK(m2 > m);
        CHECK(eng.overflows() == 1);
        eng.forward(big, cam, 0.3f);  // grown: complete again
        const auto grown = rt.read(eng.color());
        eng.sync_next();
        eng.forward(big, cam, 0.3f);
        CHECK(rt.read(eng.color()) == grown);
        CHECK(eng.overflows() == 1);
    });
}
