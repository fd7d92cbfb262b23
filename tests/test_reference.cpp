// Self-checks of the CPU reference (src/reference/): finite differences of vjp(), hand-computed projection
// and compositing, the detached-extras rule, and the random scene generator.
#include "doctest/doctest.h"

#include "reference/random_scene.hpp"
#include "reference/splat_reference.hpp"

#include <algorithm>
#include <cmath>
#include <cstring>
#include <random>
#include <stdexcept>
#include <string>
#include <vector>

using namespace vgr::ref;

namespace {

Image random_upstream(int W, int H, int C, uint32_t seed) {
    std::mt19937 eng(seed);
    auto u = [&]() { return 2.0 * (eng() / 4294967296.0) - 1.0; };
    Image up;
    up.width = W;
    up.height = H;
    up.C = C;
    const size_t plane = static_cast<size_t>(W) * H;
    up.color.resize(3 * plane);
    up.depth.resize(plane);
    up.alpha.resize(plane);
    up.extras.resize(C * plane);
    for (double& x : up.color) x = u();
    for (double& x : up.depth) x = u();
    for (double& x : up.alpha) x = u();
    for (double& x : up.extras) x = u();
    return up;
}

Image zero_like(const Image& im) {
    Image z = im;
    std::fill(z.color.begin(), z.color.end(), 0.0);
    std::fill(z.depth.begin(), z.depth.end(), 0.0);
    std::fill(z.alpha.begin(), z.alpha.end(), 0.0);
    std::fill(z.extras.begin(), z.extras.end(), 0.0);
    return z;
}

Camera make_camera(int W, int H) {
    Camera cam;
    cam.width = W;
    cam.height = H;
    return cam;
}

// Row-major rotation about the unit axis (ax, ay, az) by angle t.
void set_rotation(Camera& cam, double ax, double ay, double az, double t) {
    const double n = std::sqrt(ax * ax + ay * ay + az * az);
    ax /= n, ay /= n, az /= n;
    const double c = std::cos(t), s = std::sin(t), C = 1 - c;
    const double R[9] = {c + ax * ax * C,      ax * ay * C - az * s, ax * az * C + ay * s,
                         ay * ax * C + az * s, c + ay * ay * C,      ay * az * C - ax * s,
                         az * ax * C - ay * s, az * ay * C + ax * s, c + az * az * C};
    std::memcpy(cam.Rv, R, sizeof R);
}

struct ArrayRef {
    const char* name;
    std::vector<double> Gaussians::*param;
    std::vector<double> Grads::*grad;
};

const ArrayRef kArrays[] = {
    {"means", &Gaussians::means, &Grads::means},
    {"quats", &Gaussians::quats, &Grads::quats},
    {"log_scales", &Gaussians::log_scales, &Grads::log_scales},
    {"opacity_logits", &Gaussians::opacity_logits, &Grads::opacity_logits},
    {"colors", &Gaussians::colors, &Grads::colors},
    {"pos_coefs", &Gaussians::pos_coefs, &Grads::pos_coefs},
    {"rot_coefs", &Gaussians::rot_coefs, &Grads::rot_coefs},
    {"extras", &Gaussians::extras, &Grads::extras},
};

constexpr double kFdStep = 1e-6;
constexpr double kFdRelTol = 1e-5;

// Central finite differences of dot(up, render(g)) against vjp() for every element of every parameter
// array. An entry whose estimates with steps h and h/2 disagree is taken to straddle a discontinuity
// (a threshold crossed inside the step) and skipped; the number of skipped entries is checked.
void check_vjp_by_finite_differences(const Gaussians& g0, const Camera& cam, double tau, const Image& up,
                                     int att_first = 0, int att_count = 0) {
    const Grads an = vjp(g0, cam, tau, up, false, att_first, att_count);
    // Extras are blended with opacity detached, so vjp() is the derivative of the colour/depth/alpha part
    // of the loss for every array but `extras`, and of the whole loss for `extras` (the only array the
    // extras maps depend on once opacity is detached; they are linear in it). Attached channels
    // [att_first, att_first + att_count) are part of the loss for every array.
    Image up_no_extras = up;
    const size_t plane = static_cast<size_t>(cam.width) * cam.height;
    for (size_t i = 0; i < up_no_extras.extras.size(); ++i) {
        const int c = static_cast<int>(i / plane);
        if (c < att_first || c >= att_first + att_count) up_no_extras.extras[i] = 0.0;
    }
    int total = 0, skipped = 0;
    double worst = 0;
    for (const ArrayRef& arr : kArrays) {
        const Image& up_used = std::string(arr.name) == "extras" ? up : up_no_extras;
        auto loss = [&](const Gaussians& g) { return dot(up_used, render(g, cam, tau).image); };
        const std::vector<double>& analytic = an.*arr.grad;
        REQUIRE(analytic.size() == (g0.*arr.param).size());
        double err2 = 0, ref2 = 0;
        int checked = 0;
        Gaussians g = g0;
        std::vector<double>& x = g.*arr.param;
        for (size_t k = 0; k < x.size(); ++k) {
            const double x0 = x[k];
            auto fd = [&](double h) {
                x[k] = x0 + h;
                const double fp = loss(g);
                x[k] = x0 - h;
                const double fm = loss(g);
                x[k] = x0;
                return (fp - fm) / (2 * h);
            };
            const double d1 = fd(kFdStep), d2 = fd(kFdStep / 2);
            ++total;
            if (std::abs(d1 - d2) > 1e-6 * (1 + std::abs(d1))) {
                ++skipped;
                MESSAGE("skipped discontinuous FD entry " << std::string(arr.name) << "[" << k << "]: " << d1 << " vs " << d2);
                continue;
            }
            const double e = d2 - analytic[k];
            err2 += e * e;
            ref2 += d2 * d2;
            ++checked;
        }
        const double err = std::sqrt(err2), ref = std::sqrt(ref2);
        INFO("array " << std::string(arr.name) << ": |fd - vjp| = " << err << ", |fd| = " << ref << " over " << checked
                      << " entries");
        CHECK(err <= kFdRelTol * std::max(ref, 1e-3));
        worst = std::max(worst, err / std::max(ref, 1e-3));
    }
    MESSAGE("FD check: " << total << " entries, " << skipped << " skipped, worst relative error " << worst);
    CHECK(skipped <= total / 50);

    // Culled Gaussians get exactly zero gradient.
    const Projected pr = project(g0, cam, tau);
    const int nb = g0.nb();
    for (int i = 0; i < g0.n; ++i) {
        if (pr.visible[i]) continue;
        CHECK(an.grad2d_norm[i] == 0.0);
        CHECK(an.opacity_logits[i] == 0.0);
        for (int k = 0; k < 3; ++k) {
            CHECK(an.means[3 * i + k] == 0.0);
            CHECK(an.colors[3 * i + k] == 0.0);
            CHECK(an.log_scales[3 * i + k] == 0.0);
        }
        for (int k = 0; k < 4; ++k) CHECK(an.quats[4 * i + k] == 0.0);
        for (int k = 0; k < nb * 3; ++k) CHECK(an.pos_coefs[static_cast<size_t>(i) * nb * 3 + k] == 0.0);
        for (int k = 0; k < nb * 4; ++k) CHECK(an.rot_coefs[static_cast<size_t>(i) * nb * 4 + k] == 0.0);
        for (int k = 0; k < g0.C; ++k) CHECK(an.extras[static_cast<size_t>(i) * g0.C + k] == 0.0);
    }

    // grad2d_norm is |(dL/dp.x, dL/dp.y)| with p = Rv mu + tv, i.e. the x, y part of Rv * v_means
    // (extras cannot reach means, so it is the colour/depth/alpha part).
    for (int i = 0; i < g0.n; ++i) {
        if (!pr.visible[i]) continue;
        double vp[2];
        for (int r = 0; r < 2; ++r)
            vp[r] = cam.Rv[3 * r] * an.means[3 * i] + cam.Rv[3 * r + 1] * an.means[3 * i + 1] +
                    cam.Rv[3 * r + 2] * an.means[3 * i + 2];
        CHECK(an.grad2d_norm[i] == doctest::Approx(std::hypot(vp[0], vp[1])).epsilon(1e-9));
    }
}

SceneSpec small_spec(int n, uint32_t seed, double tau) {
    SceneSpec s;
    s.n = n;
    s.width = 40;
    s.height = 24;
    s.P = 2;
    s.L = 1;
    s.C = 2;
    s.seed = seed;
    s.tau = tau;
    return s;
}

// Per-pixel list of the Gaussians that pass the alpha threshold before the break (a re-walk, independent
// of render's bookkeeping), used to count real overlaps.
int composited_at(const Forward& fw, int W, int px, int py) {
    const Projected& pr = fw.proj;
    const int tiles_x = (W + 15) / 16;
    const std::vector<int>& list = fw.tile_lists[(py / 16) * tiles_x + px / 16];
    int count = 0;
    double T = 1;
    for (int gi : list) {
        const double dx = px - pr.uv[2 * gi], dy = py - pr.uv[2 * gi + 1];
        const double sigma = 0.5 * (pr.conic[3 * gi] * dx * dx + pr.conic[3 * gi + 2] * dy * dy) +
                             pr.conic[3 * gi + 1] * dx * dy;
        const double alpha = std::min(0.99, pr.opacity[gi] * std::exp(-sigma));
        if (sigma < 0 || alpha < 1.0 / 255) continue;
        if (T * (1 - alpha) < 1e-4) break;
        T *= 1 - alpha;
        ++count;
    }
    return count;
}

bool is_float(double x) { return static_cast<double>(static_cast<float>(x)) == x; }

}  // namespace

TEST_CASE("reference vjp matches finite differences: 3 Gaussians, identity view") {
    SceneSpec s = small_spec(3, 11, 0.3);
    s.frac_tiny = s.frac_huge = s.frac_faint = s.frac_offscreen = s.frac_culled = 0;
    s.min_std_px = 2.0;
    s.max_std_px = 6.0;
    Camera cam = make_camera(s.width, s.height);
    cam.bg[0] = 0.3, cam.bg[1] = 0.6, cam.bg[2] = 0.9;
    const Gaussians g = random_scene(s, cam);
    check_vjp_by_finite_differences(g, cam, s.tau, random_upstream(s.width, s.height, s.C, 101));
}

TEST_CASE("reference vjp matches finite differences: 12 Gaussians, rotated and translated view") {
    SceneSpec s = small_spec(12, 12, 0.7);
    s.frac_culled = 0.1;
    Camera cam = make_camera(s.width, s.height);
    set_rotation(cam, 0.3, -0.5, 0.8, 0.6);
    cam.tv[0] = 0.1, cam.tv[1] = -0.2, cam.tv[2] = 0.4;
    cam.bg[0] = 0.2, cam.bg[1] = 0.5, cam.bg[2] = 0.7;
    cam.bg_depth = 1.5;
    const Gaussians g = random_scene(s, cam);
    check_vjp_by_finite_differences(g, cam, s.tau, random_upstream(s.width, s.height, s.C, 102));
}

TEST_CASE("reference vjp matches finite differences: attached extra channels reach opacity, position and shape") {
    SceneSpec s = small_spec(12, 15, 0.4);
    s.C = 4;
    s.frac_culled = 0.1;
    Camera cam = make_camera(s.width, s.height);
    cam.bg[0] = 0.2, cam.bg[1] = 0.5, cam.bg[2] = 0.7;
    const Gaussians g = random_scene(s, cam);
    const Image up = random_upstream(s.width, s.height, s.C, 105);
    check_vjp_by_finite_differences(g, cam, s.tau, up, 1, 2);
    // With an upstream on the attached channels only, opacity gets a gradient; detached, it gets none.
    Image only = up;
    std::fill(only.color.begin(), only.color.end(), 0.0);
    std::fill(only.depth.begin(), only.depth.end(), 0.0);
    std::fill(only.alpha.begin(), only.alpha.end(), 0.0);
    double att = 0, det = 0;
    for (double v : vjp(g, cam, s.tau, only, false, 1, 2).opacity_logits) att = std::max(att, std::abs(v));
    for (double v : vjp(g, cam, s.tau, only).opacity_logits) det = std::max(det, std::abs(v));
    CHECK(att > 0);
    CHECK(det == 0.0);
}

TEST_CASE("reference vjp matches finite differences: 20 Gaussians with degenerate ones") {
    SceneSpec s = small_spec(20, 13, 0.45);
    s.frac_tiny = 0.15;
    s.frac_huge = 0.1;
    s.frac_faint = 0.15;
    s.frac_offscreen = 0.15;
    s.frac_culled = 0.1;
    Camera cam = make_camera(s.width, s.height);
    set_rotation(cam, 1, 1, 0, 0.2);
    cam.bg[0] = 0.9, cam.bg[1] = 0.1, cam.bg[2] = 0.4;
    const Gaussians g = random_scene(s, cam);
    const Projected pr = project(g, cam, s.tau);
    int culled = 0, tiny = 0, huge = 0, faint = 0, partly_out = 0;
    for (int i = 0; i < g.n; ++i) {
        culled += !pr.visible[i];
        if (!pr.visible[i]) continue;
        const double smax = std::exp(*std::max_element(&g.log_scales[3 * i], &g.log_scales[3 * i] + 3));
        tiny += smax * (s.width + s.height) / 4 < 0.01;
        huge += pr.radius[i] > 20;
        faint += pr.opacity[i] < 3.0 / 255;
        const double u = pr.uv[2 * i], v = pr.uv[2 * i + 1];
        partly_out += u < 0 || v < 0 || u > s.width - 1 || v > s.height - 1;
    }
    CHECK(culled > 0);
    CHECK(tiny > 0);
    CHECK(huge > 0);
    CHECK(faint > 0);
    CHECK(partly_out > 0);
    check_vjp_by_finite_differences(g, cam, s.tau, random_upstream(s.width, s.height, s.C, 103));
}

TEST_CASE("reference vjp matches finite differences: 40 opaque Gaussians (clamp and early stop)") {
    SceneSpec s = small_spec(40, 14, 0.2);
    s.frac_tiny = s.frac_huge = s.frac_faint = s.frac_culled = 0;
    s.min_opacity = 0.85;
    s.max_opacity = 0.999;
    s.min_std_px = 3.0;
    s.max_std_px = 7.0;
    Camera cam = make_camera(s.width, s.height);
    cam.bg[0] = 0.5, cam.bg[1] = 0.25, cam.bg[2] = 0.125;
    cam.bg_depth = 3.0;
    const Gaussians g = random_scene(s, cam);

    // The scene must exercise both the 0.99 clamp and the early stop.
    const Forward fw = render(g, cam, s.tau);
    const Projected& pr = fw.proj;
    bool early_stop = false, clamped = false;
    for (int py = 0; py < s.height; ++py)
        for (int px = 0; px < s.width; ++px) {
            const std::vector<int>& list = fw.tile_lists[(py / 16) * 3 + px / 16];
            const int nc = fw.n_contrib[py * s.width + px];
            if (nc < static_cast<int>(list.size())) early_stop = true;
            for (int k = 0; k < nc; ++k) {
                const int gi = list[k];
                const double dx = px - pr.uv[2 * gi], dy = py - pr.uv[2 * gi + 1];
                const double sigma = 0.5 * (pr.conic[3 * gi] * dx * dx + pr.conic[3 * gi + 2] * dy * dy) +
                                     pr.conic[3 * gi + 1] * dx * dy;
                if (pr.opacity[gi] * std::exp(-sigma) > 0.99) clamped = true;
            }
        }
    CHECK(early_stop);
    CHECK(clamped);
    check_vjp_by_finite_differences(g, cam, s.tau, random_upstream(s.width, s.height, s.C, 104));
}

TEST_CASE("reference projects one Gaussian to hand-computed values") {
    // W = 64, H = 32, P = 1, L = 1 (basis at tau = 0.5: tau = 0.5, cos(pi/2) = 0, sin(pi/2) = 1).
    Gaussians g;
    g.n = 4;
    g.P = 1;
    g.L = 1;
    g.C = 0;
    const int nb = 3;
    g.means.assign(12, 0.0);
    g.quats.assign(16, 0.0);
    g.log_scales.assign(12, std::log(0.01));
    g.opacity_logits.assign(4, 0.0);
    g.colors.assign(12, 0.5);
    g.pos_coefs.assign(4 * nb * 3, 0.0);
    g.rot_coefs.assign(4 * nb * 4, 0.0);

    // Gaussian 0: mu(0.5) = (0, -0.1, 0.5) + 0.5 (0.2, 0, 0) + 0 (0.3, 0.3, 0.3) + 1 (0, -0.1, 0.5)
    //           = (0.1, -0.2, 1.0);  q(0.5) = (sqrt3, 0, 0, 0) + 1 (0, 0, 0, 1) ~ rotation by 60 deg about z.
    const double m0[3] = {0.0, -0.1, 0.5}, c0[3] = {0.2, 0, 0}, c1[3] = {0.3, 0.3, 0.3}, c2[3] = {0, -0.1, 0.5};
    for (int k = 0; k < 3; ++k) {
        g.means[k] = m0[k];
        g.pos_coefs[0 * 3 + k] = c0[k];
        g.pos_coefs[1 * 3 + k] = c1[k];
        g.pos_coefs[2 * 3 + k] = c2[k];
    }
    g.quats[0] = std::sqrt(3.0);
    g.rot_coefs[2 * 4 + 3] = 1.0;
    g.log_scales[0] = std::log(0.1);
    g.log_scales[1] = std::log(0.05);
    g.log_scales[2] = std::log(0.3);
    g.opacity_logits[0] = 0.0;
    // Gaussian 1: behind the near plane. Gaussian 2: |x| > 1.3. Gaussian 3: in the frustum but left of the
    // image by more than its radius (u = -8.5, radius 3): empty tile range.
    const double pos[3][3] = {{0.2, 0.3, 0.005}, {1.31, 0.0, 1.0}, {-1.25, 0.0, 1.0}};
    for (int i = 1; i < 4; ++i) {
        for (int k = 0; k < 3; ++k) g.means[3 * i + k] = pos[i - 1][k];
        g.quats[4 * i] = 1.0;
    }

    Camera cam = make_camera(64, 32);
    const Projected pr = project(g, cam, 0.5);

    // Sigma = R diag(0.01, 0.0025, .) R^T with c = 1/2, s = sqrt3/2:
    //   S00 = c^2 0.01 + s^2 0.0025 = 0.004375, S01 = c s (0.01 - 0.0025) = 0.001875 sqrt3,
    //   S11 = s^2 0.01 + c^2 0.0025 = 0.008125.
    // cov2d = [[32^2 S00 + 0.3, 32*16 S01], [., 16^2 S11 + 0.3]] = [[4.78, 0.96 sqrt3], [., 2.38]],
    // det = 4.78 * 2.38 - 2.7648 = 8.6116.
    const double A = 4.78, B = 0.96 * std::sqrt(3.0), Cc = 2.38, det = 8.6116;
    REQUIRE(pr.visible[0] == 1);
    CHECK(pr.uv[0] == doctest::Approx(34.7).epsilon(1e-12));  // (0.1 + 1) * 32 - 0.5
    CHECK(pr.uv[1] == doctest::Approx(12.3).epsilon(1e-12));  // (-0.2 + 1) * 16 - 0.5
    CHECK(pr.depth[0] == doctest::Approx(1.0).epsilon(1e-12));
    CHECK(pr.conic[0] == doctest::Approx(Cc / det).epsilon(1e-12));
    CHECK(pr.conic[1] == doctest::Approx(-B / det).epsilon(1e-12));
    CHECK(pr.conic[2] == doctest::Approx(A / det).epsilon(1e-12));
    CHECK(pr.opacity[0] == doctest::Approx(0.5).epsilon(1e-15));
    // mid = 3.58, mid^2 - det = 4.2048, lambda_max = 3.58 + sqrt(4.2048) = 5.630561..., 3 sqrt = 7.1186...
    CHECK(pr.radius_real[0] == doctest::Approx(3 * std::sqrt(3.58 + std::sqrt(4.2048))).epsilon(1e-12));
    CHECK(pr.radius[0] == 8);
    // The alpha >= 1/255 box is smaller than the 3-sigma square: t = log(255 * 0.5), tm = 1.001 t + 1e-3,
    // half-sizes sqrt(2 tm A) + 0.01 = 6.82 and sqrt(2 tm Cc) + 0.01 = 4.82 px.
    const double tm = std::log(127.5) * 1.001 + 1e-3;
    const double rx = std::sqrt(2 * tm * A) + 0.01, ry = std::sqrt(2 * tm * Cc) + 0.01;
    CHECK(pr.log_255o[0] == doctest::Approx(std::log(127.5)).epsilon(1e-12));
    // x: (34.7 - 6.82)/16 = 1.74 -> 1, (34.7 + 6.82)/16 = 2.59 -> 3;  y: 7.48/16 -> 0, 17.12/16 = 1.07 -> 2.
    CHECK(pr.tile_rect[0] == 1);
    CHECK(pr.tile_rect[1] == 0);
    CHECK(pr.tile_rect[2] == 3);
    CHECK(pr.tile_rect[3] == 2);
    CHECK(pr.tile_edges[0] == doctest::Approx((34.7 - rx) / 16).epsilon(1e-12));
    CHECK(pr.tile_edges[3] == doctest::Approx((12.3 + ry) / 16).epsilon(1e-12));

    for (int i = 1; i < 4; ++i) {
        CAPTURE(i);
        CHECK(pr.visible[i] == 0);
        CHECK(pr.radius[i] == 0);
        for (int k = 0; k < 4; ++k) CHECK(pr.tile_rect[4 * i + k] == 0);
    }
    CHECK(pr.uv[6] == doctest::Approx(-8.5).epsilon(1e-12));
    CHECK(std::ceil(pr.radius_real[3]) == 3.0);

    // Only Gaussian 0 lands in the tile lists (tiles_x = 4): the tiles of its rectangle (1..2) x (0..1) that
    // its ellipse sigma <= tm reaches. The least sigma over tile (1, 1)'s pixel centres is 8.33 (at its
    // corner (31, 16)), past tm = 4.85: left out; tiles (1, 0), (2, 1): 1.43, 2.88; (2, 0) holds the centre.
    CHECK(tile_reach_gap(pr, 0, 1, 1) == doctest::Approx(8.3345 - tm).epsilon(1e-4));
    CHECK(tile_reach_gap(pr, 0, 1, 0) == doctest::Approx(1.4320 - tm).epsilon(1e-4));
    CHECK(tile_reach_gap(pr, 0, 2, 1) == doctest::Approx(2.8761 - tm).epsilon(1e-4));
    CHECK(tile_reach_gap(pr, 0, 2, 0) == doctest::Approx(-tm).epsilon(1e-12));
    const Forward fw = render(g, cam, 0.5);
    REQUIRE(fw.tile_lists.size() == 8);
    for (int t = 0; t < 8; ++t) {
        const int tx = t % 4, ty = t / 4;
        const bool listed = (tx == 1 || tx == 2) && !(tx == 1 && ty == 1);
        CAPTURE(t);
        CHECK(fw.tile_lists[t].size() == (listed ? 1u : 0u));
    }
}

TEST_CASE("reference: a Gaussian's tiles are those its alpha >= 1/255 box reaches, none below opacity 1/255") {
    // W = H = 64, identity view, round Gaussians (cov2d = s I) at pixel (24, 24), tiles 16 px. The 3-sigma
    // square of s = 40 (radius 20) reaches (24 -+ 20) / 16: tiles 0..2 both ways, 9 tiles. At opacity 2/255
    // the alpha >= 1/255 box has half-size sqrt(2 tm s) + 0.01 with tm = 1.001 log 2 + 1e-3: 7.5 px, tile 1
    // only; at opacity 0.9/255 alpha never reaches 1/255: culled. The device engines' tile lists match these
    // lists on random scenes with faint Gaussians (test_splat.cpp).
    Gaussians g;
    g.n = 3;
    g.P = 0;
    g.L = 0;
    g.C = 0;
    const double c = 24.5 / 32 - 1;  // u = v = 24
    g.means = {c, c, 1.0, c, c, 1.0, c, c, 1.0};
    g.quats = {1, 0, 0, 0, 1, 0, 0, 0, 1, 0, 0, 0};
    g.log_scales.assign(9, std::log(std::sqrt(40.0 - 0.3) / 32));  // 32^2 s^2 + 0.3 = 40
    auto logit = [](double o) { return std::log(o / (1 - o)); };
    g.opacity_logits = {logit(0.9), logit(2.0 / 255), logit(0.9 / 255)};
    g.colors.assign(9, 0.5);
    const Projected pr = project(g, make_camera(64, 64), 0.0);
    REQUIRE(pr.visible[0] == 1);
    CHECK(pr.radius[0] == 20);  // ceil(3 sqrt(40 + sqrt(0.1))) = ceil(19.05); its alpha box (20.9 px) is larger
    const int want0[4] = {0, 0, 3, 3}, want1[4] = {1, 1, 2, 2};
    for (int k = 0; k < 4; ++k) CHECK(pr.tile_rect[k] == want0[k]);
    REQUIRE(pr.visible[1] == 1);
    const double tm = std::log(2.0) * 1.001 + 1e-3, half = std::sqrt(2 * tm * 40) + 0.01;
    CHECK(half == doctest::Approx(7.46).epsilon(1e-3));
    CHECK(pr.tile_edges[4] == doctest::Approx((24 - half) / 16).epsilon(1e-12));
    for (int k = 0; k < 4; ++k) CHECK(pr.tile_rect[4 + k] == want1[k]);
    CHECK(pr.log_255o[2] < 0);
    CHECK(pr.visible[2] == 0);
    for (int k = 0; k < 4; ++k) CHECK(pr.tile_rect[8 + k] == 0);
}

TEST_CASE("reference composites two overlapping Gaussians to hand-computed values") {
    // W = H = 32, identity view. Both centred on pixel (10, 5); cov2d = 2 I, so conic = (0.5, 0, 0.5) and
    // sigma = (dx^2 + dy^2) / 4. Gaussian 0: depth 1, opacity 0.6, red, extras (1, 2);
    // Gaussian 1: depth 0.5 (in front), opacity 0.5, blue, extras (3, 4).
    Gaussians g;
    g.n = 2;
    g.P = 0;
    g.L = 0;
    g.C = 2;
    const double px_to_ndc_x = 10.5 / 16 - 1, px_to_ndc_y = 5.5 / 16 - 1;  // u = 10, v = 5
    g.means = {px_to_ndc_x, px_to_ndc_y, 1.0, px_to_ndc_x, px_to_ndc_y, 0.5};
    g.quats = {1, 0, 0, 0, 2, 0, 0, 0};  // the second is not normalised on purpose
    const double ls = std::log(std::sqrt(1.7) / 16);  // 16^2 s^2 + 0.3 = 2
    g.log_scales.assign(6, ls);
    g.opacity_logits = {std::log(0.6 / 0.4), 0.0};
    g.colors = {1, 0, 0, 0, 0, 1};
    g.extras = {1, 2, 3, 4};
    Camera cam = make_camera(32, 32);
    cam.bg[0] = 0.1, cam.bg[1] = 0.2, cam.bg[2] = 0.3;

    const Forward fw = render(g, cam, 0.0);
    const Image& im = fw.image;
    const size_t plane = 32 * 32;
    REQUIRE(fw.proj.visible[0] == 1);
    REQUIRE(fw.proj.visible[1] == 1);
    CHECK(fw.proj.conic[0] == doctest::Approx(0.5).epsilon(1e-12));
    CHECK(std::abs(fw.proj.conic[1]) < 1e-14);
    CHECK(fw.proj.radius[0] == 5);  // 3 sqrt(2 + sqrt(0.1)) = 4.57
    REQUIRE(fw.tile_lists[0] == std::vector<int>({1, 0}));
    CHECK(fw.tile_lists[1].empty());
    CHECK(fw.tile_lists[3].empty());

    auto at = [&](const std::vector<double>& v, int ch, int px, int py) { return v[ch * plane + py * 32 + px]; };
    struct Case {
        int px, py;
    };
    for (Case cs : {Case{10, 5}, Case{11, 5}, Case{12, 6}, Case{8, 7}}) {
        CAPTURE(cs.px);
        CAPTURE(cs.py);
        const double dx = cs.px - 10, dy = cs.py - 5;
        const double G = std::exp(-(dx * dx + dy * dy) / 4);
        const double a1 = 0.5 * G, a0 = 0.6 * G;  // front (blue) then back (red)
        const double w1 = a1, w0 = (1 - a1) * a0, T = (1 - a1) * (1 - a0);
        CHECK(at(im.color, 0, cs.px, cs.py) == doctest::Approx(w0 + T * 0.1).epsilon(1e-12));
        CHECK(at(im.color, 1, cs.px, cs.py) == doctest::Approx(T * 0.2).epsilon(1e-12));
        CHECK(at(im.color, 2, cs.px, cs.py) == doctest::Approx(w1 + T * 0.3).epsilon(1e-12));
        CHECK(at(im.depth, 0, cs.px, cs.py) == doctest::Approx(w0 * 1.0 + w1 * 0.5 + T * 1.0).epsilon(1e-12));
        CHECK(at(im.alpha, 0, cs.px, cs.py) == doctest::Approx(1 - T).epsilon(1e-12));
        CHECK(at(im.extras, 0, cs.px, cs.py) == doctest::Approx(w0 * 1 + w1 * 3).epsilon(1e-12));
        CHECK(at(im.extras, 1, cs.px, cs.py) == doctest::Approx(w0 * 2 + w1 * 4).epsilon(1e-12));
        CHECK(fw.n_contrib[cs.py * 32 + cs.px] == 2);
    }
    // The centre pixel in plain numbers: 0.3 red + 0.5 blue + 0.2 bg.
    CHECK(at(im.color, 0, 10, 5) == doctest::Approx(0.32).epsilon(1e-12));
    CHECK(at(im.color, 1, 10, 5) == doctest::Approx(0.04).epsilon(1e-12));
    CHECK(at(im.color, 2, 10, 5) == doctest::Approx(0.56).epsilon(1e-12));
    CHECK(at(im.depth, 0, 10, 5) == doctest::Approx(0.75).epsilon(1e-12));
    CHECK(at(im.alpha, 0, 10, 5) == doctest::Approx(0.8).epsilon(1e-12));
    CHECK(at(im.extras, 0, 10, 5) == doctest::Approx(1.8).epsilon(1e-12));
    CHECK(at(im.extras, 1, 10, 5) == doctest::Approx(2.6).epsilon(1e-12));
    // A far pixel shows the background; a pixel of tile 0 where both alphas are below 1/255 too.
    CHECK(at(im.color, 2, 30, 30) == 0.3);
    CHECK(at(im.depth, 0, 30, 30) == 1.0);
    CHECK(at(im.alpha, 0, 30, 30) == 0.0);
    CHECK(fw.n_contrib[30 * 32 + 30] == 0);
    CHECK(at(im.alpha, 0, 0, 15) == 0.0);  // sigma = (100 + 100) / 4
    CHECK(fw.n_contrib[15 * 32 + 0] == 2);  // walked both, composited none
}

TEST_CASE("reference compositing clamps alpha at 0.99 and stops early") {
    // Three Gaussians on pixel (4, 4) of a 16 x 16 image, front to back: opacity 0.995 (clamped to 0.99),
    // 0.98, 0.98. T: 1 -> 0.01 -> 2e-4; the third would leave 4e-6 < 1e-4, so the pixel stops there.
    Gaussians g;
    g.n = 3;
    g.C = 0;
    const double x = 4.5 / 8 - 1;
    g.means = {x, x, 0.7, x, x, 0.8, x, x, 0.9};
    g.quats = {1, 0, 0, 0, 1, 0, 0, 0, 1, 0, 0, 0};
    g.log_scales.assign(9, std::log(0.1));
    g.opacity_logits = {std::log(0.995 / 0.005), std::log(0.98 / 0.02), std::log(0.98 / 0.02)};
    g.colors = {1, 0, 0, 0, 1, 0, 0, 0, 1};
    Camera cam = make_camera(16, 16);
    cam.bg[0] = cam.bg[1] = cam.bg[2] = 1.0;
    const Forward fw = render(g, cam, 0.0);
    const size_t plane = 256, pix = 4 * 16 + 4;
    CHECK(fw.n_contrib[pix] == 2);
    CHECK(fw.image.color[pix] == doctest::Approx(0.99 + 2e-4).epsilon(1e-12));
    CHECK(fw.image.color[plane + pix] == doctest::Approx(0.01 * 0.98 + 2e-4).epsilon(1e-12));
    CHECK(fw.image.color[2 * plane + pix] == doctest::Approx(2e-4).epsilon(1e-12));
    CHECK(fw.image.alpha[pix] == doctest::Approx(1 - 2e-4).epsilon(1e-12));
    CHECK(fw.image.depth[pix] == doctest::Approx(0.99 * 0.7 + 0.0098 * 0.8 + 2e-4).epsilon(1e-12));

    // The clamped Gaussian's opacity and position get no gradient from that pixel: with an upstream on
    // that pixel only, its opacity gradient is exactly zero while the second one's is not.
    Image up = zero_like(fw.image);
    up.color[pix] = 1.0;
    up.alpha[pix] = 0.5;
    const Grads gr = vjp(g, cam, 0.0, up);
    CHECK(gr.opacity_logits[0] == 0.0);
    CHECK(gr.means[0] == 0.0);
    CHECK(gr.opacity_logits[1] != 0.0);
    CHECK(gr.colors[0] == doctest::Approx(0.99).epsilon(1e-12));
    CHECK(gr.colors[6] == 0.0);  // the third was never composited
}

TEST_CASE("reference extras are blended with opacity detached") {
    SceneSpec s = small_spec(15, 21, 0.6);
    Camera cam = make_camera(s.width, s.height);
    set_rotation(cam, 0, 1, 0.2, 0.3);
    cam.bg[0] = 0.4, cam.bg[1] = 0.4, cam.bg[2] = 0.4;
    const Gaussians g = random_scene(s, cam);
    const Image full = random_upstream(s.width, s.height, s.C, 201);

    // Extras-only upstream: only v_extras is non-zero.
    Image extras_only = zero_like(full);
    extras_only.extras = full.extras;
    const Grads ge = vjp(g, cam, s.tau, extras_only);
    auto all_zero = [](const std::vector<double>& v) {
        return std::all_of(v.begin(), v.end(), [](double x) { return x == 0.0; });
    };
    CHECK(all_zero(ge.means));
    CHECK(all_zero(ge.quats));
    CHECK(all_zero(ge.log_scales));
    CHECK(all_zero(ge.opacity_logits));
    CHECK(all_zero(ge.colors));
    CHECK(all_zero(ge.pos_coefs));
    CHECK(all_zero(ge.rot_coefs));
    CHECK(all_zero(ge.grad2d_norm));
    CHECK(!all_zero(ge.extras));

    // v_extras is the plain derivative of the extras maps (which are linear in extras).
    const Forward fw = render(g, cam, s.tau);
    Gaussians gp = g;
    for (size_t k = 0; k < g.extras.size(); k += 3) {
        gp.extras[k] = g.extras[k] + 1.0;
        const double diff = dot(extras_only, render(gp, cam, s.tau).image) - dot(extras_only, fw.image);
        gp.extras[k] = g.extras[k];
        CHECK(ge.extras[k] == doctest::Approx(diff).epsilon(1e-9));
    }

    // Adding the extras upstream to a full upstream changes v_extras only.
    Image no_extras = full;
    std::fill(no_extras.extras.begin(), no_extras.extras.end(), 0.0);
    const Grads gf = vjp(g, cam, s.tau, full), gn = vjp(g, cam, s.tau, no_extras);
    CHECK(gf.means == gn.means);
    CHECK(gf.quats == gn.quats);
    CHECK(gf.log_scales == gn.log_scales);
    CHECK(gf.opacity_logits == gn.opacity_logits);
    CHECK(gf.colors == gn.colors);
    CHECK(gf.pos_coefs == gn.pos_coefs);
    CHECK(gf.rot_coefs == gn.rot_coefs);
    CHECK(gf.grad2d_norm == gn.grad2d_norm);
    CHECK(all_zero(gn.extras));
}

TEST_CASE("random scene generator: deterministic, float-exact, hard") {
    SceneSpec s;
    s.n = 1200;
    s.width = 128;
    s.height = 96;
    s.P = 2;
    s.L = 1;
    s.C = 2;
    s.seed = 7;
    s.tau = 0.4;
    Camera cam = make_camera(s.width, s.height);
    set_rotation(cam, 0.2, 0.1, 1.0, 0.25);
    cam.tv[2] = 0.1;
    SceneStats stats;
    const Gaussians a = random_scene(s, cam, stats);
    const Gaussians b = random_scene(s, cam);
    MESSAGE("generator: " << stats.rounds << " re-sampling rounds, " << stats.resampled << " re-sampled");

    // Deterministic for a seed, different for another seed.
    for (const ArrayRef& arr : kArrays) {
        INFO(std::string(arr.name));
        CHECK(a.*arr.param == b.*arr.param);
    }
    SceneSpec s2 = s;
    s2.seed = 8;
    CHECK(random_scene(s2, cam).means != a.means);

    // Shapes, and every value exactly a float.
    CHECK(a.n == s.n);
    CHECK(a.nb() == 4);
    CHECK(a.pos_coefs.size() == static_cast<size_t>(s.n) * 4 * 3);
    CHECK(a.rot_coefs.size() == static_cast<size_t>(s.n) * 4 * 4);
    CHECK(a.extras.size() == static_cast<size_t>(s.n) * 2);
    size_t not_float = 0;
    for (const ArrayRef& arr : kArrays)
        for (double x : a.*arr.param) not_float += !is_float(x);
    CHECK(not_float == 0);

    // Screened: no decision boundary left at tau.
    CHECK(boundary_cases(a, cam, s.tau, s).empty());

    // Hard: several Gaussians per covered pixel, some culled, some huge, some tiny, some partly outside.
    const Forward fw = render(a, cam, s.tau);
    const Projected& pr = fw.proj;
    long covered = 0, composited = 0;
    for (int py = 0; py < s.height; ++py)
        for (int px = 0; px < s.width; ++px) {
            const int c = composited_at(fw, s.width, px, py);
            if (c > 0) ++covered, composited += c;
        }
    const double mean_overlap = static_cast<double>(composited) / std::max(1L, covered);
    MESSAGE("mean composited Gaussians per covered pixel: " << mean_overlap << " over " << covered << " pixels");
    CHECK(mean_overlap > 2.0);
    CHECK(covered > s.width * s.height / 2);
    int culled = 0, huge = 0, tiny = 0, partly_out = 0, faint = 0, clamped_centre = 0;
    for (int i = 0; i < a.n; ++i) {
        if (!pr.visible[i]) {
            ++culled;
            continue;
        }
        if (pr.radius[i] > s.height / 3) ++huge;
        const double smax = std::exp(*std::max_element(&a.log_scales[3 * i], &a.log_scales[3 * i] + 3));
        if (smax * (s.width + s.height) / 4 < 0.01) ++tiny;
        const double u = pr.uv[2 * i], v = pr.uv[2 * i + 1];
        if (u < 0 || v < 0 || u > s.width - 1 || v > s.height - 1) ++partly_out;
        if (pr.opacity[i] < 3.0 / 255) ++faint;
        if (pr.opacity[i] > 0.99) ++clamped_centre;
    }
    CHECK(culled > 0);
    CHECK(huge > 0);
    CHECK(tiny > 0);
    CHECK(partly_out > 0);
    CHECK(faint > 0);
    CHECK(clamped_centre > 0);
    // Depths in about [0.5, 2].
    for (int i = 0; i < a.n; ++i)
        if (pr.visible[i]) {
            CHECK(pr.depth[i] > 0.45);
            CHECK(pr.depth[i] < 2.1);
        }
}

TEST_CASE("random scene generator rejects a camera of another size") {
    SceneSpec s = small_spec(5, 1, 0.5);
    Camera cam = make_camera(41, 24);
    CHECK_THROWS_AS(random_scene(s, cam), std::invalid_argument);
    Camera unsized;  // 0 x 0: takes the spec's size
    CHECK(random_scene(s, unsized).n == 5);
}
