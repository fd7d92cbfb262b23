// Owns: the trainer's correctness tests — flow/track loss, attribute MSE, extra channels, ARAP, densification,
// two-rate Adam (device against src/reference/train_reference on every device, reference against finite
// differences), the model folder format, and one small end-to-end fit with resume and bad input (default device).
#include <algorithm>
#include <chrono>
#include <cmath>
#include <cstring>
#include <filesystem>
#include <fstream>
#include <numeric>
#include <random>
#include <set>
#include <unistd.h>

#include <nlohmann/json.hpp>

#include "host/errors.hpp"
#include "io/image_io.hpp"
#include "io/npy.hpp"
#include "model/model.hpp"
#include "prep/prep.hpp"
#include "primitives/device_sort.hpp"
#include "reference/loss_reference.hpp"
#include "reference/train_reference.hpp"
#include "splat_scene.hpp"
#include "scratch_dir.hpp"
#include "test_devices.hpp"
#include "train_scene.hpp"
#include "train/adam.hpp"
#include "train/arap_term.hpp"
#include "train/fit_state.hpp"
#include "train/flow_loss.hpp"
#include "train/gauss_mask_loss.hpp"
#include "train/image_loss.hpp"
#include "train/trainer.hpp"
#include "serve/model_render.hpp"

using namespace vgr;
using namespace vgr::test;
namespace fs = std::filesystem;

namespace {

double uni(std::mt19937& rng) { return rng() / 4294967296.0; }
double uni(std::mt19937& rng, double lo, double hi) { return lo + (hi - lo) * uni(rng); }

double max_abs(const std::vector<double>& v) {
    double m = 0;
    for (double a : v) m = std::max(m, std::abs(a));
    return m;
}

// Doubles rounded to float, so the reference sees exactly what the device gets.
std::vector<double> as_float(std::vector<double> v) {
    for (auto& a : v) a = (double)(float)a;
    return v;
}

std::vector<double> random_vec(size_t n, uint32_t seed, double lo, double hi) {
    std::mt19937 rng(seed);
    std::vector<double> v(n);
    for (auto& a : v) a = (double)(float)uni(rng, lo, hi);
    return v;
}

size_t wg_of(Runtime& rt) { return std::min<size_t>(64, rt.device().max_work_group_size); }

// The gradients the trainer's Adam forms from gradients v1, v2 [n,3] on the positions at t1 and t2
// (Adam::expand, kernels/optim/adam_traj.cl): the means' [n,3] (v1 + v2) and the coefficients' [n,NB,3].
std::pair<std::vector<float>, std::vector<float>> expand_positions(Runtime& rt, const Buffer<float>& v1,
                                                                   const Buffer<float>& v2, const Buffer<float>& b1,
                                                                   const Buffer<float>& b2, int NB, size_t n) {
    Adam adam(rt);
    auto ones = rt.upload(std::vector<float>{1.f}, "ones");
    auto means = rt.alloc<float>(3 * n, "v_means"), coefs = rt.alloc<float>(3 * n * NB, "v_coefs");
    TrajGrad g;
    g.ga = &v1, g.gb = &v2, g.wa = &ones, g.wb = &ones, g.nb = 1, g.comps = 3;
    adam.expand(g, n, means);
    g.wa = &b1, g.wb = &b2, g.nb = NB;
    adam.expand(g, n, coefs);
    return {rt.read(means), rt.read(coefs)};
}

std::string traj_defines(int P, int L) { return "-DTRAJ_P=" + std::to_string(P) + " -DTRAJ_L=" + std::to_string(L); }

cl_float16 view16(const std::array<double, 9>& Rv, const std::array<double, 3>& tv) {
    cl_float16 v{};
    for (int k = 0; k < 9; ++k) v.s[k] = (float)Rv[k];
    for (int k = 0; k < 3; ++k) v.s[9 + k] = (float)tv[k];
    return v;
}

// Rotation matrix of a unit quaternion (w, x, y, z), row-major.
ref::Mat3 quat_rot(double w, double x, double y, double z) {
    const double n = std::sqrt(w * w + x * x + y * y + z * z);
    w /= n, x /= n, y /= n, z /= n;
    return {1 - 2 * (y * y + z * z), 2 * (x * y - w * z),     2 * (x * z + w * y),
            2 * (x * y + w * z),     1 - 2 * (x * x + z * z), 2 * (y * z - w * x),
            2 * (x * z - w * y),     2 * (y * z + w * x),     1 - 2 * (x * x + y * y)};
}
ref::Mat3 as_float_mat(ref::Mat3 m) {
    for (auto& a : m) a = (double)(float)a;
    return m;
}
ref::Mat3 random_rotation(std::mt19937& rng) {
    return quat_rot(uni(rng, -1, 1), uni(rng, -1, 1), uni(rng, -1, 1), uni(rng, -1, 1));
}
double mat_diff(const ref::Mat3& a, const ref::Mat3& b) {
    double m = 0;
    for (int k = 0; k < 9; ++k) m = std::max(m, std::abs(a[k] - b[k]));
    return m;
}
std::array<double, 3> mat_vec(const ref::Mat3& R, const double* v) {
    return {R[0] * v[0] + R[1] * v[1] + R[2] * v[2], R[3] * v[0] + R[4] * v[1] + R[5] * v[2],
            R[6] * v[0] + R[7] * v[1] + R[8] * v[2]};
}

// ---------------------------------------------------------------------------------------------------
// Flow / track loss: the FlowLoss the fit runs (residuals, sort, threshold, sums, per-pixel gradient).
struct FlowOut {
    std::vector<float> stats;  // loss, kept, threshold, valid
    std::vector<float> resid, v_extras;
};
FlowOut device_flow(Runtime& rt, const std::vector<double>& tracks, int npts, const std::vector<double>& extras,
                    int C, int W, int H, int t1, int t2, int T, float weight, const std::vector<float>& v_pre,
                    const std::vector<double>* alpha = nullptr, float min_alpha = 0.f) {
    FlowLoss loss(rt, W, H, T, (size_t)npts, min_alpha);
    auto tr = rt.upload(to_f(tracks), "tracks");
    auto ex = rt.upload(to_f(extras), "extras");
    auto vex = rt.upload(v_pre, "v_extras");
    REQUIRE(v_pre.size() == (size_t)C * W * H);
    auto al = rt.upload(alpha ? to_f(*alpha) : std::vector<float>((size_t)W * H, 1.f), "alpha");
    loss.compute(t1, t2, tr, ex, al, weight, vex);
    return {rt.read(loss.stats()), rt.read(loss.residuals()), rt.read(vex)};
}

// Random tracks [T,N,4] and extras [C,H,W] on a 1/16 grid (exact in float, so residuals, their ties and the
// threshold are exact on the device too). Each valid point gets its own query pixel unless `shared_pixels`
// > 0 (then the points share that many pixels). Includes points invisible at t1 or t2, off the image, query
// positions off the pixel centre (also x.5, rounded half to even), zero differences (the |.| kink).
struct FlowCase {
    int W, H, T, t1, t2, C, npts;
    std::vector<double> tracks, extras;
};
FlowCase flow_case(int W, int H, int npts, uint32_t seed, int shared_pixels = 0) {
    std::mt19937 rng(seed);
    FlowCase f{W, H, 6, 2, 4, 3, npts, {}, {}};
    const size_t hw = (size_t)W * H;
    f.tracks.assign((size_t)f.T * npts * 4, 0.0);
    f.extras.assign((size_t)f.C * hw, 0.0);
    for (auto& e : f.extras) e = std::round(uni(rng, -100, 100) * 16) / 16;  // pixels no point uses
    std::vector<size_t> pixels(hw);
    std::iota(pixels.begin(), pixels.end(), 0);
    std::shuffle(pixels.begin(), pixels.end(), rng);
    REQUIRE((shared_pixels > 0 || (size_t)npts <= hw));
    auto grid = [&](double lo, double hi) { return std::round(uni(rng, lo, hi) * 16) / 16; };
    for (int n = 0; n < npts; ++n) {
        const size_t p = shared_pixels > 0 ? pixels[n % shared_pixels] : pixels[n];
        const int px = (int)(p % W), py = (int)(p / W);
        for (int t = 0; t < f.T; ++t) {
            double* d = &f.tracks[((size_t)t * npts + n) * 4];
            d[0] = px + grid(-6, 6);
            d[1] = py + grid(-6, 6);
            d[2] = uni(rng) < 0.85 ? 1.0 : 0.0;
            d[3] = std::round(uni(rng, 1, 16)) / 16;  // confidence
        }
        double* a = &f.tracks[((size_t)f.t1 * npts + n) * 4];
        // the query position at t1: on the pixel, or off its centre but rounding to it (half to even)
        const int r = (int)(rng() % 6);
        a[0] = px + (r == 1 ? 0.25 : r == 2 ? -0.3125 : 0.0);
        a[1] = py + (r == 3 ? 0.4375 : 0.0);
        if (r == 4 && px % 2 == 0) a[0] = px + 0.5;  // rint(2k + 0.5) = 2k
        if (r == 5 && px % 2 == 0 && px > 0) a[0] = px - 0.5;  // rint(2k - 0.5) = 2k
        if (uni(rng) < 0.04) a[0] = -0.75;                    // off the image (rounds to -1)
        if (uni(rng) < 0.03) a[1] = H % 2 ? H + 0.25 : H - 0.5;   // rounds to H (half to even): off
        if (uni(rng) < 0.03) a[0] = W + 0.125;
        const double* b = &f.tracks[((size_t)f.t2 * npts + n) * 4];
        const double du = (rng() % 13 == 0) ? 0.0 : grid(-5, 5), dv = (rng() % 11 == 0) ? 0.0 : grid(-5, 5);
        f.extras[p] = b[0] + du;
        f.extras[hw + p] = b[1] + dv;
    }
    return f;
}

// The valid point at a given rank of the ascending residual order.
int point_at_rank(const ref::FlowResult& r, size_t rank) {
    std::vector<std::pair<double, int>> v;
    for (size_t n = 0; n < r.resid.size(); ++n)
        if (r.resid[n] >= 0) v.emplace_back(r.resid[n], (int)n);
    std::stable_sort(v.begin(), v.end(), [](auto& a, auto& b) { return a.first < b.first; });
    return rank < v.size() ? v[rank].second : -1;
}

}  // namespace

// ---------------------------------------------------------------------------------------------------
// Flow / track loss

TEST_CASE("train: the frame pairing draws t2 near t1 on its share of the steps, and uniformly as before when off") {
    const int T = 20;
    {  // Off: the same draws as the uniform pairing (one rng() % T each), so fits without it keep their bits.
        std::mt19937 a(7), b(7);
        for (int k = 0; k < 200; ++k) CHECK(pair_frame(k % T, T, 0.f, 2, a) == (int)(b() % (uint32_t)T));
    }
    std::mt19937 rng(3);
    int near = 0, n = 4000;
    std::vector<int> hits(T, 0);
    for (int k = 0; k < n; ++k) {
        const int t1 = k % T;
        const int t2 = pair_frame(t1, T, 0.5f, 2, rng);
        REQUIRE(t2 >= 0);
        REQUIRE(t2 < T);
        ++hits[(size_t)t2];
        near += std::abs(t2 - t1) >= 1 && std::abs(t2 - t1) <= 2;
    }
    // Half the steps near (|d| in 1..2), plus the uniform half's own near draws (4 of 20 frames for most t1).
    MESSAGE("near pairs " << near << " of " << n);
    CHECK(near > n * 0.5 + n * 0.5 * 0.1);
    CHECK(near < n * 0.5 + n * 0.5 * 0.3);
    for (int t = 0; t < T; ++t) CHECK(hits[(size_t)t] > 0);  // every frame is still some step's t2
    // Reflected at the ends, never t1 itself; one frame: t1.
    for (int k = 0; k < 200; ++k) {
        CHECK(pair_frame(0, T, 1.f, 3, rng) >= 1);
        CHECK(pair_frame(0, T, 1.f, 3, rng) <= 3);
        CHECK(pair_frame(T - 1, T, 1.f, 3, rng) >= T - 4);
        CHECK(pair_frame(T - 1, T, 1.f, 3, rng) <= T - 2);
        CHECK(pair_frame(0, 2, 1.f, 5, rng) == 1);
    }
    CHECK(pair_frame(0, 1, 1.f, 2, rng) == 0);
}

TEST_CASE("train: reference flow loss gradient matches central finite differences") {
    // Continuous random data: every |du|, |dv| >= 0.02 (no kink within h), the threshold point apart from
    // its neighbours in the order; the dropped points have zero gradient.
    const int W = 21, H = 15, T = 7, t1 = 3, t2 = 1, C = 3, npts = 180;
    std::mt19937 rng(77);
    const size_t hw = (size_t)W * H;
    std::vector<double> tracks((size_t)T * npts * 4), extras((size_t)C * hw);
    for (auto& e : extras) e = uni(rng, -30, 30);
    std::vector<size_t> pixels(hw);
    std::iota(pixels.begin(), pixels.end(), 0);
    std::shuffle(pixels.begin(), pixels.end(), rng);
    for (int n = 0; n < npts; ++n) {
        for (int t = 0; t < T; ++t) {
            double* d = &tracks[((size_t)t * npts + n) * 4];
            d[0] = uni(rng, 0, W);
            d[1] = uni(rng, 0, H);
            d[2] = uni(rng) < 0.9 ? 1 : 0;
            d[3] = uni(rng, 0.1, 1);
        }
        double* a = &tracks[((size_t)t1 * npts + n) * 4];
        a[0] = (double)(pixels[n] % W) + uni(rng, -0.4, 0.4);
        a[1] = (double)(pixels[n] / W) + uni(rng, -0.4, 0.4);
        const double* b = &tracks[((size_t)t2 * npts + n) * 4];
        const double du = uni(rng, 0.02, 4) * (rng() % 2 ? 1 : -1), dv = uni(rng, 0.02, 4) * (rng() % 2 ? 1 : -1);
        extras[pixels[n]] = b[0] + du;
        extras[hw + pixels[n]] = b[1] + dv;
    }
    const double weight = 2.0;
    const auto r = ref::flow_loss(tracks, npts, extras, C, W, H, t1, t2, T, weight);
    REQUIRE(r.valid > 100);
    REQUIRE(r.kept < r.valid);  // some points are dropped
    CHECK(r.kept == (int)std::count_if(r.resid.begin(), r.resid.end(), [&](double v) { return v >= 0 && v <= r.threshold; }));
    CHECK(r.kept == r.valid * 98 / 100 + 1);  // distinct residuals: ranks 0..floor(0.98 n) kept
    const double h = 1e-6, gmax = max_abs(r.grad);
    double worst = 0;
    int checked = 0, skipped = 0, dropped_checked = 0;
    for (int n = 0; n < npts; ++n) {
        if (r.resid[n] < 0) continue;
        double gap = INFINITY;
        for (int m = 0; m < npts; ++m)
            if (m != n && r.resid[m] >= 0) gap = std::min(gap, std::abs(r.resid[m] - r.resid[n]));
        if (gap < 20 * h) {
            ++skipped;
            continue;
        }
        for (int plane = 0; plane < 2; ++plane) {
            const size_t e = (size_t)plane * hw + pixels[n];
            auto xp = extras, xm = extras;
            xp[e] += h;
            xm[e] -= h;
            const double fd = weight * (ref::flow_loss(tracks, npts, xp, C, W, H, t1, t2, T).loss -
                                        ref::flow_loss(tracks, npts, xm, C, W, H, t1, t2, T).loss) / (2 * h);
            worst = std::max(worst, std::abs(fd - r.grad[e]));
            ++checked;
            if (r.resid[n] > r.threshold) {
                CHECK(r.grad[e] == 0.0);
                ++dropped_checked;
            }
        }
    }
    MESSAGE("flow reference: " << r.valid << " valid, " << r.kept << " kept, " << checked << " entries checked ("
                               << skipped << " points skipped near a tie), max |fd - grad| " << worst
                               << " (max |grad| " << gmax << ")");
    CHECK(skipped < 10);
    CHECK(dropped_checked > 0);
    CHECK(worst <= 1e-6 * gmax);
}

TEST_CASE("train: flow loss value, kept count, threshold and gradient match the reference on every device") {
    struct Size { int W, H, npts; uint32_t seed; };
    const Size sizes[] = {{29, 19, 300, 1}, {64, 48, 2000, 2}, {7, 5, 30, 3}};
    for_each_device([&](Runtime& rt) {
        for (const auto& s : sizes) {
            INFO("image " << s.W << "x" << s.H << ", " << s.npts << " points");
            auto f = flow_case(s.W, s.H, s.npts, s.seed);
            auto r = ref::flow_loss(f.tracks, f.npts, f.extras, f.C, f.W, f.H, f.t1, f.t2, f.T);
            REQUIRE(r.valid > 10);
            // A tie at the threshold: the point one rank above gets the threshold point's residual (both kept).
            const size_t k = (size_t)r.valid * 98 / 100;
            const int pk = point_at_rank(r, k), pk1 = point_at_rank(r, k + 1);
            if (pk1 >= 0) {
                const size_t hw = (size_t)f.W * f.H;
                auto qpix = [&](int n) {
                    const double* a = &f.tracks[((size_t)f.t1 * f.npts + n) * 4];
                    return (size_t)std::nearbyint(a[1]) * f.W + (size_t)std::nearbyint(a[0]);
                };
                const double* bk = &f.tracks[((size_t)f.t2 * f.npts + pk) * 4];
                const double* b1 = &f.tracks[((size_t)f.t2 * f.npts + pk1) * 4];
                f.extras[qpix(pk1)] = b1[0] + (f.extras[qpix(pk)] - bk[0]);
                f.extras[hw + qpix(pk1)] = b1[1] + (f.extras[hw + qpix(pk)] - bk[1]);
                r = ref::flow_loss(f.tracks, f.npts, f.extras, f.C, f.W, f.H, f.t1, f.t2, f.T);
                CHECK(std::count(r.resid.begin(), r.resid.end(), r.threshold) >= 2);
            }
            int invalid = 0;
            for (double v : r.resid) invalid += v < 0;
            CHECK(invalid > 0);
            const float weight = 2.0f;
            const size_t n_ex = f.extras.size();
            auto out = device_flow(rt, f.tracks, f.npts, f.extras, f.C, f.W, f.H, f.t1, f.t2, f.T, weight,
                                   std::vector<float>(n_ex, 0.f));
            MESSAGE(s.W << "x" << s.H << ": valid " << r.valid << ", kept " << r.kept << ", threshold " << r.threshold
                        << ", loss " << r.loss << " (device " << out.stats[0] << ")");
            CHECK(out.stats[3] == (float)r.valid);
            CHECK(out.stats[1] == (float)r.kept);
            CHECK(out.stats[2] == (float)r.threshold);  // exact: one of the residuals
            CHECK(std::abs(out.stats[0] - r.loss) <= 1e-6 * r.loss);
            for (int n = 0; n < f.npts; ++n) {
                INFO("point " << n);
                CHECK(out.resid[n] == (float)r.resid[n]);  // exact on the 1/16 grid; -1 = not valid
            }
            std::vector<double> want(n_ex);
            for (size_t i = 0; i < n_ex; ++i) want[i] = (double)weight * r.grad[i];
            // the reference was computed with weight 1
            const auto d = compare(want, out.v_extras);
            const double gmax = max_abs(want);
            MESSAGE("  gradient rel l2 " << d.rel_l2 << ", max abs " << d.max_abs << " (max |ref| " << gmax << ")");
            CHECK(gmax > 0);
            CHECK(d.max_abs <= 1e-6 * gmax);
            // Added to what is there; the third plane and pixels without a kept point untouched.
            std::vector<float> pre(n_ex);
            std::mt19937 rng(9);
            for (auto& v : pre) v = (float)(gmax * uni(rng, -1, 1));
            auto acc = device_flow(rt, f.tracks, f.npts, f.extras, f.C, f.W, f.H, f.t1, f.t2, f.T, weight, pre);
            double worst = 0;
            for (size_t i = 0; i < n_ex; ++i) {
                if (want[i] == 0.0) CHECK(acc.v_extras[i] == pre[i]);
                worst = std::max(worst, std::abs((double)acc.v_extras[i] - ((double)pre[i] + want[i])));
            }
            CHECK(worst <= 1e-6 * gmax);
        }
    });
}

TEST_CASE("train: flow loss sums the gradient of points that share a query pixel, bitwise repeatably") {
    // Imported tracks resized to a smaller working size can put several query points on one pixel.
    for_each_device([&](Runtime& rt) {
        auto f = flow_case(16, 12, 512, 5, 24);
        for (int n = 0; n < f.npts; ++n) {  // all visible and on the image, so many points meet on each pixel
            f.tracks[((size_t)f.t1 * f.npts + n) * 4 + 2] = 1;
            f.tracks[((size_t)f.t2 * f.npts + n) * 4 + 2] = 1;
            double* a = &f.tracks[((size_t)f.t1 * f.npts + n) * 4];
            a[0] = std::clamp(a[0], 0.0, f.W - 1.0);
            a[1] = std::clamp(a[1], 0.0, f.H - 1.0);
        }
        const auto r = ref::flow_loss(f.tracks, f.npts, f.extras, f.C, f.W, f.H, f.t1, f.t2, f.T);
        const auto zero = std::vector<float>(f.extras.size(), 0.f);
        const auto a = device_flow(rt, f.tracks, f.npts, f.extras, f.C, f.W, f.H, f.t1, f.t2, f.T, 1.0f, zero);
        const auto b = device_flow(rt, f.tracks, f.npts, f.extras, f.C, f.W, f.H, f.t1, f.t2, f.T, 1.0f, zero);
        CHECK(a.stats[1] == (float)r.kept);
        const auto d = compare(r.grad, a.v_extras);
        MESSAGE("shared pixels: max abs " << d.max_abs << " (max |ref| " << max_abs(r.grad) << ")");
        CHECK(d.max_abs <= 1e-6 * max_abs(r.grad));
        CHECK(a.v_extras == b.v_extras);
    });
}

// ---------------------------------------------------------------------------------------------------
// Attribute MSE

TEST_CASE("train: reference attribute MSE gradient matches central finite differences") {
    const int W = 9, H = 7, C = 5, c0 = 2, K = 3;
    const auto ex = random_vec((size_t)C * W * H, 3, -1, 2), tg = random_vec((size_t)K * W * H, 4, 0, 1);
    const auto pw = random_vec(2 * (size_t)K, 6, 0.2, 3);  // pixel weights on (target > 0.5, else)
    const auto r = ref::attr_mse(ex, C, W, H, c0, K, tg, 1.5, pw);
    const double h = 1e-6;
    double worst = 0;
    for (size_t i = 0; i < ex.size(); ++i) {
        auto xp = ex, xm = ex;
        xp[i] += h;
        xm[i] -= h;
        const double fd =
            1.5 * (ref::attr_mse(xp, C, W, H, c0, K, tg, 1, pw).loss - ref::attr_mse(xm, C, W, H, c0, K, tg, 1, pw).loss) / (2 * h);
        worst = std::max(worst, std::abs(fd - r.grad[i]));
        if (i < (size_t)c0 * W * H) CHECK(r.grad[i] == 0.0);
    }
    CHECK(worst <= 1e-7 * max_abs(r.grad));
}

TEST_CASE("train: label pixel weights balance an object against the rest of its frame") {
    // A 10 x 10 frame: object 1 on 4 pixels, object 2 on 16, object 3 absent.
    std::vector<uint8_t> ids(100, 0);
    for (int i = 0; i < 4; ++i) ids[(size_t)i] = 1;
    for (int i = 10; i < 26; ++i) ids[(size_t)i] = 2;
    const auto none = label_pixel_weights(ids, 3, 0.f);
    for (float w : none) CHECK(w == 1.f);
    const auto full = label_pixel_weights(ids, 3, 1.f);
    REQUIRE(full.size() == 6);
    // balance 1: the object's pixels and the rest carry equal totals, the mean weight is 1.
    CHECK(std::abs(4 * full[0] - 96 * full[1]) < 1e-4);
    CHECK(std::abs(4 * full[0] + 96 * full[1] - 100) < 1e-3);
    CHECK(std::abs(16 * full[2] - 84 * full[3]) < 1e-4);
    CHECK(full[4] == 1.f);  // not in the frame
    CHECK(full[5] == 1.f);
    const auto half = label_pixel_weights(ids, 3, 0.5f);
    CHECK(half[0] > 1.f);
    CHECK(half[0] < full[0]);
    CHECK(std::abs(4 * half[0] + 96 * half[1] - 100) < 1e-3);
    // A one-pixel object of a large frame: capped.
    std::vector<uint8_t> big(1000000, 0);
    big[0] = 1;
    const auto cap = label_pixel_weights(big, 1, 1.f);
    CHECK(cap[0] / cap[1] <= kMaxLabelWeight * 2.0 + 1e-3);
    CHECK(label_pixel_weights({}, 2, 1.f) == std::vector<float>(4, 1.f));
}

TEST_CASE("train: attribute MSE value and gradient match the reference on every device") {
    struct Case { int W, H, C, c0, K; };
    const Case cases[] = {{37, 23, 5, 2, 3}, {16, 16, 1, 0, 1}, {130, 17, 7, 3, 4}};
    for_each_device([&](Runtime& rt) {
        const size_t wg = wg_of(rt);
        auto k_mse = rt.kernel("loss/attributes.cl", "attr_mse");
        auto k_red = rt.kernel("loss/attributes.cl", "attr_reduce", "-DATTR_WG=" + std::to_string(wg));
        for (const auto& c : cases) {
            INFO(c.W << "x" << c.H << " C " << c.C << " planes [" << c.c0 << ", " << c.c0 + c.K << ")");
            const size_t hw = (size_t)c.W * c.H, groups = (hw + wg - 1) / wg;
            const auto ex = random_vec((size_t)c.C * hw, 10 + c.W, -0.5, 1.5);
            const auto tg = random_vec((size_t)c.K * hw, 20 + c.W, 0, 1);
            const double weight = 3.0;
            const auto pw = random_vec(2 * (size_t)c.K, 30 + c.W, 0.2, 3);
            const auto r = ref::attr_mse(ex, c.C, c.W, c.H, c.c0, c.K, tg, weight, pw);
            const auto pre = random_vec(ex.size(), 5, -1e-3, 1e-3);
            auto dex = rt.upload(to_f(ex), "extras");
            auto dtg = rt.upload(to_f(tg), "target");
            auto dpw = rt.upload(to_f(pw), "pix_w");
            auto vex = rt.upload(to_f(pre), "v_extras");
            auto partials = rt.alloc<float>(groups, "partials");
            auto out = rt.alloc<float>(2, "out");
            rt.fill(out, -7.f);
            k_mse.args((uint32_t)hw, c.c0, c.K, (float)weight, dex, dtg, dpw, vex, partials, Local{wg * sizeof(float)});
            rt.launch(k_mse, Range(groups * wg), Range(wg));
            k_red.args((uint32_t)groups, 1u, partials, out);
            rt.launch(k_red, Range(wg), Range(wg));
            const auto o = rt.read(out);
            CHECK(o[0] == -7.f);  // the other slot untouched
            CHECK(std::abs(o[1] - r.loss) <= 1e-6 * r.loss);
            const auto got = rt.read(vex);
            double worst = 0;
            for (size_t i = 0; i < got.size(); ++i) {
                if (r.grad[i] == 0.0) CHECK(got[i] == (float)pre[i]);  // planes outside [c0, c0 + K)
                worst = std::max(worst, std::abs((double)got[i] - (pre[i] + r.grad[i])));
            }
            MESSAGE("loss " << r.loss << " device " << o[1] << ", gradient max abs err " << worst << " (max |ref| "
                            << max_abs(r.grad) << ")");
            CHECK(worst <= 1e-6 * max_abs(r.grad) + 2e-10);
        }
    });
}

TEST_CASE("train: reference flow loss on a hand-computed example") {
    // 4x4 image, T = 3, t1 = 0, t2 = 2; residuals 1 (conf 0.5) and 3 (conf 1); a third point hidden at t2,
    // a fourth off the image. floor(0.98 * 2) = 1: both valid points kept.
    const int W = 4, H = 4, T = 3, npts = 4;
    std::vector<double> tr((size_t)T * npts * 4, 0.0), ex(2 * 16, 0.0);
    auto set = [&](int t, int n, double x, double y, double vis, double conf) {
        double* d = &tr[((size_t)t * npts + n) * 4];
        d[0] = x, d[1] = y, d[2] = vis, d[3] = conf;
    };
    set(0, 0, 1, 1, 1, 1), set(2, 0, 3, 2, 1, 0.5);  // pixel 5; u2 = 4, v2 = 1 -> (1 + 1) / 2 = 1
    ex[5] = 4, ex[16 + 5] = 1;
    set(0, 1, 2.5, 0, 1, 1), set(2, 1, 0, 0, 1, 1);  // rint(2.5) = 2: pixel 2; (|-2| + |4|) / 2 = 3
    ex[2] = -2, ex[16 + 2] = 4;
    set(0, 2, 3, 3, 1, 1), set(2, 2, 0, 0, 0, 1);    // hidden at t2
    set(0, 3, 4.5, 0, 1, 1), set(2, 3, 0, 0, 1, 1);  // rint(4.5) = 4: off the image
    const auto r = ref::flow_loss(tr, npts, ex, 2, W, H, 0, 2, T, 1.0);
    CHECK(r.valid == 2);
    CHECK(r.kept == 2);
    CHECK(r.threshold == 3.0);
    CHECK(r.resid == std::vector<double>{1.0, 3.0, -1.0, -1.0});
    const double decay = std::exp(-4.0 / 3.0);
    CHECK(r.loss == doctest::Approx((0.5 * 1 + 1 * 3) * decay / (2 * 4)).epsilon(1e-14));
    CHECK(r.grad[5] == doctest::Approx(0.5 * decay * 0.5 / 8).epsilon(1e-14));
    CHECK(r.grad[16 + 5] == doctest::Approx(-0.5 * decay * 0.5 / 8).epsilon(1e-14));
    CHECK(r.grad[2] == doctest::Approx(-decay * 0.5 / 8).epsilon(1e-14));
    for_each_device([&](Runtime& rt) {
        const auto o = device_flow(rt, tr, npts, ex, 2, W, H, 0, 2, T, 1.0f, std::vector<float>(32, 0.f));
        CHECK(o.stats[0] == doctest::Approx(r.loss).epsilon(1e-6));
        CHECK(o.stats[1] == 2.f);
        CHECK(o.stats[2] == 3.f);
        CHECK(o.stats[3] == 2.f);
        CHECK(compare(r.grad, o.v_extras).max_abs <= 1e-7);
    });
}

TEST_CASE("train: flow loss compares the alpha-normalised position channels, low-alpha pixels hold no residual") {
    // The position channels blend with weights summing to the pixel's alpha: a half-covered pixel whose
    // Gaussians all sit exactly on the track at t2 renders 0.5 x target and must have residual 0 (the loss
    // compared the raw channel with the target before, reading 0.5 x target as a residual of half the position).
    const int W = 4, H = 4, T = 3, npts = 3;
    std::vector<double> tr((size_t)T * npts * 4, 0.0), ex(2 * 16, 0.0), alpha(16, 1.0);
    auto set = [&](int t, int n, double x, double y) {
        double* d = &tr[((size_t)t * npts + n) * 4];
        d[0] = x, d[1] = y, d[2] = 1, d[3] = 1;
    };
    set(0, 0, 1, 1), set(2, 0, 3, 2);  // pixel 5, alpha 0.5, rendered 0.5 x (3, 2): on the track
    alpha[5] = 0.5, ex[5] = 1.5, ex[16 + 5] = 1.0;
    set(0, 1, 2, 0), set(2, 1, 2, 2);  // pixel 2, alpha 0.25, rendered 0.25 x (4, 2): residual (2 + 0) / 2 = 1
    alpha[2] = 0.25, ex[2] = 1.0, ex[16 + 2] = 0.5;
    set(0, 2, 3, 3), set(2, 2, 0, 0);  // pixel 15, alpha 0.01 < min_alpha: not valid
    alpha[15] = 0.01, ex[15] = 7, ex[16 + 15] = 7;
    const auto r = ref::flow_loss(tr, npts, ex, 2, W, H, 0, 2, T, 1.0, &alpha, 0.05);
    CHECK(r.resid == std::vector<double>{0.0, 1.0, -1.0});
    CHECK(r.valid == 2);
    const double decay = std::exp(-4.0 / 3.0);
    CHECK(r.grad[2] == doctest::Approx(decay * 0.5 / (2 * 4) / 0.25).epsilon(1e-14));  // sign / alpha
    CHECK(r.grad[16 + 2] == 0.0);
    const auto unnormalised = ref::flow_loss(tr, npts, ex, 2, W, H, 0, 2, T, 1.0);
    CHECK(unnormalised.resid[0] > 1.0);  // what the channel read without the division
    for_each_device([&](Runtime& rt) {
        const auto o = device_flow(rt, tr, npts, ex, 2, W, H, 0, 2, T, 1.0f, std::vector<float>(32, 0.f), &alpha, 0.05f);
        CHECK(o.resid[0] == 0.f);
        CHECK(o.resid[1] == 1.f);
        CHECK(o.resid[2] == -1.f);
        CHECK(o.stats[3] == 2.f);
        CHECK(o.stats[0] == doctest::Approx(r.loss).epsilon(1e-6));
        CHECK(compare(r.grad, o.v_extras).max_abs <= 1e-7);
        // Random alphas: device against the reference, and the reference against finite differences.
        auto f = flow_case(29, 19, 300, 7);
        auto al = random_vec((size_t)f.W * f.H, 8, 0.02, 1.0);
        const auto rr = ref::flow_loss(f.tracks, f.npts, f.extras, f.C, f.W, f.H, f.t1, f.t2, f.T, 2.0, &al, 0.05);
        CHECK(rr.valid > 50);
        const auto od = device_flow(rt, f.tracks, f.npts, f.extras, f.C, f.W, f.H, f.t1, f.t2, f.T, 2.0f,
                                    std::vector<float>(f.extras.size(), 0.f), &al, 0.05f);
        CHECK(od.stats[3] == (float)rr.valid);
        CHECK(std::abs(od.stats[0] - rr.loss) <= 1e-5 * rr.loss);
        CHECK(compare(rr.grad, od.v_extras).max_abs <= 1e-5 * max_abs(rr.grad));
    });
}

// ---------------------------------------------------------------------------------------------------
// Extra render channels

namespace {
struct ExtrasCase {
    int n, NB, A, W, H;
    std::vector<double> means, coefs, attrs, basis2;
    std::array<double, 9> Rv;
    std::array<double, 3> tv;
};
ExtrasCase extras_case(int n, int P, int L, int A, bool identity, uint32_t seed) {
    std::mt19937 rng(seed);
    ExtrasCase c{n, P + 2 * L, A, 41, 27, {}, {}, {}, {}, {}, {}};
    c.means = random_vec((size_t)n * 3, seed + 1, -1, 1);
    c.coefs = random_vec((size_t)n * c.NB * 3, seed + 2, -0.3, 0.3);
    c.attrs = random_vec((size_t)n * A, seed + 3, -2, 2);
    c.basis2 = as_float(trajectory_basis(P, L, 0.37));
    c.Rv = identity ? ref::Mat3{1, 0, 0, 0, 1, 0, 0, 0, 1} : as_float_mat(random_rotation(rng));
    c.tv = identity ? std::array<double, 3>{0, 0, 0} : std::array<double, 3>{0.1, -0.05, 0.2};
    return c;
}
}  // namespace

TEST_CASE("train: build_extras matches the reference and extras_backward is its exact adjoint on every device") {
    struct Cfg { int P, L, A, F; bool identity; };
    const Cfg cfgs[] = {{2, 1, 3, 2, false}, {2, 1, 3, 2, true}, {3, 0, 0, 2, true}, {1, 2, 4, 0, true}};
    for_each_device([&](Runtime& rt) {
        const size_t wg = wg_of(rt);
        for (const auto& g : cfgs) {
            INFO("P " << g.P << " L " << g.L << " F " << g.F << " A " << g.A << (g.identity ? " identity view" : " moved view"));
            auto k_build = rt.kernel("train/extras.cl", "build_extras", traj_defines(g.P, g.L));
            auto k_bwd = rt.kernel("train/extras.cl", "extras_backward", traj_defines(g.P, g.L));
            auto k_pos = rt.kernel("train/extras.cl", "eval_positions", traj_defines(g.P, g.L));
            const int n = 77, C = g.F + g.A;
            const auto c = extras_case(n, g.P, g.L, g.A, g.identity, 31 + g.P + g.A);
            const auto view = view16(c.Rv, c.tv);
            auto nonempty = [](std::vector<float> v) {
                if (v.empty()) v.push_back(0.f);
                return v;
            };
            auto basis2 = rt.upload(to_f(c.basis2), "basis2");
            auto build = [&](const std::vector<double>& m, const std::vector<double>& pc, const std::vector<double>& at) {
                auto dm = rt.upload(to_f(m), "means");
                auto dc = rt.upload(to_f(pc), "pos_coefs");
                auto da = rt.upload(nonempty(to_f(at)), "attrs");
                auto out = rt.alloc<float>((size_t)n * C, "extras");
                auto pos2 = rt.alloc<float>((size_t)n * 3, "pos2");  // the trainer's positions at t2, then the channels
                k_pos.args((uint32_t)n, dm, dc, basis2, pos2);
                rt.launch(k_pos, Range(round_up(n, wg)), Range(wg));
                k_build.args((uint32_t)n, c.W, c.H, view, g.F, g.A, pos2, da, out);
                rt.launch(k_build, Range(round_up(n, wg)), Range(wg));
                return rt.read(out);
            };
            // Values.
            const auto want = ref::build_extras(c.means, c.coefs, c.basis2, c.attrs, n, g.A, g.F, c.W, c.H, c.Rv, c.tv);
            const auto got = build(c.means, c.coefs, c.attrs);
            double pos_err = 0;
            for (int i = 0; i < n; ++i) {
                for (int k = 0; k < g.F; ++k) pos_err = std::max(pos_err, std::abs(got[(size_t)i * C + k] - want[(size_t)i * C + k]));
                for (int a = 0; a < g.A; ++a) CHECK(got[(size_t)i * C + g.F + a] == (float)c.attrs[(size_t)i * g.A + a]);
            }
            MESSAGE("projected position max abs error " << pos_err << " px");
            CHECK(pos_err <= 2e-6 * std::max(c.W, c.H));

            // Adjoint: J x = build(x) - build(0) (the map is affine), J^T y = extras_backward(y).
            const auto xm = random_vec(c.means.size(), 61, -1, 1), xc = random_vec(c.coefs.size(), 62, -1, 1),
                       xa = random_vec(c.attrs.size(), 63, -1, 1);
            const auto y = random_vec((size_t)n * C, 64, -1, 1);
            const auto b0 = build(std::vector<double>(xm.size(), 0.0), std::vector<double>(xc.size(), 0.0),
                                  std::vector<double>(xa.size(), 0.0));
            const auto bx = build(xm, xc, xa);
            // The kernel adds to the gradient on the position at t2, which the trainer's Adam carries to the
            // means and (through basis2) the coefficients: a gradient already there (pre_m) reaches them as
            // pre_m and pre_c.
            const auto pre_m = random_vec(xm.size(), 65, -1, 1);
            std::vector<double> pre_c(xc.size());
            for (int i = 0; i < n; ++i)
                for (int j = 0; j < c.NB; ++j)
                    for (int q = 0; q < 3; ++q)
                        pre_c[((size_t)i * c.NB + j) * 3 + q] = (double)(float)c.basis2[j] * (float)pre_m[3 * i + q];
            auto vy = rt.upload(nonempty(to_f(y)), "v_extras");
            auto vm = rt.upload(to_f(pre_m), "v_mu2");
            auto zero = rt.upload(std::vector<float>(xm.size(), 0.f), "v_mu1");
            auto va = rt.upload(nonempty(std::vector<float>(xa.size(), 123.f)), "v_attrs");
            k_bwd.args((uint32_t)n, c.W, c.H, view, g.F, g.A, vy, vm, va);
            rt.launch(k_bwd, Range(round_up(n, wg)), Range(wg));
            auto [gm, gc] = expand_positions(rt, zero, vm, basis2, basis2, c.NB, (size_t)n);
            const auto ga = rt.read(va);
            double lhs = 0, rhs = 0, scale = 0;
            for (size_t i = 0; i < y.size(); ++i) {
                lhs += ((double)bx[i] - (double)b0[i]) * y[i];
                scale += std::abs(((double)bx[i] - (double)b0[i]) * y[i]);
            }
            for (size_t i = 0; i < xm.size(); ++i) rhs += xm[i] * ((double)gm[i] - pre_m[i]);
            for (size_t i = 0; i < xc.size(); ++i) rhs += xc[i] * ((double)gc[i] - pre_c[i]);
            for (size_t i = 0; i < xa.size(); ++i) rhs += xa[i] * (double)ga[i];
            MESSAGE("<J x, y> " << lhs << ", <x, J^T y> " << rhs << " (sum |terms| " << scale << ")");
            CHECK(std::abs(lhs - rhs) <= 1e-5 * scale);
            // Element by element against the reference's J (columns by unit steps, exact for an affine map).
            double worst = 0, gscale = 0;
            for (int i = 0; i < n; ++i) {
                std::vector<double> m1(c.means.begin() + 3 * i, c.means.begin() + 3 * i + 3);
                std::vector<double> c1(c.coefs.begin() + (size_t)i * c.NB * 3, c.coefs.begin() + (size_t)(i + 1) * c.NB * 3);
                std::vector<double> a1(c.attrs.begin() + (size_t)i * g.A, c.attrs.begin() + (size_t)(i + 1) * g.A);
                const auto base = ref::build_extras(m1, c1, c.basis2, a1, 1, g.A, g.F, c.W, c.H, c.Rv, c.tv);
                auto column_dot = [&](const std::vector<double>& e) {
                    double s = 0;
                    for (int k = 0; k < C; ++k) s += (e[k] - base[k]) * y[(size_t)i * C + k];
                    return s;
                };
                for (int q = 0; q < 3; ++q) {
                    auto mp = m1;
                    mp[q] += 1;
                    const double want_g = pre_m[3 * i + q] + column_dot(ref::build_extras(mp, c1, c.basis2, a1, 1, g.A, g.F, c.W, c.H, c.Rv, c.tv));
                    worst = std::max(worst, std::abs(gm[3 * i + q] - want_g));
                    gscale = std::max(gscale, std::abs(want_g));
                }
                for (int q = 0; q < c.NB * 3; ++q) {
                    auto cp = c1;
                    cp[q] += 1;
                    const double want_g = pre_c[(size_t)i * c.NB * 3 + q] +
                                          column_dot(ref::build_extras(m1, cp, c.basis2, a1, 1, g.A, g.F, c.W, c.H, c.Rv, c.tv));
                    worst = std::max(worst, std::abs(gc[(size_t)i * c.NB * 3 + q] - want_g));
                }
                for (int a = 0; a < g.A; ++a) CHECK(ga[(size_t)i * g.A + a] == (float)y[(size_t)i * C + g.F + a]);
            }
            MESSAGE("J^T y max abs error " << worst << " (max |ref| " << gscale << ")");
            CHECK(worst <= 1e-6 * std::max(gscale, 1.0));
            if (g.F == 0) {  // no position channels: the position gradients are left as they were
                CHECK(gm == to_f(pre_m));
                CHECK(compare(pre_c, gc).max_abs <= 1e-6);
            }
        }
    });
}

// ---------------------------------------------------------------------------------------------------
// ARAP

namespace {

constexpr int kK = 5;  // ARAP_K of kernels/train/arap.cl

// best_rotation() of arap.cl on its own, through a test kernel appended to the file's source.
std::vector<float> device_best_rotation(Runtime& rt, const std::vector<ref::Mat3>& S) {
    const std::string src = rt.sources().resolve("train/arap.cl") + R"CL(
__kernel void test_best_rotation(const uint n, __global const float* S, __global float* R) {
    const uint i = get_global_id(0);
    if (i >= n) return;
    float s[9], r[9];
    for (int k = 0; k < 9; ++k) s[k] = S[9 * i + k];
    best_rotation(s, r);
    for (int k = 0; k < 9; ++k) R[9 * i + k] = r[k];
}
)CL";
    auto k = rt.kernel(rt.program_from_source("test_best_rotation.cl", src, traj_defines(1, 0)), "test_best_rotation");
    std::vector<float> flat;
    for (const auto& m : S)
        for (double v : m) flat.push_back((float)v);
    auto dS = rt.upload(flat, "S");
    auto dR = rt.alloc<float>(flat.size(), "R");
    const size_t wg = wg_of(rt);
    k.args((uint32_t)S.size(), dS, dR);
    rt.launch(k, Range(round_up(S.size(), wg)), Range(wg));
    return rt.read(dR);
}

ref::Mat3 mat_mul(const ref::Mat3& a, const ref::Mat3& b) {
    ref::Mat3 c{};
    for (int r = 0; r < 3; ++r)
        for (int k = 0; k < 3; ++k)
            for (int q = 0; q < 3; ++q) c[3 * r + q] += a[3 * r + k] * b[3 * k + q];
    return c;
}
ref::Mat3 transpose(const ref::Mat3& a) { return {a[0], a[3], a[6], a[1], a[4], a[7], a[2], a[5], a[8]}; }
double det3(const ref::Mat3& a) {
    return a[0] * (a[4] * a[8] - a[5] * a[7]) - a[1] * (a[3] * a[8] - a[5] * a[6]) + a[2] * (a[3] * a[7] - a[4] * a[6]);
}

// A model whose trajectories pass through p1 at basis1 and p2 at basis2 (random other coefficients), rounded
// to float; returns means [N,3], pos_coefs [N,NB,3].
struct Traj {
    std::vector<double> means, coefs, basis1, basis2;
    int n, NB;
};
Traj trajectories(const std::vector<double>& p1, const std::vector<double>& p2, int P, int L, double tau1, double tau2,
                  uint32_t seed) {
    std::mt19937 rng(seed);
    Traj t;
    t.n = (int)(p1.size() / 3);
    t.NB = P + 2 * L;
    t.basis1 = as_float(trajectory_basis(P, L, tau1));
    t.basis2 = as_float(trajectory_basis(P, L, tau2));
    REQUIRE(P >= 1);
    REQUIRE(t.basis1[0] != t.basis2[0]);
    t.means.resize(p1.size());
    t.coefs.assign((size_t)t.n * t.NB * 3, 0.0);
    for (int i = 0; i < t.n; ++i)
        for (int c = 0; c < 3; ++c) {
            double r1 = 0, r2 = 0;
            for (int j = 1; j < t.NB; ++j) {
                const double v = uni(rng, -0.2, 0.2);
                t.coefs[((size_t)i * t.NB + j) * 3 + c] = v;
                r1 += t.basis1[j] * v;
                r2 += t.basis2[j] * v;
            }
            const double c0 = (p2[3 * i + c] - p1[3 * i + c] - (r2 - r1)) / (t.basis2[0] - t.basis1[0]);
            t.coefs[((size_t)i * t.NB) * 3 + c] = c0;
            t.means[3 * i + c] = p1[3 * i + c] - t.basis1[0] * c0 - r1;
        }
    t.means = as_float(t.means);
    t.coefs = as_float(t.coefs);
    return t;
}

struct ArapDev {
    std::vector<float> pos1;
    std::vector<int32_t> nbr;
    std::vector<float> node_energy, v_means, v_coefs;
    float total = 0;
};
// eval_positions + arap_knn (unless nbr is given), then the fit's ArapTerm with those nodes and neighbours
// (energy, records sorted by Gaussian, scatter, total).
ArapDev device_arap(Runtime& rt, int P, int L, const Traj& t, const std::vector<uint32_t>& nodes, float weight,
                    float radius2, const std::vector<int32_t>* nbr_given, const std::vector<double>& pre1,
                    const std::vector<double>& pre2) {
    const std::string defs = traj_defines(P, L);
    auto k_pos = rt.kernel("train/extras.cl", "eval_positions", defs);
    auto k_knn = rt.kernel("train/arap.cl", "arap_knn", defs);
    const size_t wg = wg_of(rt);
    const uint32_t n = (uint32_t)t.n, m = (uint32_t)nodes.size();
    GaussianBuffers params, grads;
    params.means = rt.upload(to_f(t.means), "means");
    params.pos_coefs = rt.upload(to_f(t.coefs), "pos_coefs");
    auto b1 = rt.upload(to_f(t.basis1), "basis1");
    auto b2 = rt.upload(to_f(t.basis2), "basis2");
    auto dnodes = rt.upload(nodes, "nodes");
    auto pos = rt.alloc<float>(3 * n, "positions");
    auto nbr = rt.alloc<int32_t>((size_t)m * kK, "nbr");
    auto v1 = rt.upload(to_f(pre1), "v_mu1"), v2 = rt.upload(to_f(pre2), "v_mu2");
    k_pos.args(n, params.means, params.pos_coefs, b1, pos);
    rt.launch(k_pos, Range(round_up(n, wg)), Range(wg));
    if (nbr_given) rt.write(nbr, *nbr_given);
    else {
        k_knn.args(m, n, radius2, dnodes, pos, nbr);
        rt.launch(k_knn, Range(round_up(m, wg)), Range(wg));
    }
    ModelConfig mc;
    mc.P = P;
    mc.L = L;
    TrainConfig cfg;
    cfg.arap_nodes = (int)m;
    cfg.w_arap = weight;
    ArapTerm term(rt, mc, cfg);
    REQUIRE(term.restore(nodes, rt.read(nbr), n));
    term.compute(params, b1, b2, v1, v2);
    ArapDev d;
    d.pos1 = rt.read(pos);
    d.nbr = rt.read(nbr);
    d.node_energy = rt.read(term.node_energy());
    std::tie(d.v_means, d.v_coefs) = expand_positions(rt, v1, v2, b1, b2, t.NB, (size_t)t.n);
    d.total = rt.read(term.energy())[0];
    return d;
}

// Random cloud at t1 and a rotated, moved and slightly deformed copy at t2.
struct Cloud {
    std::vector<double> p1, p2;
    ref::Mat3 Q;
};
Cloud cloud(int n, uint32_t seed, double noise) {
    std::mt19937 rng(seed);
    Cloud c;
    c.Q = random_rotation(rng);
    const double t[3] = {0.1, -0.2, 0.05};
    for (int i = 0; i < n; ++i) {
        const double p[3] = {uni(rng, -0.5, 0.5), uni(rng, -0.5, 0.5), uni(rng, 0.8, 1.2)};
        const auto q = mat_vec(c.Q, p);
        for (int k = 0; k < 3; ++k) {
            c.p1.push_back(p[k]);
            c.p2.push_back(q[k] + t[k] + noise * uni(rng, -1, 1));
        }
    }
    return c;
}

std::vector<uint32_t> pick_nodes(int n, int m, uint32_t seed) {
    std::vector<uint32_t> idx((size_t)n);
    std::iota(idx.begin(), idx.end(), 0u);
    std::mt19937 rng(seed);
    std::shuffle(idx.begin(), idx.end(), rng);
    idx.resize((size_t)m);
    return idx;
}

// Every node's first K + 1 squared distances apart by a relative 1e-4 and away from the radius, so float
// and double agree on the neighbour sets.
bool distances_distinct(const std::vector<uint32_t>& nodes, const std::vector<double>& pos, double radius2) {
    const int n = (int)(pos.size() / 3);
    for (uint32_t i : nodes) {
        std::vector<double> d;
        for (int j = 0; j < n; ++j) {
            if (j == (int)i) continue;
            double s = 0;
            for (int c = 0; c < 3; ++c) s += (pos[3 * j + c] - pos[3 * i + c]) * (pos[3 * j + c] - pos[3 * i + c]);
            d.push_back(s);
        }
        std::sort(d.begin(), d.end());
        for (size_t k = 0; k + 1 < d.size() && k <= (size_t)kK; ++k)
            if (d[k + 1] - d[k] < 1e-4 * d[k + 1]) return false;
        for (size_t k = 0; k < d.size() && k <= (size_t)kK; ++k)
            if (std::abs(d[k] - radius2) < 1e-4 * radius2) return false;
    }
    return true;
}

}  // namespace

TEST_CASE("train: device best rotation matches Eigen's SVD (reflections, rank 2, repeated singular values)") {
    std::mt19937 rng(5);
    std::vector<ref::Mat3> S;
    std::vector<std::string> what;
    for (int k = 0; k < 40; ++k) {  // U diag(s) V^T, s distinct in [0.5, 2], det of either sign
        const auto U = random_rotation(rng), V = random_rotation(rng);
        double s[3] = {uni(rng, 1.5, 2.0), uni(rng, 1.0, 1.3), uni(rng, 0.5, 0.8)};
        if (k % 2) s[2] = -s[2];  // a reflection: det S < 0
        if (k % 5 == 0) s[2] = 0;  // rank 2: coplanar edges
        ref::Mat3 D{s[0], 0, 0, 0, s[1], 0, 0, 0, s[2]};
        S.push_back(as_float_mat(mat_mul(mat_mul(U, D), transpose(V))));
        what.push_back(k % 5 == 0 ? "rank 2" : k % 2 ? "det < 0" : "generic");
    }
    // Structured cases of real neighbourhoods: a rotation of a symmetric edge covariance with equal diagonal
    // (a square grid: 4 axis neighbours and one diagonal), isotropic, and a pure rotation.
    const auto Q = as_float_mat(random_rotation(rng));
    S.push_back(as_float_mat(mat_mul(Q, {3, 1, 0, 1, 3, 0, 0, 0, 0})));
    what.push_back("grid, rank 2, equal diagonal");
    S.push_back(as_float_mat(mat_mul(Q, {1.25, 1, 0, 1, 1.25, 0, 0, 0, 0.5})));
    what.push_back("equal diagonal, full rank");
    S.push_back(as_float_mat(mat_mul(Q, {2, 0, 0, 0, 2, 0, 0, 0, 2})));
    what.push_back("isotropic");
    S.push_back({1.25, 1, 0, 1, 1.25, 0, 0, 0, 0.5});
    what.push_back("symmetric positive definite, equal diagonal (R = I)");
    for_each_device([&](Runtime& rt) {
        const auto R = device_best_rotation(rt, S);
        double worst = 0;
        for (size_t i = 0; i < S.size(); ++i) {
            INFO("case " << i << ": " << what[i]);
            const auto want = ref::best_rotation(S[i]);
            ref::Mat3 got;
            for (int k = 0; k < 9; ++k) got[k] = R[9 * i + k];
            CHECK(det3(want) == doctest::Approx(1.0).epsilon(1e-12));
            CHECK(mat_diff(mat_mul(want, transpose(want)), {1, 0, 0, 0, 1, 0, 0, 0, 1}) <= 1e-12);
            const double e = mat_diff(got, want);
            worst = std::max(worst, e);
            CHECK(e <= 2e-5);
            if (i >= S.size() - 4 && i + 1 < S.size()) CHECK(mat_diff(want, Q) <= 1e-6);
            if (i + 1 == S.size()) CHECK(mat_diff(want, {1, 0, 0, 0, 1, 0, 0, 0, 1}) <= 1e-12);
        }
        MESSAGE("best rotation: max abs error " << worst << " over " << S.size() << " matrices");
    });
}

TEST_CASE("train: reference ARAP gradient matches finite differences, with R frozen and with R refitted") {
    const int P = 2, L = 1, n = 40;
    const auto c = cloud(n, 21, 0.05);
    const auto t = trajectories(c.p1, c.p2, P, L, 0.2, 0.7, 4);
    const auto nodes = pick_nodes(n, 12, 3);
    const auto nbr = ref::knn(nodes, ref::positions(t.means, t.coefs, t.basis1, n), n, kK, 0.2 * 0.2);
    const double weight = 0.7;
    const auto r = ref::arap(nodes, nbr, kK, t.means, t.coefs, n, t.NB, t.basis1, t.basis2, weight);
    REQUIRE(r.energy > 0);
    const double gmax = std::max(max_abs(r.v_means), max_abs(r.v_pos_coefs)), h = 1e-6;
    double worst_frozen = 0, worst_refit = 0;
    auto energy = [&](const std::vector<double>& m, const std::vector<double>& pc, bool frozen) {
        return ref::arap(nodes, nbr, kK, m, pc, n, t.NB, t.basis1, t.basis2, weight, frozen ? &r.R : nullptr).energy;
    };
    for (int which = 0; which < 2; ++which) {
        const auto& base = which == 0 ? t.means : t.coefs;
        const auto& grad = which == 0 ? r.v_means : r.v_pos_coefs;
        for (size_t i = 0; i < base.size(); ++i) {
            auto xp = base, xm = base;
            xp[i] += h;
            xm[i] -= h;
            for (int frozen = 1; frozen >= 0; --frozen) {
                const double fd = which == 0 ? (energy(xp, t.coefs, frozen) - energy(xm, t.coefs, frozen)) / (2 * h)
                                             : (energy(t.means, xp, frozen) - energy(t.means, xm, frozen)) / (2 * h);
                double& w = frozen ? worst_frozen : worst_refit;
                w = std::max(w, std::abs(fd - grad[i]));
            }
        }
    }
    MESSAGE("ARAP reference: energy " << r.energy << ", max |fd - grad| with R frozen " << worst_frozen
                                      << ", with R refitted " << worst_refit << " (max |grad| " << gmax << ")");
    CHECK(worst_frozen <= 1e-7 * gmax);
    // E(x) = min_R f(x, R): by the envelope theorem the frozen-R gradient is the whole gradient.
    CHECK(worst_refit <= 1e-5 * gmax);
    // A Gaussian no node touches gets no gradient.
    std::set<int> touched(nodes.begin(), nodes.end());
    for (int j : nbr) touched.insert(j);
    for (int i = 0; i < n; ++i)
        if (!touched.count(i)) CHECK(r.v_means[3 * i] == 0.0);
}

TEST_CASE("train: ARAP positions, neighbours, energy and gradient match the reference on every device") {
    const int P = 2, L = 1, n = 60, M = 20;
    const double radius2 = 0.17 * 0.17;
    const auto c = cloud(n, 8, 0.04);
    const auto t = trajectories(c.p1, c.p2, P, L, 0.25, 0.8, 9);
    const auto nodes = pick_nodes(n, M, 10);
    const auto p1 = ref::positions(t.means, t.coefs, t.basis1, n);
    REQUIRE(distances_distinct(nodes, p1, radius2));
    const auto nbr = ref::knn(nodes, p1, n, kK, radius2);
    const int dropped = (int)std::count(nbr.begin(), nbr.end(), -1);
    MESSAGE("neighbours beyond the radius dropped: " << dropped << " of " << nbr.size());
    REQUIRE(dropped > 0);
    REQUIRE(dropped < M * 2);
    for (size_t a = 0; a < nodes.size(); ++a)
        for (int k = 0; k < 3; ++k) REQUIRE(nbr[a * kK + k] >= 0);
    const double weight = 0.1;
    const auto r = ref::arap(nodes, nbr, kK, t.means, t.coefs, n, t.NB, t.basis1, t.basis2, weight);
    // Gradients already there (on the positions at t1 and t2): the term adds to them.
    const auto pre1 = random_vec(t.means.size(), 1, -1e-3, 1e-3), pre2 = random_vec(t.means.size(), 2, -1e-3, 1e-3);
    for_each_device([&](Runtime& rt) {
        const auto d = device_arap(rt, P, L, t, nodes, (float)weight, (float)radius2, nullptr, pre1, pre2);
        CHECK(compare(p1, d.pos1).max_abs <= 1e-6);
        CHECK(std::vector<int>(d.nbr.begin(), d.nbr.end()) == nbr);
        double worst_node = 0;
        for (int a = 0; a < M; ++a) worst_node = std::max(worst_node, std::abs(d.node_energy[a] - r.node_energy[a]) / r.node_energy[a]);
        std::vector<double> gm(pre1.size()), gc(r.v_pos_coefs);
        for (size_t i = 0; i < gm.size(); ++i) gm[i] = pre1[i] + pre2[i] + r.v_means[i];
        for (size_t i = 0; i < (size_t)t.n; ++i)
            for (int j = 0; j < t.NB; ++j)
                for (int c3 = 0; c3 < 3; ++c3)
                    gc[(i * t.NB + j) * 3 + c3] += t.basis1[j] * pre1[3 * i + c3] + t.basis2[j] * pre2[3 * i + c3];
        const auto em = compare(gm, d.v_means), ec = compare(gc, d.v_coefs);
        const double gmax = std::max(max_abs(r.v_means), max_abs(r.v_pos_coefs));
        MESSAGE("energy " << r.energy << " device " << d.total << ", worst node rel err " << worst_node
                          << "; v_means max abs " << em.max_abs << ", v_pos_coefs max abs " << ec.max_abs << " (max |ref| "
                          << gmax << ")");
        CHECK(std::abs(d.total - r.energy) <= 2e-5 * r.energy);
        CHECK(worst_node <= 5e-5);
        CHECK(em.max_abs <= 1e-4 * gmax);
        CHECK(ec.max_abs <= 1e-4 * gmax);
    });
}

TEST_CASE("train: ARAP of a rigid motion is zero and its rotation is the motion's, also on a square grid") {
    // A random cloud rotated and moved; a square grid at constant depth (the init from grid tracks without
    // a depth prior) rotated and moved; the same grid only moved, with every position exact in float (a
    // static region of such an init): planar neighbourhoods whose edge covariance has an equal diagonal.
    for (int config = 0; config < 3; ++config) {
        const std::string names[] = {"random cloud", "rotated square grid", "translated square grid, exact"};
        INFO(names[config]);
        Cloud c = cloud(50, 30, 0.0);
        if (config > 0) {
            if (config == 2) c.Q = {1, 0, 0, 0, 1, 0, 0, 0, 1};
            c.p1.clear();
            c.p2.clear();
            for (int y = 0; y < 7; ++y)
                for (int x = 0; x < 7; ++x) {
                    const double p[3] = {-0.375 + 0.125 * x, -0.375 + 0.125 * y, 1.0};
                    const auto q = mat_vec(c.Q, p);
                    for (int k = 0; k < 3; ++k) c.p1.push_back(p[k]), c.p2.push_back(q[k] + 0.0625 * k);
                }
        }
        const int n = (int)(c.p1.size() / 3);
        const int P = 1, L = config == 2 ? 0 : 1;
        const auto t = config == 2 ? trajectories(c.p1, c.p2, P, L, 0.0, 1.0, 12) : trajectories(c.p1, c.p2, P, L, 0.1, 0.9, 12);
        const auto nodes = config ? std::vector<uint32_t>{8, 16, 24, 32, 40} : pick_nodes(n, 15, 4);
        const auto p1 = ref::positions(t.means, t.coefs, t.basis1, n), p2 = ref::positions(t.means, t.coefs, t.basis2, n);
        if (config == 2) CHECK(p1 == c.p1);  // exact
        const auto nbr = ref::knn(nodes, p1, n, kK, 1.0);
        const std::vector<int32_t> nbr32(nbr.begin(), nbr.end());
        const auto r = ref::arap(nodes, nbr, kK, t.means, t.coefs, n, t.NB, t.basis1, t.basis2, 1.0);
        double edge2 = 0;  // the energy's scale: the mean squared edge
        std::vector<ref::Mat3> S(nodes.size(), ref::Mat3{});
        for (size_t a = 0; a < nodes.size(); ++a) {
            CHECK(mat_diff(r.R[a], c.Q) <= 1e-5);
            for (int k = 0; k < kK; ++k) {
                const int j = nbr[a * kK + k], i = (int)nodes[a];
                for (int q = 0; q < 3; ++q) edge2 += std::pow(p2[3 * j + q] - p2[3 * i + q], 2) / (nodes.size() * kK);
                for (int rr = 0; rr < 3; ++rr)
                    for (int cc = 0; cc < 3; ++cc)
                        S[a][3 * rr + cc] += (p2[3 * j + rr] - p2[3 * i + rr]) * (p1[3 * j + cc] - p1[3 * i + cc]);
            }
        }
        CHECK(r.energy <= 1e-10 * edge2);
        const auto zero_m = std::vector<double>(t.means.size(), 0.0);
        for_each_device([&](Runtime& rt) {
            const auto d = device_arap(rt, P, L, t, nodes, 1.0f, 1.0f, &nbr32, zero_m, zero_m);
            MESSAGE(names[config] << ": device energy " << d.total << " (mean squared edge " << edge2 << ")");
            CHECK(d.total <= 1e-8 * edge2);
            CHECK(max_abs(to_d(d.v_means)) <= 1e-5);
            const auto R = device_best_rotation(rt, S);
            for (size_t a = 0; a < nodes.size(); ++a) {
                ref::Mat3 got;
                for (int k = 0; k < 9; ++k) got[k] = R[9 * a + k];
                INFO("node " << nodes[a]);
                CHECK(mat_diff(got, c.Q) <= 2e-5);
            }
        });
    }
}

TEST_CASE("train: ARAP neighbours match a brute-force search, the radius keeps the first 3 always") {
    const int P = 1, L = 0, n = 45;
    const auto c = cloud(n, 14, 0.01);
    const auto t = trajectories(c.p1, c.p2, P, L, 0.0, 1.0, 15);
    const auto nodes = pick_nodes(n, 30, 16);
    const auto p1 = ref::positions(t.means, t.coefs, t.basis1, n);
    const auto zero_m = std::vector<double>(t.means.size(), 0.0);
    for_each_device([&](Runtime& rt) {
        for (double radius : {1e-4, 0.15, 0.2, 10.0}) {
            INFO("radius " << radius);
            REQUIRE(distances_distinct(nodes, p1, radius * radius));
            const auto want = ref::knn(nodes, p1, n, kK, radius * radius);
            const auto d = device_arap(rt, P, L, t, nodes, 1.0f, (float)(radius * radius), nullptr, zero_m, zero_m);
            CHECK(std::vector<int>(d.nbr.begin(), d.nbr.end()) == want);
            const int dropped = (int)std::count(want.begin(), want.end(), -1);
            if (radius < 1e-3) CHECK(dropped == 2 * (int)nodes.size());  // only the first 3 kept
            if (radius > 1) CHECK(dropped == 0);
            for (size_t a = 0; a < nodes.size(); ++a) {
                std::set<int> s;
                for (int k = 0; k < kK; ++k) {
                    const int j = want[a * kK + k];
                    if (j < 0) continue;
                    CHECK(j != (int)nodes[a]);
                    CHECK(s.insert(j).second);
                }
            }
        }
        // Fewer Gaussians than K + 1: the missing slots are -1.
        std::vector<double> q1(c.p1.begin(), c.p1.begin() + 12), q2(c.p2.begin(), c.p2.begin() + 12);
        const auto t4 = trajectories(q1, q2, P, L, 0.0, 1.0, 17);
        const std::vector<uint32_t> all = {0, 1, 2, 3};
        const auto want = ref::knn(all, ref::positions(t4.means, t4.coefs, t4.basis1, 4), 4, kK, 100.0);
        const auto d = device_arap(rt, P, L, t4, all, 1.0f, 100.0f, nullptr, std::vector<double>(12, 0.0),
                                   std::vector<double>(12, 0.0));
        CHECK(std::vector<int>(d.nbr.begin(), d.nbr.end()) == want);
        for (int a = 0; a < 4; ++a) CHECK(d.nbr[a * kK + 3] == -1);
        CHECK(std::isfinite(d.total));
    });
}

// ---------------------------------------------------------------------------------------------------
// Densification

TEST_CASE("train: densification statistics accumulate where the Gaussian was visible") {
    for_each_device([&](Runtime& rt) {
        auto k = rt.kernel("train/densify.cl", "densify_stats");
        const size_t wg = wg_of(rt);
        const std::vector<float> g1 = {0.f, 0.5f, 1e-3f, 0.f, 2.f}, g2 = {0.25f, 0.f, 1e-3f, 0.f, 2.f};
        auto grad2d = rt.upload(g1, "grad2d");
        auto accum = rt.upload(std::vector<float>(5, 0.f), "accum");
        auto denom = rt.upload(std::vector<float>(5, 0.f), "denom");
        for (const auto* g : {&g1, &g2}) {
            rt.write(grad2d, *g);
            k.args(5u, grad2d, accum, denom);
            rt.launch(k, Range(round_up(5, wg)), Range(wg));
        }
        CHECK(rt.read(accum) == std::vector<float>{0.25f, 0.5f, 2e-3f, 0.f, 4.f});
        CHECK(rt.read(denom) == std::vector<float>{1.f, 1.f, 2.f, 0.f, 2.f});
    });
}

TEST_CASE("train: densification decides, copies and splits a hand-made set as the reference says") {
    // grad threshold 2^-12 (a mean exactly at it clones or splits), split scale 1 (exp(0) = 1 exactly:
    // a scale exactly at it clones), min opacity 0.05, max scale 8.
    const double thr = std::ldexp(1.0, -12), split_scale = 1.0, min_op = 0.05, max_scale = 8.0;
    const double nan = std::nan("");
    struct G { double accum, denom, s0, s1, s2, logit; int want; const char* why; };
    const G set[] = {
        {1e-4, 2, -1, -1.5, -2, 0, ref::kKeep, "small statistic"},
        {0.01, 1, -1, -1, -1, std::log(0.01 / 0.99), ref::kPrune, "opacity 0.01"},
        {3 * thr, 3, -2, -1.5, -3, 1, ref::kClone, "mean exactly at the threshold, small"},
        {0.01, 2, 0.5, -0.2, 0.1, 2, ref::kSplit, "large"},
        {0.01, 1, 2.5, -1, -1, 3, ref::kPrune, "huge: exp(2.5) > 8"},
        {0.01, 0, -1, -1, -1, 0, ref::kKeep, "never visible (denom 0)"},
        {0.02, 4, 0, -0.5, 0, 0, ref::kClone, "max scale exactly the split scale"},
        {0.003, 1, -3, 1.0, -2, 0.5, ref::kSplit, "large in y"},
        {0.01, 1, -1, -1, -1, nan, ref::kPrune, "opacity NaN"},
        {0.99 * thr, 1, -1, -1, -1, 0, ref::kKeep, "just under the threshold"},
        {0.01, 1, -1, INFINITY, -1, 0, ref::kPrune, "infinite scale"},
        {0.01, 1, -1, -1, -1, -3.0, ref::kPrune, "opacity 0.047"},
    };
    const int n = (int)(sizeof set / sizeof set[0]);
    std::vector<double> accum, denom, ls, op;
    for (const auto& g : set) {
        accum.push_back(g.accum), denom.push_back(g.denom), op.push_back(g.logit);
        ls.push_back(g.s0), ls.push_back(g.s1), ls.push_back(g.s2);
    }
    accum = as_float(accum), ls = as_float(ls), op = as_float(op);
    const auto want = ref::densify_decide(accum, denom, ls, op, thr, split_scale, min_op, max_scale, true);
    for (int i = 0; i < n; ++i) {
        INFO(i << ": " << set[i].why);
        CHECK(want[i] == set[i].want);  // the reference says what the hand-made set means
    }
    const auto no_grow = ref::densify_decide(accum, denom, ls, op, thr, split_scale, min_op, max_scale, false);
    const auto rows = ref::densify_rows(want);
    REQUIRE(rows.size() == 11);

    ModelConfig mc;
    mc.P = 1, mc.L = 1, mc.labels = 1, mc.features = 1;
    const auto groups = param_groups(mc);
    for_each_device([&](Runtime& rt) {
        const size_t wg = wg_of(rt);
        auto k_decide = rt.kernel("train/densify.cl", "densify_decide");
        auto k_copy = rt.kernel("train/densify.cl", "densify_copy");
        auto k_split = rt.kernel("train/densify.cl", "densify_split");
        DeviceSort sort(rt);
        auto d_accum = rt.upload(to_f(accum), "accum");
        auto d_denom = rt.upload(to_f(denom), "denom");
        auto d_ls = rt.upload(to_f(ls), "log_scales");
        auto d_op = rt.upload(to_f(op), "opacity_logits");
        auto action = rt.alloc<uint8_t>(n, "action");
        auto count = rt.alloc<uint32_t>(n, "count");
        auto offset = rt.alloc<uint32_t>(n, "offset");
        auto decide = [&](int grow) {
            k_decide.args((uint32_t)n, (float)thr, (float)split_scale, (float)min_op, (float)max_scale, grow, d_accum, d_denom,
                          d_ls, d_op, action, count);
            rt.launch(k_decide, Range(round_up(n, wg)), Range(wg));
            return sort.scan(count, offset, n, true);
        };
        CHECK(decide(0) == (uint32_t)std::count(no_grow.begin(), no_grow.end(), (int)ref::kKeep));
        for (int i = 0; i < n; ++i) CHECK((int)rt.read(action)[i] == no_grow[i]);
        const uint32_t total = decide(1);
        CHECK(total == rows.size());
        const auto act = rt.read(action);
        const auto cnt = rt.read(count), off = rt.read(offset);
        uint32_t run = 0;
        for (int i = 0; i < n; ++i) {
            INFO(i << ": " << set[i].why);
            CHECK((int)act[i] == want[i]);
            CHECK(cnt[i] == (want[i] == ref::kPrune ? 0u : want[i] == ref::kKeep ? 1u : 2u));
            CHECK(off[i] == run);
            run += cnt[i];
        }
        // Every group's rows, and Adam moments (zero for new rows), copied to their output rows.
        std::vector<std::vector<double>> in(groups.size()), moments(groups.size());
        std::vector<Buffer<float>> out(groups.size()), mout(groups.size());
        for (size_t gi = 0; gi < groups.size(); ++gi) {
            const int w = groups[gi].width;
            in[gi] = gi == 2 ? ls : gi == 3 ? op : random_vec((size_t)n * w, 100 + (uint32_t)gi, -1, 1);
            if (gi == 1)  // quaternions, not normalised
                for (int i = 0; i < n; ++i) in[gi][4 * i] += 1.5;
            moments[gi] = random_vec((size_t)n * w, 200 + (uint32_t)gi, 0.1, 1);
            auto src = rt.upload(to_f(in[gi]), groups[gi].name);
            auto msrc = rt.upload(to_f(moments[gi]), "moments");
            out[gi] = rt.alloc<float>(total * (size_t)w, groups[gi].name);
            mout[gi] = rt.alloc<float>(total * (size_t)w, "moments.out");
            for (int mv = 0; mv < 2; ++mv) {
                k_copy.args((uint32_t)n, w, mv, action, offset, mv ? msrc : src, mv ? mout[gi] : out[gi]);
                rt.launch(k_copy, Range(round_up(n, wg)), Range(wg));
            }
        }
        k_split.args((uint32_t)n, 700u, action, offset, out[0], out[1], out[2]);
        rt.launch(k_split, Range(round_up(n, wg)), Range(wg));
        for (size_t gi = 0; gi < groups.size(); ++gi) {
            const int w = groups[gi].width;
            const auto got = rt.read(out[gi]), mgot = rt.read(mout[gi]);
            for (size_t r = 0; r < rows.size(); ++r) {
                const int s = rows[r].source;
                INFO("group " << groups[gi].name << ", output row " << r << " from Gaussian " << s << " (" << set[s].why << ")");
                for (int c = 0; c < w; ++c) {
                    const float parent = (float)in[gi][(size_t)s * w + c], v = got[r * w + c];
                    CHECK(mgot[r * w + c] == (rows[r].fresh ? 0.f : (float)moments[gi][(size_t)s * w + c]));
                    if (want[s] == ref::kSplit && gi == 2) CHECK(v == doctest::Approx(parent - std::log(1.6)).epsilon(1e-6));
                    else if (!(want[s] == ref::kSplit && gi == 0)) CHECK(v == parent);
                }
            }
        }
        // Split children: centres from the parent's Gaussian, mean + R S eps, |eps| small and the two differ.
        const auto means = rt.read(out[0]);
        for (size_t r = 0; r < rows.size(); ++r) {
            const int s = rows[r].source;
            if (want[s] != ref::kSplit) continue;
            const double* q = &in[1][4 * (size_t)s];
            const auto R = quat_rot(q[0], q[1], q[2], q[3]);
            double d[3], eps[3];
            for (int c = 0; c < 3; ++c) d[c] = means[3 * r + c] - in[0][3 * (size_t)s + c];
            const auto local = mat_vec(transpose(R), d);
            for (int c = 0; c < 3; ++c) eps[c] = local[c] / std::exp(ls[3 * (size_t)s + c]);
            INFO("split child row " << r << ": eps " << eps[0] << " " << eps[1] << " " << eps[2]);
            CHECK(std::sqrt(eps[0] * eps[0] + eps[1] * eps[1] + eps[2] * eps[2]) < 6);
            CHECK(std::abs(d[0]) + std::abs(d[1]) + std::abs(d[2]) > 0);
            if (r + 1 < rows.size() && rows[r + 1].source == s)
                CHECK((means[3 * r] != means[3 * r + 3] || means[3 * r + 1] != means[3 * r + 4]));
        }
        // A clone's two rows are the same Gaussian.
        for (size_t r = 0; r + 1 < rows.size(); ++r)
            if (want[rows[r].source] == ref::kClone && rows[r + 1].source == rows[r].source)
                for (int c = 0; c < 3; ++c) CHECK(means[3 * r + c] == means[3 * r + 3 + c]);
    });
}

TEST_CASE("train: opacity reset caps the opacity at 0.01 and leaves lower ones") {
    const float cap = std::log(0.01f / 0.99f);  // what FitState::reset_opacity passes
    const std::vector<float> in = {-9.f, -4.6f, cap, -4.5f, 0.f, 3.f, 12.f};
    for_each_device([&](Runtime& rt) {
        auto k = rt.kernel("train/densify.cl", "opacity_reset");
        auto op = rt.upload(in, "opacity_logits");
        k.args((uint32_t)in.size(), cap, op);
        rt.launch(k, Range(round_up(in.size(), wg_of(rt))), Range(wg_of(rt)));
        const auto got = rt.read(op);
        for (size_t i = 0; i < in.size(); ++i) {
            CHECK(got[i] == std::min(in[i], cap));
            CHECK(1.0 / (1.0 + std::exp(-(double)got[i])) <= 0.01 + 1e-7);
        }
    });
}

// ---------------------------------------------------------------------------------------------------
// Adam with two learning rates per row

TEST_CASE("train: adam_rows matches a reference Adam with the learning rate by column on every device") {
    struct Case { int rows, width, split; };
    const Case cases[] = {{37, 3 * 4, 3 * 2}, {50, 4 * 4, 4 * 2}, {9, 12, 0}, {9, 12, 12}};
    for_each_device([&](Runtime& rt) {
        auto k = rt.kernel("optim/adam_rows.cl", "adam_rows");
        const size_t wg = wg_of(rt);
        auto flags = rt.alloc<float>(3, "flags");
        for (const auto& c : cases) {
            INFO(c.rows << " rows of " << c.width << ", split " << c.split);
            const size_t n = (size_t)c.rows * c.width;
            auto p = random_vec(n, 1, -1, 1);
            std::vector<double> m(n, 0.0), v(n, 0.0);
            auto dp = rt.upload(to_f(p), "p");
            auto dg = rt.alloc<float>(n, "g");
            auto dm = rt.upload(std::vector<float>(n, 0.f), "m");
            auto dv = rt.upload(std::vector<float>(n, 0.f), "v");
            const float b1 = 0.9f, b2 = 0.999f, eps = 1e-15f;
            for (int t = 1; t <= 5; ++t) {
                auto g = random_vec(n, 10 + t, -2, 2);
                for (size_t i = 0; i < n; i += 7) g[i] = 0;
                const float lr_a = (float)(1e-2 / t), lr_b = (float)(3e-4 / t);
                rt.write(dg, to_f(g));
                ref::adam_rows_step(p, g, m, v, c.width, c.split, lr_a, lr_b, t, b1, b2, eps);
                // The rates with the bias corrections folded in, as Adam makes them (src/train/adam.cpp).
                const double c1 = 1.0 - std::pow(0.9, t), c2 = 1.0 - std::pow(0.999, t);
                k.args((uint32_t)n, c.width, c.split, (float)(lr_a / c1), (float)(lr_b / c1), b1, b2, eps,
                       (float)(1.0 / std::sqrt(c2)), dp, dg, dm, dv, -1, (float)t, flags);
                rt.launch(k, Range(round_up(n, wg)), Range(wg));
            }
            const auto ep = compare(p, rt.read(dp)), em = compare(m, rt.read(dm)), ev = compare(v, rt.read(dv));
            MESSAGE("after 5 steps: p max abs " << ep.max_abs << ", m rel l2 " << em.rel_l2 << ", v rel l2 " << ev.rel_l2);
            CHECK(ep.max_abs <= 1e-6);
            CHECK(em.rel_l2 <= 1e-6);
            CHECK(ev.rel_l2 <= 1e-6);
            // The two rates are really used by column: against single-rate references, the step differs.
            if (c.split > 0 && c.split < c.width) {
                auto p1 = random_vec(n, 1, -1, 1), p0 = p1;
                std::vector<double> m1(n, 0.0), v1(n, 0.0);
                ref::adam_rows_step(p1, random_vec(n, 11, -2, 2), m1, v1, c.width, c.split, 1e-2, 3e-4, 1, b1, b2, eps);
                CHECK(std::abs(p1[0] - p0[0]) == doctest::Approx(1e-2).epsilon(1e-3));
                CHECK(std::abs(p1[c.width - 1] - p0[c.width - 1]) == doctest::Approx(3e-4).epsilon(1e-3));
            }
        }
    });
}

TEST_CASE("train: Adam with the gradient in compact form matches a reference Adam on the full gradient") {
    // The trainer's trajectory groups (kernels/optim/adam_traj.cl): element (r, j, d) of the gradient is
    // wa[j] ga[r,d] + wb[j] gb[r,d] (+ gs), formed inside the update; the reference forms it on the host.
    struct Case { int rows, nb, comps, split; bool b, s; };
    const Case cases[] = {{41, 6, 3, 2, true, false}, {41, 6, 3, 2, true, true}, {33, 6, 4, 2, false, false},
                          {29, 1, 3, 1, true, false}, {10, 5, 3, 0, true, true}};
    for_each_device([&](Runtime& rt) {
        std::vector<std::vector<float>> finals[2];  // per layout, per case: the parameters after the steps
        for (const AdamLayout layout : {AdamLayout::Value, AdamLayout::Rows}) {
            AdamParams ap;
            ap.layout = layout;
            Adam adam(rt, ap);
            REQUIRE(adam.layout() == layout);
            for (const auto& c : cases) {
                INFO((layout == AdamLayout::Rows ? "rows" : "value") << " layout, " << c.rows << " rows, nb " << c.nb
                     << ", comps " << c.comps << ", split " << c.split << (c.b ? ", gb" : "") << (c.s ? ", gs" : ""));
                const size_t n = (size_t)c.rows * c.nb * c.comps, width = (size_t)c.nb * c.comps;
                auto p = random_vec(n, 1, -1, 1);
                std::vector<double> m(n, 0.0), v(n, 0.0);
                auto dp = rt.upload(to_f(p), "p");
                auto dm = rt.upload(std::vector<float>(n, 0.f), "m");
                auto dv = rt.upload(std::vector<float>(n, 0.f), "v");
                auto dga = rt.alloc<float>((size_t)c.rows * c.comps, "ga"), dgb = rt.alloc<float>((size_t)c.rows * c.comps, "gb");
                auto dwa = rt.alloc<float>((size_t)c.nb, "wa"), dwb = rt.alloc<float>((size_t)c.nb, "wb");
                auto dgs = rt.alloc<float>(n, "gs"), full = rt.alloc<float>(n, "full");
                TrajGrad tg;
                tg.ga = &dga, tg.wa = &dwa, tg.nb = c.nb, tg.comps = c.comps;
                if (c.b) tg.gb = &dgb, tg.wb = &dwb;
                if (c.s) tg.gs = &dgs;
                for (int t = 1; t <= 4; ++t) {
                    const auto ga = random_vec((size_t)c.rows * c.comps, 20 + t, -2, 2), gb = random_vec(ga.size(), 30 + t, -2, 2);
                    const auto wa = random_vec((size_t)c.nb, 40 + t, -1, 1), wb = random_vec((size_t)c.nb, 50 + t, -1, 1);
                    const auto gs = random_vec(n, 60 + t, -0.5, 0.5);
                    for (auto [b, h] : {std::pair{&dga, &ga}, {&dgb, &gb}, {&dwa, &wa}, {&dwb, &wb}, {&dgs, &gs}}) rt.write(*b, to_f(*h));
                    std::vector<double> g(n);
                    for (size_t i = 0; i < n; ++i) {
                        const size_t r = i / width, j = (i % width) / c.comps, d = i % c.comps;
                        const double ra = (float)wa[j] * (double)(float)ga[r * c.comps + d];
                        const double rb = c.b ? (float)wb[j] * (double)(float)gb[r * c.comps + d] : 0.0;
                        g[i] = ra + rb + (c.s ? (double)(float)gs[i] : 0.0);
                    }
                    adam.expand(tg, (size_t)c.rows, full);
                    CHECK(compare(g, rt.read(full)).max_abs <= 1e-6);  // the gradient the update forms
                    const float lr_a = (float)(1e-2 / t), lr_b = (float)(3e-4 / t);
                    ref::adam_rows_step(p, g, m, v, (int)width, c.split * c.comps, lr_a, lr_b, t, 0.9f, 0.999f, 1e-15f);
                    adam.step_traj(dp, tg, dm, dv, (size_t)c.rows, c.split, lr_a, lr_b, t);
                }
                finals[layout == AdamLayout::Rows].push_back(rt.read(dp));
                const auto ep = compare(p, finals[layout == AdamLayout::Rows].back()), em = compare(m, rt.read(dm)),
                           ev = compare(v, rt.read(dv));
                CHECK(ep.max_abs <= 1e-6);
                CHECK(em.rel_l2 <= 1e-6);
                CHECK(ev.rel_l2 <= 1e-6);
            }
        }
        // The two layouts give the same values.
        REQUIRE(finals[0].size() == finals[1].size());
        for (size_t i = 0; i < finals[0].size(); ++i) CHECK(finals[0][i] == finals[1][i]);
        Adam adam(rt);
        // A gradient buffer shorter than its rows is refused before the launch.
        auto p = rt.alloc<float>(30, "p"), m = rt.alloc<float>(30, "m"), v = rt.alloc<float>(30, "v");
        auto ga = rt.alloc<float>(9, "short_ga"), w = rt.alloc<float>(1, "w");
        TrajGrad tg;
        tg.ga = &ga, tg.wa = &w, tg.nb = 1, tg.comps = 3;
        CHECK_THROWS_WITH_AS(adam.step_traj(p, tg, m, v, 10, 1, 1e-3f, 1e-3f, 1), doctest::Contains("short_ga"), LaunchError);
    });
}

TEST_CASE("train: selective Adam leaves the rows a step did not reach as they were, and updates the rest as Adam") {
    // AdamParams::selective (kernels/optim/adam_traj.cl SEL): a row whose compact gradient is zero (+0 or -0)
    // in every component of ga and gb keeps its values and moments; the others match the reference Adam. Not
    // selective, the same rows move on their momentum. With gs no row is skipped.
    const int rows = 37, nb = 6, comps = 3, split = 2;
    const size_t n = (size_t)rows * nb * comps, width = (size_t)nb * comps;
    auto untouched = [](int r, int t) { return t >= 3 && r % 3 == t % 3; };  // steps 3, 4: a third of the rows
    for_each_device([&](Runtime& rt) {
        for (const AdamLayout layout : {AdamLayout::Value, AdamLayout::Rows})
            for (const bool selective : {true, false})
                for (const bool with_gs : {false, true}) {
                    INFO((layout == AdamLayout::Rows ? "rows" : "value") << " layout" << (selective ? ", selective" : "")
                                                                        << (with_gs ? ", gs" : ""));
                    AdamParams ap;
                    ap.layout = layout;
                    ap.selective = selective;
                    Adam adam(rt, ap);
                    auto p = random_vec(n, 5, -1, 1);
                    std::vector<double> m(n, 0.0), v(n, 0.0);
                    auto dp = rt.upload(to_f(p), "p");
                    auto dm = rt.upload(std::vector<float>(n, 0.f), "m"), dv = rt.upload(std::vector<float>(n, 0.f), "v");
                    auto dga = rt.alloc<float>((size_t)rows * comps, "ga"), dgb = rt.alloc<float>((size_t)rows * comps, "gb");
                    auto dwa = rt.alloc<float>((size_t)nb, "wa"), dwb = rt.alloc<float>((size_t)nb, "wb");
                    auto dgs = rt.upload(std::vector<float>(n, 0.f), "gs");
                    TrajGrad tg;
                    tg.ga = &dga, tg.gb = &dgb, tg.wa = &dwa, tg.wb = &dwb, tg.nb = nb, tg.comps = comps;
                    if (with_gs) tg.gs = &dgs;
                    for (int t = 1; t <= 4; ++t) {
                        auto ga = random_vec((size_t)rows * comps, 80 + t, -2, 2), gb = random_vec(ga.size(), 90 + t, -2, 2);
                        for (int r = 0; r < rows; ++r)
                            if (untouched(r, t))
                                for (int d = 0; d < comps; ++d) ga[r * comps + d] = d == 1 ? -0.0 : 0.0, gb[r * comps + d] = 0.0;
                        auto wa = random_vec((size_t)nb, 40 + t, -1, 1), wb = random_vec((size_t)nb, 50 + t, -1, 1);
                        for (auto [b, h] : {std::pair{&dga, &ga}, {&dgb, &gb}, {&dwa, &wa}, {&dwb, &wb}}) rt.write(*b, to_f(*h));
                        std::vector<double> g(n);
                        for (size_t i = 0; i < n; ++i) {
                            const size_t r = i / width, j = (i % width) / comps, d = i % comps;
                            g[i] = (float)wa[j] * (double)(float)ga[r * comps + d] + (float)wb[j] * (double)(float)gb[r * comps + d];
                        }
                        const auto before_p = rt.read(dp), before_m = rt.read(dm), before_v = rt.read(dv);
                        const float lr_a = (float)(1e-2 / t), lr_b = (float)(3e-4 / t);
                        const auto keep_p = p, keep_m = m, keep_v = v;
                        ref::adam_rows_step(p, g, m, v, (int)width, split * comps, lr_a, lr_b, t, 0.9f, 0.999f, 1e-15f);
                        const bool skips = selective && !with_gs;
                        for (size_t i = 0; i < n; ++i)
                            if (skips && untouched((int)(i / width), t)) p[i] = keep_p[i], m[i] = keep_m[i], v[i] = keep_v[i];
                        adam.step_traj(dp, tg, dm, dv, (size_t)rows, split, lr_a, lr_b, t);
                        const auto after_p = rt.read(dp), after_m = rt.read(dm), after_v = rt.read(dv);
                        CHECK(compare(p, after_p).max_abs <= 1e-6);
                        CHECK(compare(m, after_m).rel_l2 <= 1e-6);
                        CHECK(compare(v, after_v).rel_l2 <= 1e-6);
                        if (t < 3) continue;
                        size_t same = 0, rows_same = 0;
                        for (int r = 0; r < rows; ++r) {
                            if (!untouched(r, t)) continue;
                            bool all = true;
                            for (size_t e = r * width; e < (r + 1) * width; ++e) {
                                const bool s = after_p[e] == before_p[e] && after_m[e] == before_m[e] && after_v[e] == before_v[e];
                                same += s;
                                all = all && s;
                            }
                            rows_same += all;
                        }
                        if (skips) CHECK(rows_same == (size_t)(rows + 2 - t % 3) / 3);  // every untouched row, bit for bit
                        else CHECK(same == 0);  // each moves on its momentum
                    }
                }
    });
}

TEST_CASE("train: Adam's per-value and CPU block layouts match a reference Adam and each other on plain rows") {
    // Adam::step_rows (kernels/optim/adam_rows.cl: adam_rows or adam_rows_blocks) over sizes that are not
    // multiples of the block, with one rate (width 1, as every plain group of the trainer) and two per row.
    struct Case { size_t n; int width, split; };
    const Case cases[] = {{1000, 1, 1}, {257, 1, 0}, {6 * 91, 6, 4}, {5, 1, 1}};
    for_each_device([&](Runtime& rt) {
        std::vector<std::vector<float>> finals[2];
        for (const AdamLayout layout : {AdamLayout::Value, AdamLayout::Rows}) {
            AdamParams ap;
            ap.layout = layout;
            Adam adam(rt, ap);
            for (const auto& c : cases) {
                INFO((layout == AdamLayout::Rows ? "rows" : "value") << " layout, n " << c.n << ", width " << c.width
                                                                     << ", split " << c.split);
                auto p = random_vec(c.n, 3, -1, 1);
                std::vector<double> m(c.n, 0.0), v(c.n, 0.0);
                auto dp = rt.upload(to_f(p), "p"), dg = rt.alloc<float>(c.n, "g");
                auto dm = rt.upload(std::vector<float>(c.n, 0.f), "m"), dv = rt.upload(std::vector<float>(c.n, 0.f), "v");
                for (int t = 1; t <= 3; ++t) {
                    const auto g = random_vec(c.n, 70 + t, -2, 2);
                    rt.write(dg, to_f(g));
                    const float lr_a = (float)(1e-2 / t), lr_b = (float)(3e-4 / t);
                    ref::adam_rows_step(p, g, m, v, c.width, c.split, lr_a, lr_b, t, 0.9f, 0.999f, 1e-15f);
                    adam.step_rows(dp, dg, dm, dv, c.n, c.width, c.split, lr_a, lr_b, t);
                }
                finals[layout == AdamLayout::Rows].push_back(rt.read(dp));
                CHECK(compare(p, finals[layout == AdamLayout::Rows].back()).max_abs <= 1e-6);
                CHECK(compare(m, rt.read(dm)).rel_l2 <= 1e-6);
                CHECK(compare(v, rt.read(dv)).rel_l2 <= 1e-6);
            }
        }
        REQUIRE(finals[0].size() == finals[1].size());
        for (size_t i = 0; i < finals[0].size(); ++i) CHECK(finals[0][i] == finals[1][i]);
    });
}

// The guard's flags [3 slots]: slot `slot` holds the first steps of a non-finite value, gradient and update
// (0: none); with others_zero, every other slot 0.
void check_guard_flags(const std::vector<float>& f, int slot, float value, float grad, float update,
                       bool others_zero = true) {
    REQUIRE(f.size() == 3 * Adam::kFlagSlots);
    CHECK(f[3 * slot] == value);
    CHECK(f[3 * slot + 1] == grad);
    CHECK(f[3 * slot + 2] == update);
    for (int i = 0; i < 3 * Adam::kFlagSlots; ++i)
        if (others_zero && i / 3 != slot) CHECK(f[i] == 0.f);
}

TEST_CASE("train: Adam's numerical guard records the first step of a non-finite value, gradient or update by slot") {
    for_each_device([&](Runtime& rt) {
        for (const AdamLayout plain_layout : {AdamLayout::Value, AdamLayout::Rows}) {
            INFO((plain_layout == AdamLayout::Rows ? "rows" : "value") << " layout");
            AdamParams plain;
            plain.layout = plain_layout;
            Adam adam(rt, plain);
            const size_t n = 300;
            auto p = rt.upload(std::vector<float>(n, 0.5f), "p");
            auto m = rt.upload(std::vector<float>(n, 0.f), "m");
            auto v = rt.upload(std::vector<float>(n, 0.f), "v");
            std::vector<float> g(n, 0.25f);
            auto dg = rt.upload(g, "g");
            adam.step(p, dg, m, v, n, 1e-3f, 1, 3);
            adam.step_rows(p, dg, m, v, n, 12, 6, 1e-3f, 1e-4f, 2, 5);
            auto f = rt.read(adam.flags());
            REQUIRE(f.size() == 3 * Adam::kFlagSlots);
            for (float x : f) CHECK(x == 0.f);
            g[217] = NAN;
            rt.write(dg, g);
            adam.step(p, dg, m, v, n, 1e-3f, 3, 3);  // slot 3: the gradient, so the update
            adam.step(p, dg, m, v, n, 1e-3f, 4, 3);  // now the value too; the first steps are kept
            f = rt.read(adam.flags());
            check_guard_flags(f, 3, 4.f, 3.f, 3.f);
            adam.clear_flags();
            // A finite gradient whose update overflows: the update only.
            auto p2 = rt.upload(std::vector<float>(n, 3e38f), "p2");
            auto m2 = rt.upload(std::vector<float>(n, 0.f), "m2");
            auto v2 = rt.upload(std::vector<float>(n, 0.f), "v2");
            rt.write(dg, std::vector<float>(n, -1.f));
            adam.step(p2, dg, m2, v2, n, 1e38f, 7, 5);
            f = rt.read(adam.flags());
            check_guard_flags(f, 5, 0.f, 0.f, 7.f, false);
            // No slot: no flag.
            adam.clear_flags();
            adam.step(p2, dg, m2, v2, n, 1e38f, 8);
            f = rt.read(adam.flags());
            for (float x : f) CHECK(x == 0.f);
        }
        std::vector<float> f;
        // The trajectory update in both layouts: a NaN in one row's compact gradient flags the gradient and the
        // update at that step, the value at the next.
        for (const AdamLayout layout : {AdamLayout::Value, AdamLayout::Rows}) {
            INFO((layout == AdamLayout::Rows ? "rows" : "value") << " layout");
            AdamParams ap;
            ap.layout = layout;
            Adam at(rt, ap);
            const size_t rows = 70, nb = 5;
            auto tp = rt.upload(std::vector<float>(rows * nb * 3, 0.5f), "tp");
            auto tm = rt.upload(std::vector<float>(rows * nb * 3, 0.f), "tm");
            auto tv = rt.upload(std::vector<float>(rows * nb * 3, 0.f), "tv");
            std::vector<float> ga(rows * 3, 0.25f);
            auto dga = rt.upload(ga, "ga");
            auto w = rt.upload(std::vector<float>(nb, 0.5f), "w");
            TrajGrad tg;
            tg.ga = &dga, tg.wa = &w, tg.nb = (int)nb, tg.comps = 3;
            at.step_traj(tp, tg, tm, tv, rows, 2, 1e-3f, 1e-4f, 1, 2);
            f = rt.read(at.flags());
            for (float x : f) CHECK(x == 0.f);
            ga[3 * 67 + 1] = NAN;
            rt.write(dga, ga);
            at.step_traj(tp, tg, tm, tv, rows, 2, 1e-3f, 1e-4f, 2, 2);
            at.step_traj(tp, tg, tm, tv, rows, 2, 1e-3f, 1e-4f, 3, 2);
            f = rt.read(at.flags());
            check_guard_flags(f, 2, 3.f, 2.f, 2.f);
        }
    });
}

// ---------------------------------------------------------------------------------------------------
// Model folder

namespace {

HostModel random_model(int P, int L, int labels, int features, size_t n, uint32_t seed) {
    HostModel m;
    m.config.width = 40, m.config.height = 24, m.config.frames = 7, m.config.P = P, m.config.L = L;
    m.config.labels = labels, m.config.features = features;
    m.config.background[0] = 0.25f, m.config.background[1] = 0.5f, m.config.background[2] = 1.0f;
    m.config.background_depth = 1.75f;
    m.resize(n);
    std::mt19937 rng(seed);
    for (const auto& g : param_groups(m.config))
        for (auto& v : group_vector(m, g.group)) {
            // awkward float values: exact bits must survive
            const uint32_t r = rng() % 8;
            v = r == 0 ? -0.0f : r == 1 ? 1e-40f : r == 2 ? 3.4e38f : (float)uni(rng, -5, 5) * 1.0000001f;
        }
    return m;
}

bool same_bits(const std::vector<float>& a, const std::vector<float>& b) {
    return a.size() == b.size() && (a.empty() || std::memcmp(a.data(), b.data(), a.size() * sizeof(float)) == 0);
}

// Expects an InputError whose message names `needle`.
template <typename F> void expect_input_error(F&& f, const std::string& needle) {
    try {
        f();
        FAIL("expected an InputError naming '" << needle << "'");
    } catch (const InputError& e) {
        const std::string msg = e.what();
        INFO("message: " << msg);
        CHECK(msg.find(needle) != std::string::npos);
        CHECK(msg.find('\n') == std::string::npos);
    }
}
}  // namespace

TEST_CASE("train: model folder round trip is bit-exact, a bad array names its file") {
    auto d = test::scratch_dir("train-model");
    for (auto [labels, features] : {std::pair{1, 3}, std::pair{0, 0}}) {
        INFO("labels " << labels << " features " << features);
        const auto m = random_model(2, 1, labels, features, 57, 3 + labels);
        const auto dir = (d / ("m" + std::to_string(labels))).string();
        nlohmann::json extra = {{"iterations", 12}};
        save_model(dir, m, &extra);
        const auto back = load_model(dir);
        CHECK(back.count == m.count);
        CHECK(back.config.width == m.config.width);
        CHECK(back.config.height == m.config.height);
        CHECK(back.config.frames == m.config.frames);
        CHECK(back.config.P == m.config.P);
        CHECK(back.config.L == m.config.L);
        CHECK(back.config.labels == m.config.labels);
        CHECK(back.config.features == m.config.features);
        for (int k = 0; k < 3; ++k) CHECK(back.config.background[k] == m.config.background[k]);
        CHECK(back.config.background_depth == m.config.background_depth);
        for (const auto& g : param_groups(m.config)) {
            INFO("group " << g.name);
            CHECK(same_bits(group_vector(m, g.group), group_vector(back, g.group)));
        }
        std::ifstream in(fs::path(dir) / "model.json");
        CHECK(nlohmann::json::parse(in)["fit"]["iterations"] == 12);
    }
    // Through the device and back, too.
    for_each_device([&](Runtime& rt) {
        const auto m = random_model(1, 2, 2, 0, 33, 9);
        const auto g = upload_model(rt, m, 50);
        const auto back = download_model(rt, g, m.config);
        CHECK(back.count == 33);
        for (const auto& g : param_groups(m.config)) CHECK(same_bits(group_vector(m, g.group), group_vector(back, g.group)));
    });

    const auto good = random_model(2, 1, 1, 3, 20, 5);
    auto fresh = [&](const std::string& name) {
        const auto dir = (d / name).string();
        save_model(dir, good);
        return fs::path(dir);
    };
    {  // an array of the wrong shape
        const auto dir = fresh("shape");
        std::vector<float> v(20 * 4, 0.5f);
        io::write_npy((dir / "means.npy").string(), {20, 4}, v.data());
        expect_input_error([&] { load_model(dir.string()); }, "means.npy");
        expect_input_error([&] { load_model(dir.string()); }, "[20,3]");
    }
    {  // a NaN
        const auto dir = fresh("nan");
        auto v = good.opacity_logits;
        v[7] = std::nanf("");
        io::write_npy((dir / "opacity_logits.npy").string(), {20, 1}, v.data());
        expect_input_error([&] { load_model(dir.string()); }, "opacity_logits.npy");
        expect_input_error([&] { load_model(dir.string()); }, "NaN");
    }
    {  // an infinity in the trajectory coefficients
        const auto dir = fresh("inf");
        auto v = good.pos_coefs;
        v.back() = -INFINITY;
        io::write_npy((dir / "pos_coefs.npy").string(), {20, (size_t)3 * good.config.nb()}, v.data());
        expect_input_error([&] { load_model(dir.string()); }, "pos_coefs.npy");
    }
    {  // model.json counts more Gaussians than the arrays hold
        const auto dir = fresh("count");
        std::ifstream in(dir / "model.json");
        auto j = nlohmann::json::parse(in);
        in.close();
        j["gaussians"] = 21;
        std::ofstream(dir / "model.json") << j.dump();
        expect_input_error([&] { load_model(dir.string()); }, "means.npy");
    }
    {  // a missing array, a truncated array, a broken model.json, no folder
        const auto dir = fresh("missing");
        fs::remove(dir / "rot_coefs.npy");
        expect_input_error([&] { load_model(dir.string()); }, "rot_coefs.npy");
        const auto dir2 = fresh("trunc");
        fs::resize_file(dir2 / "colors.npy", fs::file_size(dir2 / "colors.npy") - 8);
        expect_input_error([&] { load_model(dir2.string()); }, "colors.npy");
        const auto dir3 = fresh("json");
        std::ofstream(dir3 / "model.json") << "{ not json";
        expect_input_error([&] { load_model(dir3.string()); }, "model.json");
        expect_input_error([&] { load_model((d / "nowhere").string()); }, "model.json");
    }
    fs::remove_all(d);
}

// ---------------------------------------------------------------------------------------------------
// Initialisation and configuration

TEST_CASE("train: with init_depth_hold a lifted track keeps its surface's depth where the prior jumps to an occluder") {
    // 40x30, 6 frames, background depth 2; at frames 3 and 4 a near object (depth 1) covers the right half,
    // but the prior's tracks there are flagged visible (a missed occlusion). A static track on the right
    // half queried at frame 0 lifts the far depth at every frame; one on the object's edge that truly moves
    // in depth by small steps keeps them.
    Scene s;
    s.width = 40, s.height = 30, s.frames = 6;
    const size_t hw = (size_t)s.width * s.height;
    for (int t = 0; t < s.frames; ++t) {
        s.images.push_back(std::vector<float>(3 * hw, 0.5f));
        std::vector<float> d(hw, 2.0f);
        for (size_t p = 0; p < hw; ++p) {
            if ((t == 3 || t == 4) && p % s.width >= 20) d[p] = 1.0f;
            if (p % s.width < 5) d[p] = 1.0f + 0.05f * t;  // a slowly receding strip on the left
        }
        d[0] = 0.0f;  // the depth range spans [0, 2] (lifted to [0.5, 2])
        s.depth.push_back(d);
    }
    const int N = 2;
    s.track_points = N;
    std::vector<float> tr((size_t)s.frames * N * 4);
    for (int t = 0; t < s.frames; ++t) {
        const float pts[2][2] = {{30.f, 15.f}, {2.f, 15.f}};
        for (int n = 0; n < N; ++n) {
            float* d = &tr[((size_t)t * N + n) * 4];
            d[0] = pts[n][0], d[1] = pts[n][1], d[2] = 1.f, d[3] = 1.f;
        }
    }
    s.tracks[0] = tr;
    TrainConfig cfg;
    cfg.P = 3, cfg.L = 2, cfg.init_gaussians = 10, cfg.use_labels = cfg.use_features = false;
    cfg.init_depth_hold = true;
    for_each_device([&](Runtime& rt) {
        const auto m = initialise_model(rt, s, cfg, nullptr);
        REQUIRE(m.count == 2);
        for (size_t i = 0; i < 2; ++i) {
            const bool right = m.means[3 * i] > 0;
            double zmin = 1e9, zmax = -1e9;
            double mu[3];
            for (int t = 0; t < s.frames; ++t) {
                position_at(m, i, trajectory_basis(3, 2, m.config.tau(t)), mu);
                zmin = std::min(zmin, mu[2]), zmax = std::max(zmax, mu[2]);
            }
            INFO((right ? "right" : "left") << " track: z " << zmin << ".." << zmax);
            if (right) CHECK(zmax - zmin < 0.02);  // held at 2 over the jump to 1.25 (lifted)
            else CHECK(zmax - zmin > 0.1);         // 0.05 a frame (0.0375 lifted) is followed
        }
    });
}

namespace {
// Pixel coordinate c (0: x, 1: y) of Gaussian i of a model of scene s at frame t (docs/conventions.md).
double pixel_at(const HostModel& m, const Scene& s, size_t i, int t, int c) {
    double mu[3];
    position_at(m, i, trajectory_basis(m.config.P, m.config.L, m.config.tau(t)), mu);
    return (mu[c] + 1) * (c == 0 ? s.width : s.height) / 2 - 0.5;
}

// The depth (z) of Gaussian i of model m at frame t.
double depth_at(const HostModel& m, size_t i, int t) {
    double mu[3];
    position_at(m, i, trajectory_basis(m.config.P, m.config.L, m.config.tau(t)), mu);
    return mu[2];
}

// A W x H scene of T frames of uniform noise (frame t drawn with seed image_seed + t), nothing else yet.
Scene noise_scene(int W, int H, int T, uint32_t image_seed) {
    Scene s;
    s.width = W, s.height = H, s.frames = T;
    for (int t = 0; t < T; ++t) s.images.push_back(to_f(random_vec(3 * (size_t)W * H, image_seed + t, 0, 1)));
    return s;
}
}  // namespace

TEST_CASE("train: initialisation lifts the tracks and fits their trajectories on every device") {
    // 40x30, 5 frames, one query frame with 24 tracks 5 px apart: half static (some hidden at some frames:
    // held at the nearest visible frame), half moving linearly; depth grows to the right.
    Scene s;
    s.width = 40, s.height = 30, s.frames = 5;
    const size_t hw = (size_t)s.width * s.height;
    std::mt19937 rng(3);
    for (int t = 0; t < s.frames; ++t) {
        s.images.push_back(to_f(random_vec(3 * hw, 50 + t, 0, 1)));
        std::vector<float> d(hw);
        for (size_t p = 0; p < hw; ++p) d[p] = 1.0f + (float)(p % s.width) / s.width;
        s.depth.push_back(d);
    }
    const int N = 24;
    s.track_points = N;
    std::vector<float> tr((size_t)s.frames * N * 4);
    std::vector<std::array<double, 2>> start(N);
    for (int n = 0; n < N; ++n) {
        start[n] = {5.0 + 5 * (n % 6), 4.0 + 5 * (n / 6)};
        const bool moving = n % 2;
        for (int t = 0; t < s.frames; ++t) {
            float* d = &tr[((size_t)t * N + n) * 4];
            d[0] = (float)(start[n][0] + (moving ? 1.5 * t : 0));
            d[1] = (float)(start[n][1] - (moving ? 0.5 * t : 0));
            d[2] = (t == 0 || moving || (n + t) % 4) ? 1.f : 0.f;  // hidden static points are held in place
            if (d[2] == 0.f) d[0] = -77.f, d[1] = 123.f;              // and their hidden positions not used
            d[3] = 1.f;
        }
    }
    s.tracks[0] = tr;
    TrainConfig cfg;
    cfg.P = 2, cfg.L = 1, cfg.init_gaussians = 1000, cfg.init_opacity = 0.2f, cfg.use_labels = cfg.use_features = false;
    for_each_device([&](Runtime& rt) {
        std::string how;
        const auto m = initialise_model(rt, s, cfg, &how);
        MESSAGE("init: " << how);
        CHECK(how.find("tracks lifted with the depth prior") != std::string::npos);
        REQUIRE(m.count == (size_t)N);  // every visible query point, as fewer than init_gaussians
        CHECK(m.config.nb() == 4);
        std::set<int> seen;
        std::vector<std::pair<double, double>> static_xz;
        double worst_static = 0, worst_moving = 0;
        for (size_t i = 0; i < m.count; ++i) {
            CHECK(m.quats[4 * i] == 1.f);
            CHECK(m.opacity_logits[i] == doctest::Approx(std::log(0.2 / 0.8)).epsilon(1e-6));
            auto pixel_at = [&](int t, int c) { return ::pixel_at(m, s, i, t, c); };
            int best = -1;
            for (int n = 0; n < N; ++n)
                if (std::abs(pixel_at(0, 0) - start[n][0]) < 1.5 && std::abs(pixel_at(0, 1) - start[n][1]) < 1.5) best = n;
            REQUIRE_MESSAGE(best >= 0, "Gaussian " << i << " follows no track");
            CHECK(seen.insert(best).second);
            for (int c = 0; c < 3; ++c)  // the colour of the query frame at the track's pixel
                CHECK(m.colors[3 * i + c] == s.images[0][c * hw + (size_t)start[best][1] * s.width + (size_t)start[best][0]]);
            for (int t = 0; t < s.frames; ++t) {
                // the track's position, held at the nearest visible frame (earlier first) where hidden
                auto vis = [&](int f) { return tr[((size_t)f * N + best) * 4 + 2] > 0.5f; };
                int u = t;
                for (int dd = 1; !vis(t) && dd < s.frames; ++dd) {
                    if (t - dd >= 0 && vis(t - dd)) { u = t - dd; break; }
                    if (t + dd < s.frames && vis(t + dd)) { u = t + dd; break; }
                }
                const double ex = tr[((size_t)u * N + best) * 4], ey = tr[((size_t)u * N + best) * 4 + 1];
                const double e = std::max(std::abs(pixel_at(t, 0) - ex), std::abs(pixel_at(t, 1) - ey));
                (best % 2 ? worst_moving : worst_static) = std::max(best % 2 ? worst_moving : worst_static, e);
            }
            const double z = m.means[3 * i + 2];
            CHECK(z >= 0.5 - 1e-6);
            CHECK(z <= 2.0 + 1e-6);
            if (best % 2 == 0) static_xz.emplace_back(start[best][0], z);
        }
        // z from the depth prior, which grows with x: static tracks further right sit deeper.
        std::sort(static_xz.begin(), static_xz.end());
        for (size_t k = 1; k < static_xz.size(); ++k)
            if (static_xz[k].first > static_xz[k - 1].first) CHECK(static_xz[k].second >= static_xz[k - 1].second);
        CHECK(static_xz.back().second > static_xz.front().second + 0.5);
        MESSAGE("trajectory fit: static tracks max error " << worst_static << " px, moving " << worst_moving << " px");
        CHECK(worst_static <= 1e-3);  // the ridge acts on the motion coefficients only
        CHECK(worst_moving <= 0.01);  // a linear motion: the ridge leaves the linear term free
    });
}

TEST_CASE("train: the default Fourier terms follow the clip's length, and an explicit L is kept") {
    // clamp((T - 1) / 3, 8, 16): short clips keep the paper's 8, 49 frames and more get 16 (docs/training.md).
    const std::pair<int, int> want[] = {{1, 8}, {24, 8}, {25, 8}, {27, 8}, {28, 9}, {37, 12}, {40, 13},
                                        {48, 15}, {49, 16}, {50, 16}, {500, 16}};
    for (const auto& [frames, L] : want) {
        INFO(frames << " frames");
        CHECK(auto_fourier_terms(frames) == L);
    }
    TrainConfig cfg;
    CHECK(cfg.L == -1);
    CHECK_NOTHROW(cfg.validate());
    Scene s = noise_scene(16, 12, 50, 3);
    CHECK(model_config(s, cfg).L == 16);
    CHECK(model_config(s, cfg).P == 8);
    cfg.L = 5;
    CHECK(model_config(s, cfg).L == 5);
    cfg.L = 0;
    CHECK(model_config(s, cfg).L == 0);
    CHECK_NOTHROW(cfg.validate());
    cfg.L = -2;
    CHECK_THROWS_AS(cfg.validate(), InputError);
    cfg.L = -1, cfg.P = 41;  // 41 + 2 x 16 > 64
    CHECK_THROWS_AS(cfg.validate(), InputError);
    cfg.L = 5;  // 41 + 2 x 5 <= 64: an explicit L is checked as given
    CHECK_NOTHROW(cfg.validate());
}

TEST_CASE("train: the initial trajectory of a uniform motion is not pulled in at the clip's ends") {
    // 64x48, 24 frames, the default basis (P = L = 8: 25 unknowns for 24 positions, so the ridge decides the
    // solution): a track moving 2.5 px a frame to the right and 1 px a frame up, visible throughout. A ridge
    // on every coefficient shares the motion among the Fourier terms, whose slope vanishes at the ends, and
    // started the motion late (1.5 px at frame 1, measured on `vgr synth cross` 1's fastest object).
    Scene s = noise_scene(64, 48, 24, 90);
    s.track_points = 1;
    std::vector<float> tr((size_t)s.frames * 4);
    for (int t = 0; t < s.frames; ++t) {
        float* d = &tr[(size_t)t * 4];
        d[0] = 4.f + 2.5f * t, d[1] = 40.f - 1.f * t, d[2] = 1.f, d[3] = 1.f;
    }
    s.tracks[0] = tr;
    TrainConfig cfg;
    cfg.init_gaussians = 10, cfg.use_labels = cfg.use_features = false;
    REQUIRE(cfg.P == 8);
    REQUIRE(cfg.fourier_terms(s.frames) == 8);
    for_each_device([&](Runtime& rt) {
        const auto m = initialise_model(rt, s, cfg);
        REQUIRE(m.count == 1);
        double worst = 0;
        for (int t = 0; t < s.frames; ++t) {
            const double ex = std::abs(pixel_at(m, s, 0, t, 0) - tr[(size_t)t * 4]);
            const double ey = std::abs(pixel_at(m, s, 0, t, 1) - tr[(size_t)t * 4 + 1]);
            INFO("frame " << t << ": off by " << ex << ", " << ey << " px");
            CHECK(std::max(ex, ey) < 0.05);
            worst = std::max(worst, std::max(ex, ey));
        }
        MESSAGE("uniform motion, 24 frames, P = L = 8: worst initial error " << worst << " px");
    });
}

TEST_CASE("train: initialisation carries a short track on at its velocity outside its visible frames") {
    // 48x32, 12 frames, no depth prior: one track moving 2 px a frame to the right, visible at frames 4-6
    // only; one static track visible at frames 0-2. With init_extrapolate the moving one goes on at 2 px a
    // frame before and after (a held one would leave its colour standing where the object was); the static
    // one (below 0.25 px a frame) is held.
    Scene s = noise_scene(48, 32, 12, 70);
    s.track_points = 2;
    std::vector<float> tr((size_t)s.frames * 2 * 4, 0.f);
    for (int t = 0; t < s.frames; ++t) {
        float* a = &tr[((size_t)t * 2 + 0) * 4];
        a[0] = 10.f + 2.f * t, a[1] = 12.f, a[2] = (t >= 4 && t <= 6) ? 1.f : 0.f, a[3] = 1.f;
        float* b = &tr[((size_t)t * 2 + 1) * 4];
        b[0] = 30.f + 0.1f * t, b[1] = 20.f, b[2] = t <= 2 ? 1.f : 0.f, b[3] = 1.f;
    }
    s.tracks[5] = tr;
    TrainConfig cfg;
    cfg.P = 3, cfg.L = 0, cfg.init_gaussians = 100, cfg.use_labels = cfg.use_features = false;
    for_each_device([&](Runtime& rt) {
        for (bool extrapolate : {true, false}) {
            cfg.init_extrapolate = extrapolate;
            const auto m = initialise_model(rt, s, cfg);
            REQUIRE(m.count == 1);  // the static track is not visible at query frame 5
            auto x_at = [&](int t) { return pixel_at(m, s, 0, t, 0); };
            INFO("extrapolate " << extrapolate << ": x at frames 0, 5, 11: " << x_at(0) << " " << x_at(5) << " " << x_at(11));
            CHECK(std::abs(x_at(5) - 20.0) < 1.0);
            if (extrapolate) {  // a uniform motion, fitted exactly (the ridge left the linear term free)
                CHECK(std::abs(x_at(0) - 10.0) < 0.05);
                CHECK(std::abs(x_at(11) - 32.0) < 0.05);
            } else {
                CHECK(x_at(11) - x_at(5) < 3.0);  // held near frame 6's 22 px
            }
        }
    });
}

TEST_CASE("train: initialisation carries a short track on with the tracks that moved with it, holds it where none did") {
    // 48x32, 12 frames, no depth prior, every frame a query frame with 4 points: A and B move 2 px a frame to
    // the right and each query frame's tracks of them are visible only at the frames beside it (short,
    // overlapping chains, as on small fast objects); C moves 2 px a frame to the left and is never seen after
    // frame 6 (an object gone behind something); D stands still and is seen everywhere. With init_neighbours
    // a seed of A or B goes on with the other query frames' tracks over the whole clip; one of C is carried up
    // to frame 6 and held after it (nothing seen moved with it); D stays put (A and C pass within the search
    // radius of D but do not move with it). Held (off), A's and B's seeds barely move outside their 3 frames.
    Scene s = noise_scene(48, 32, 12, 90);
    const int T = s.frames;
    const size_t hw = (size_t)s.width * s.height;
    s.track_points = 4;
    for (int q = 0; q < T; ++q) {
        std::vector<float> tr((size_t)T * 4 * 4, 0.f);
        for (int t = 0; t < T; ++t) {
            const bool beside = std::abs(t - q) <= 1;
            const float pts[4][3] = {{8.f + 2 * t, 10.f, beside ? 1.f : 0.f},
                                     {8.f + 2 * t, 14.f, beside ? 1.f : 0.f},
                                     {40.f - 2 * t, 26.f, beside && t <= 6 && q <= 6 ? 1.f : 0.f},
                                     {24.f, 20.f, 1.f}};
            for (int p = 0; p < 4; ++p) {
                float* d = &tr[((size_t)t * 4 + p) * 4];
                d[0] = pts[p][0], d[1] = pts[p][1], d[2] = pts[p][2], d[3] = 1.f;
            }
        }
        s.tracks[q] = tr;
    }
    TrainConfig cfg;
    cfg.P = 3, cfg.L = 0, cfg.init_gaussians = 1000, cfg.use_labels = cfg.use_features = false;
    for_each_device([&](Runtime& rt) {
        for (bool neighbours : {true, false}) {
            cfg.init_neighbours = neighbours;
            const auto m = initialise_model(rt, s, cfg);
            REQUIRE(m.count == 12 + 12 + 7 + 12);  // A, B at every query frame, C at 0-6, D everywhere
            auto at = [&](size_t i, int t, int c) { return pixel_at(m, s, i, t, c); };
            int seen[3] = {0, 0, 0};
            double worst_ab = 0, worst_d = 0, least_ab_motion = 1e9, c_after6 = 0, c_x0 = 1e9;
            for (size_t i = 0; i < m.count; ++i) {
                const double y = at(i, 5, 1);
                if (y < 17) {  // A or B
                    ++seen[0];
                    least_ab_motion = std::min(least_ab_motion, at(i, 11, 0) - at(i, 0, 0));
                    for (int t = 0; t < T; ++t) worst_ab = std::max(worst_ab, std::abs(at(i, t, 0) - (8.0 + 2 * t)));
                } else if (y > 23) {  // C
                    ++seen[1];
                    c_after6 = std::max(c_after6, std::abs(at(i, 11, 0) - at(i, 6, 0)));
                    c_x0 = std::min(c_x0, at(i, 0, 0));
                } else {  // D
                    ++seen[2];
                    for (int t = 0; t < T; ++t) worst_d = std::max(worst_d, std::abs(at(i, t, 0) - 24.0));
                }
            }
            INFO("neighbours " << neighbours << ": A/B worst " << worst_ab << " px, least motion " << least_ab_motion
                               << " px; C x(0) " << c_x0 << ", |x(11) - x(6)| " << c_after6 << "; D worst " << worst_d);
            CHECK(seen[0] == 24);
            CHECK(seen[1] == 7);
            CHECK(seen[2] == 12);
            CHECK(worst_d < 1e-3);
            if (neighbours) {
                // Least squares with the ridge and P = 3 (measured: 1.9 px off on A and B, C 37.6 at frame 0 and
                // 3.7 px of motion after frame 6, for a path standing still there).
                CHECK(worst_ab < 2.5);
                CHECK(c_x0 > 36.0);     // carried back to frame 0's x = 40 (held, C's seed of query frame 6 starts at 30)
                CHECK(c_after6 < 5.0);  // held after frame 6 (carried on, 10 px)
            } else {
                CHECK(least_ab_motion < 8.0);  // held: 4 px of seen motion
            }
        }
    });
}

// 48x32, 12 frames of random colours (seeded by image_seed + t), one object (mask id 1): an 8x8 square in
// rows 8-15 whose left edge is at 6 + 2t (2 px a frame to the right), in view up to frame `last` (no mask
// pixels after it). No tracks yet.
Scene moving_square_scene(uint32_t image_seed, int last) {
    Scene s = noise_scene(48, 32, 12, image_seed);
    const size_t hw = (size_t)s.width * s.height;
    s.objects = 1;
    for (int t = 0; t < s.frames; ++t) {
        std::vector<uint8_t> ids(hw, 0);
        if (t <= last)
            for (int y = 8; y < 16; ++y)
                for (int x = 6 + 2 * t; x < 14 + 2 * t; ++x) ids[(size_t)y * s.width + x] = 1;
        s.label_ids.push_back(ids);
    }
    return s;
}

TEST_CASE("train: initialisation carries an object's short track with its mask, holds it where the mask is gone") {
    // 48x32, 12 frames, no depth prior, one object (mask id 1): an 8x8 square whose left edge is at 6 + 2t
    // (2 px a frame to the right) up to frame 8, then gone from view (no mask pixels). Its one track is
    // visible at frames 4-6 only (query frame 5); a background track at (30, 24) is visible at frames 3-7.
    // With init_mask_carry the object's seed follows the mask's centroid over frames 0-8 and stays at frame
    // 8's place after it; the background seed is held as without it. Off, the object's seed is held.
    Scene s = moving_square_scene(110, 8);
    const int T = s.frames;
    s.track_points = 2;
    std::vector<float> tr((size_t)T * 2 * 4, 0.f);
    for (int t = 0; t < T; ++t) {
        float* a = &tr[((size_t)t * 2 + 0) * 4];
        a[0] = 10.f + 2.f * t, a[1] = 12.f, a[2] = (t >= 4 && t <= 6) ? 1.f : 0.f, a[3] = 1.f;
        float* b = &tr[((size_t)t * 2 + 1) * 4];
        b[0] = 30.f, b[1] = 24.f, b[2] = (t >= 3 && t <= 7) ? 1.f : 0.f, b[3] = 1.f;
    }
    s.tracks[5] = tr;
    TrainConfig cfg;
    cfg.P = 3, cfg.L = 0, cfg.init_gaussians = 100, cfg.use_labels = cfg.use_features = false;
    for_each_device([&](Runtime& rt) {
        for (bool carry : {true, false}) {
            cfg.init_mask_carry = carry;
            std::string how;
            const auto m = initialise_model(rt, s, cfg, &how);
            REQUIRE(m.count == 2);
            CHECK((how.find("carried by their masks") != std::string::npos) == carry);  // fit's summary says so
            auto at = [&](size_t i, int t, int c) { return pixel_at(m, s, i, t, c); };
            const size_t obj = at(0, 5, 1) < 18 ? 0 : 1, bg = 1 - obj;
            INFO("mask carry " << carry << ": object x at 0, 5, 8, 11: " << at(obj, 0, 0) << " " << at(obj, 5, 0) << " "
                               << at(obj, 8, 0) << " " << at(obj, 11, 0) << "; background x at 0, 11: " << at(bg, 0, 0)
                               << " " << at(bg, 11, 0));
            CHECK(std::abs(at(obj, 5, 0) - 20.0) < 1.0);
            for (int t = 0; t < T; ++t) CHECK(std::abs(at(bg, t, 0) - 30.0) < 1e-3);
            if (carry) {  // within the cubic's and the ridge's pull (P = 3; measured 2.1 and 2.3 px; held: 8 and 4)
                CHECK(std::abs(at(obj, 0, 0) - 10.0) < 3.0);
                CHECK(std::abs(at(obj, 8, 0) - 26.0) < 3.0);
                CHECK(at(obj, 11, 0) < 29.0);  // stays where the mask was last seen (carried on: 32)
            } else {
                CHECK(at(obj, 0, 0) > 15.0);  // held at frame 4's 18
            }
        }
    });
}

TEST_CASE("train: the mask carry follows the prep's registered motion where the border cuts the mask") {
    // 48x32, 12 frames, one object: an 8x8 square (rows 8-15) whose left edge is at 26 + 3t, cut by the
    // right border from frame 5 and gone from frame 8. Its one track (x 30 + 3t) is visible at frames 1-3.
    // Carried by the visible mask's centroid the seed lags the square where the border cuts it (frame 7:
    // the one column left moves the centroid 8.5 px from frame 3, the square 12); with the registered
    // motion (Scene::object_motion, 3 px a frame) it stays on the square.
    Scene s;
    s.width = 48, s.height = 32, s.frames = 12, s.objects = 1;
    const int T = s.frames, W = s.width;
    const size_t hw = (size_t)W * s.height;
    for (int t = 0; t < T; ++t) {
        s.images.push_back(to_f(random_vec(3 * hw, 150 + t, 0, 1)));
        std::vector<uint8_t> ids(hw, 0);
        for (int y = 8; y < 16; ++y)
            for (int x = 26 + 3 * t; x < 34 + 3 * t && x < W; ++x) ids[(size_t)y * W + x] = 1;
        s.label_ids.push_back(ids);
    }
    s.track_points = 1;
    std::vector<float> tr((size_t)T * 4, 0.f);
    for (int t = 0; t < T; ++t) tr[4 * t] = 30.f + 3.f * t, tr[4 * t + 1] = 12.f, tr[4 * t + 2] = (t >= 1 && t <= 3) ? 1.f : 0.f, tr[4 * t + 3] = 1.f;
    s.tracks[2] = tr;
    Scene reg = s;
    reg.object_motion.assign(1, std::vector<std::array<float, 3>>(T - 1, {0.f, 0.f, 0.f}));
    for (int t = 0; t + 1 < 8; ++t) reg.object_motion[0][t] = {3.f, 0.f, 1.f};
    TrainConfig cfg;
    cfg.init_gaussians = 10, cfg.use_labels = cfg.use_features = false;  // P = L = 8
    for_each_device([&](Runtime& rt) {
        double x7[2];
        for (int k = 0; k < 2; ++k) {
            const auto m = initialise_model(rt, k ? reg : s, cfg);
            REQUIRE(m.count == 1);
            x7[k] = pixel_at(m, s, 0, 7, 0);
        }
        INFO("x at frame 7: centroid " << x7[0] << ", registered " << x7[1] << " (the square's point: 51)");
        CHECK(std::abs(x7[1] - 51.0) < 1.5);
        CHECK(x7[1] - x7[0] > 2.0);
    });
}

TEST_CASE("train: the mask carry turns an object's short track with its mask") {
    // 64x48, 12 frames, one object: an ellipse with half-axes 14 and 5 px, its centre at (20 + t, 24), its
    // long axis turned 4 degrees a frame. Its one track, 10 px along the long axis from the centre, is
    // visible at frame 0 only. With init_mask_turn the seed turns with the mask's axes about its centroid;
    // without, it only moves with the centroid (7.5 px off by frame 11).
    Scene s = noise_scene(64, 48, 12, 130);
    s.objects = 1;
    const int T = s.frames;
    const size_t hw = (size_t)s.width * s.height;
    const double deg = 3.14159265358979323846 / 180;
    auto truth = [&](int t, int c) {
        const double cx = 20.0 + t, cy = 24.0, a = 4.0 * t * deg;
        return c == 0 ? cx + 10 * std::cos(a) : cy + 10 * std::sin(a);
    };
    for (int t = 0; t < T; ++t) {
        std::vector<uint8_t> ids(hw, 0);
        const double cx = 20.0 + t, cy = 24.0, a = 4.0 * t * deg;
        for (int y = 0; y < s.height; ++y)
            for (int x = 0; x < s.width; ++x) {
                const double u = (x - cx) * std::cos(a) + (y - cy) * std::sin(a);
                const double v = -(x - cx) * std::sin(a) + (y - cy) * std::cos(a);
                if ((u / 14) * (u / 14) + (v / 5) * (v / 5) <= 1) ids[(size_t)y * s.width + x] = 1;
            }
        s.label_ids.push_back(ids);
    }
    s.track_points = 1;
    std::vector<float> tr((size_t)T * 4, 0.f);
    for (int t = 0; t < T; ++t) tr[(size_t)t * 4] = (float)truth(t, 0), tr[(size_t)t * 4 + 1] = (float)truth(t, 1);
    tr[2] = 1.f, tr[3] = 1.f;  // visible at frame 0 only
    s.tracks[0] = tr;
    TrainConfig cfg;
    cfg.P = 3, cfg.L = 0, cfg.init_gaussians = 10, cfg.init_neighbours = false, cfg.use_labels = cfg.use_features = false;
    cfg.init_mask_snap = false;  // the turn alone: the unturned seed leaves the ellipse, and the snap would mend it
    for_each_device([&](Runtime& rt) {
        for (bool turn : {true, false}) {
            cfg.init_mask_turn = turn;
            std::string how;
            const auto m = initialise_model(rt, s, cfg, &how);
            REQUIRE(m.count == 1);
            CHECK((how.find("turning with them") != std::string::npos) == turn);
            double worst = 0;
            for (int t = 0; t < T; ++t)
                worst = std::max(worst, std::hypot(pixel_at(m, s, 0, t, 0) - truth(t, 0), pixel_at(m, s, 0, t, 1) - truth(t, 1)));
            MESSAGE("init_mask_turn " << turn << ": worst distance from the turning point " << worst << " px");
            if (turn) CHECK(worst < 1.0);
            else CHECK(worst > 4.0);
        }
    });
}

// 48x32, 12 frames, one object in two parts: a still bar (columns 8-9, rows 4-27) and an 8x8 square (rows
// 12-19) whose left edge is at 16 + 2t.
static Scene bar_and_square_scene() {
    Scene s = noise_scene(48, 32, 12, 140);
    s.objects = 1;
    const int W = s.width;
    const size_t hw = (size_t)W * s.height;
    for (int t = 0; t < s.frames; ++t) {
        std::vector<uint8_t> ids(hw, 0);
        for (int y = 4; y < 28; ++y) ids[(size_t)y * W + 8] = ids[(size_t)y * W + 9] = 1;
        for (int y = 12; y < 20; ++y)
            for (int x = 16 + 2 * t; x < 24 + 2 * t; ++x) ids[(size_t)y * W + x] = 1;
        s.label_ids.push_back(ids);
    }
    return s;
}

// Tracks of query frame 0 at the points (x, y), visible at frame 0 only (confidence 1): the initialisation
// carries them over every other frame.
static void tracks_seen_at_frame0(Scene& s, const std::vector<std::pair<float, float>>& points) {
    const size_t T = (size_t)s.frames, n = points.size();
    s.track_points = (int)n;
    std::vector<float> tr(T * n * 4, 0.f);
    for (size_t t = 0; t < T; ++t)
        for (size_t p = 0; p < n; ++p) {
            float* a = &tr[(t * n + p) * 4];
            a[0] = points[p].first, a[1] = points[p].second, a[2] = t == 0 ? 1.f : 0.f, a[3] = 1.f;
        }
    s.tracks[0] = tr;
}

// The initialisation of the two carry tests below: cubic trajectories, `seeds` Gaussians, the mask carry
// without neighbours or turns, no label or feature channels.
static TrainConfig carry_config(size_t seeds) {
    TrainConfig cfg;
    cfg.P = 3, cfg.L = 0, cfg.init_gaussians = seeds, cfg.init_neighbours = false, cfg.init_mask_turn = false;
    cfg.use_labels = cfg.use_features = false;
    return cfg;
}

TEST_CASE("train: a carried target that lands on the background is kept on its object's mask") {
    // 48x32, 12 frames, one object in two parts: a still bar (columns 8-9, rows 4-27) and an 8x8 square
    // (rows 12-19) whose left edge is at 16 + 2t. The mask's centroid moves 64 / 112 x 2 px a frame with the
    // square, so a seed on the bar visible at frame 0 only is carried off the bar onto the background (x 20.6
    // by frame 11). With init_mask_snap each such target moves to the nearest pixel of the mask, the bar; a
    // background seed (36, 28), visible at frame 0 only, is held where it was either way.
    Scene s = bar_and_square_scene();
    const int T = s.frames;
    tracks_seen_at_frame0(s, {{8.f, 6.f}, {36.f, 28.f}});
    TrainConfig cfg = carry_config(10);
    for_each_device([&](Runtime& rt) {
        for (bool snap : {true, false}) {
            cfg.init_mask_snap = snap;
            std::string how;
            const auto m = initialise_model(rt, s, cfg, &how);
            REQUIRE(m.count == 2);
            CHECK((how.find("kept on their masks") != std::string::npos) == snap);
            const size_t bar = pixel_at(m, s, 0, 0, 0) < 20 ? 0 : 1, bg = 1 - bar;
            double worst = 0;
            for (int t = 0; t < T; ++t) {
                worst = std::max(worst, std::abs(pixel_at(m, s, bar, t, 0) - 8.5));
                CHECK(std::abs(pixel_at(m, s, bg, t, 0) - 36.0) < 1e-3);
            }
            MESSAGE("init_mask_snap " << snap << ": the bar seed's x at frame 11 " << pixel_at(m, s, bar, 11, 0)
                                      << ", farthest from the bar's middle " << worst << " px");
            if (snap) CHECK(worst < 1.5);
            else CHECK(pixel_at(m, s, bar, 11, 0) > 15.0);
        }
    });
}

TEST_CASE("train: with the masks' layered depth a carried target far off its mask goes behind the background") {
    // The scene of the test above with the masks' layered depth as its prior and two seeds on the bar,
    // visible at frame 0 only: at row 14 (between the bar and the square) and at row 5 (above the square's
    // rows). Both are carried off the bar from frame 4 on (more than 3 px by then). With init_mask_hide the
    // row-14 targets, inside the mask's convex hull (where an occluder the masks call background would cut the
    // object), keep their place and go behind the background; the row-5 ones, outside the hull (a carry that
    // missed the object's edge), are snapped onto the bar as before, in front.
    Scene s = bar_and_square_scene();
    const int T = s.frames;
    REQUIRE(layered_depth_from_masks(s, false));
    tracks_seen_at_frame0(s, {{8.f, 14.f}, {8.f, 5.f}});
    TrainConfig cfg = carry_config(2);
    for_each_device([&](Runtime& rt) {
        for (bool hide : {true, false}) {
            cfg.init_mask_hide = hide;
            std::string how;
            const auto m = initialise_model(rt, s, cfg, &how);
            REQUIRE(m.count == 2);
            CHECK((how.find("hidden behind the background") != std::string::npos) == hide);
            auto z_at = [&](size_t i, int t) { return depth_at(m, i, t); };
            const size_t mid = pixel_at(m, s, 0, 0, 1) > 10 ? 0 : 1, top = 1 - mid;
            MESSAGE("init_mask_hide " << hide << ": row 14 seed x at frame 11 " << pixel_at(m, s, mid, 11, 0) << ", depth at frames 0 / 11 "
                                      << z_at(mid, 0) << " / " << z_at(mid, 11) << "; row 5 seed x " << pixel_at(m, s, top, 11, 0)
                                      << ", depth " << z_at(top, 0) << " / " << z_at(top, 11));
            for (size_t i : {mid, top}) CHECK(z_at(i, 0) < 1.0);  // on the bar, in front (objects lift to 0.5, the background to 2)
            CHECK(pixel_at(m, s, top, 11, 0) < 10.5);  // outside the hull: snapped, in front
            CHECK(z_at(top, 11) < 1.0);
            if (hide) {
                CHECK(pixel_at(m, s, mid, 11, 0) > 15.0);  // carried on, not snapped
                CHECK(z_at(mid, 11) > 2.2);                 // behind the background
            } else {
                CHECK(pixel_at(m, s, mid, 11, 0) < 10.5);
                CHECK(z_at(mid, 11) < 1.0);
            }
        }
    });
}

// 96x32, 14 frames, one object: a 24x10 rectangle (rows 10-19) whose left edge is at 4 + 3t (the prep's
// registered motion says so), with a 4x4 notch in its lower edge (rows 16-19, its columns 10-13), behind a
// still bar (columns 40-44, the background) that cuts it from frame 5 on.
static Scene rectangle_behind_bar_scene() {
    Scene s = noise_scene(96, 32, 14, 150);
    s.objects = 1;
    const int W = s.width;
    for (int t = 0; t < s.frames; ++t) {
        std::vector<uint8_t> ids((size_t)W * s.height, 0);
        const int left = 4 + 3 * t;
        for (int y = 10; y < 20; ++y)
            for (int x = left; x < left + 24; ++x) {
                const bool notch = y >= 16 && x - left >= 10 && x - left < 14, bar = x >= 40 && x <= 44;
                if (!notch && !bar) ids[(size_t)y * W + x] = 1;
            }
        s.label_ids.push_back(ids);
    }
    s.object_motion.assign(1, std::vector<std::array<float, 3>>((size_t)s.frames - 1, {3.f, 0.f, 1.f}));
    return s;
}

TEST_CASE("train: the masks' occluders are what crosses an object, not the object's own notch") {
    // The bar hides the columns of the rectangle it covers (frames 5-12); the rectangle moves 3 px a frame, so
    // the frames before and after show those columns. At frames 6 and 7 the bar's pixels inside the
    // rectangle, less the column next to the mask on each side (41-43, rows 10-19), are occluders. Frames with
    // fewer than four frames before or after them hold none (0-3, 10-13), nor frame 4 (the bar is beside the
    // rectangle then). The notch moves with the rectangle and is never covered: nothing but the bar is marked.
    const Scene s = rectangle_behind_bar_scene();
    const int W = s.width;
    const auto occ = mask_occluders(s);
    REQUIRE((int)occ.size() == s.frames);
    for (int t = 0; t < s.frames; ++t) {
        int on_bar = 0, elsewhere = 0;
        for (int y = 0; y < s.height; ++y)
            for (int x = 0; x < W; ++x)
                if (occ[(size_t)t][(size_t)y * W + x]) (x >= 41 && x <= 43 && y >= 10 && y < 20 ? on_bar : elsewhere) += 1;
        CAPTURE(t);
        CHECK(elsewhere == 0);
        if (t == 6 || t == 7) CHECK(on_bar == 30);
        else if (t < 5 || t > 9) CHECK(on_bar == 0);
    }
    // The layered depth puts them in front of the object: 11/30 against the object's 0.5 and the background's 1.
    Scene l = s;
    REQUIRE(layered_depth_from_masks(l, true));
    CHECK(l.depth[6][(size_t)14 * W + 42] == kLayerOccluder);
    CHECK(l.depth[6][(size_t)14 * W + 30] == kLayerObject);
    CHECK(l.depth[4][(size_t)14 * W + 42] == kLayerBackground);
    // The mask term does not pull the object's Gaussians out from behind them (as on another object's mask).
    const auto field = mask_distance_field(l);
    const size_t hw = (size_t)W * s.height;
    CHECK(field[6 * hw + (size_t)14 * W + 42] == GaussMaskLoss::kOther);
    CHECK(field[4 * hw + (size_t)14 * W + 42] == 3 * GaussMaskLoss::kScale);  // beside the rectangle (39) then
    Scene plain = s;
    REQUIRE(layered_depth_from_masks(plain, false));
    CHECK(plain.depth[6][(size_t)14 * W + 42] == kLayerBackground);
}

TEST_CASE("train: background tracks over the masks' occluders start in front, and objects' targets behind them stay") {
    // rectangle_behind_bar_scene with its layered depth. A background track on the bar inside the
    // rectangle's rows (42, 14), seen in every frame, lies on an occluder at frames 6 and 7: it starts in
    // front of the object (lifted depth 0.1) at every frame; one on the bar below the rectangle (42, 25)
    // stays behind (2). An object seed at (24, 14) seen at frame 0 only is carried with the rectangle
    // (24 + 3t) and lands on the bar's occluder pixels at frame 6 (x 42): with the occluders it stays there
    // (hidden), so its straight path is kept; without them it is snapped to the mask's edge at frame 6.
    for (bool occluders : {true, false}) {
        Scene s = rectangle_behind_bar_scene();
        REQUIRE(layered_depth_from_masks(s, occluders));
        const size_t T = (size_t)s.frames;
        const std::vector<std::array<float, 2>> pts = {{42.f, 14.f}, {42.f, 25.f}, {24.f, 14.f}};
        s.track_points = (int)pts.size();
        std::vector<float> tr(T * pts.size() * 4, 0.f);
        for (size_t t = 0; t < T; ++t)
            for (size_t p = 0; p < pts.size(); ++p) {
                float* a = &tr[(t * pts.size() + p) * 4];
                a[0] = pts[p][0], a[1] = pts[p][1], a[2] = (p < 2 || t == 0) ? 1.f : 0.f, a[3] = 1.f;
            }
        s.tracks[0] = tr;
        TrainConfig cfg = carry_config(3);
        for_each_device([&](Runtime& rt) {
            std::string how;
            const auto m = initialise_model(rt, s, cfg, &how);
            REQUIRE(m.count == 3);
            CHECK((how.find("background tracks over occluders in front") != std::string::npos) == occluders);
            auto z_at = [&](size_t i, int t) { return depth_at(m, i, t); };
            size_t front = 3, below = 3, obj = 3;
            for (size_t i = 0; i < 3; ++i) {
                const double x = pixel_at(m, s, i, 0, 0), y = pixel_at(m, s, i, 0, 1);
                if (std::abs(x - 42) < 0.5) (y < 20 ? front : below) = i;
                else obj = i;
            }
            REQUIRE(front < 3);
            REQUIRE(below < 3);
            REQUIRE(obj < 3);
            MESSAGE("occluders " << occluders << ": depth of the track over the bar " << z_at(front, 0) << " / "
                                 << z_at(front, 7) << ", below it " << z_at(below, 7) << "; the object seed's x at frame 6 "
                                 << pixel_at(m, s, obj, 6, 0));
            for (int t : {0, 6, 13}) {
                CHECK(std::abs(z_at(front, t) - (occluders ? 0.1 : 2.0)) < 1e-3);
                CHECK(std::abs(z_at(below, t) - 2.0) < 1e-3);
                CHECK(z_at(obj, t) < 0.6);  // the object's layer
            }
            if (occluders) CHECK(std::abs(pixel_at(m, s, obj, 6, 0) - 42.0) < 0.05);
            else CHECK(std::abs(pixel_at(m, s, obj, 6, 0) - 42.0) > 0.3);
        });
    }
}

TEST_CASE("train: the masks' layered depth sets the initial depths, and the depth loss runs on it only when asked, the metric term too") {
    // make_scene's clip without its depth prior: the masks' layered depth stands in. By default the step's
    // depth term is off on it (mask_depth_loss false), and on with mask_depth_loss; a real depth prior keeps it.
    auto d = test::scratch_dir("mask-depth-loss");
    const Scene prior = load_scene(make_scene(d, 6, 48, 32).string());
    Scene layered = prior;
    layered.depth.clear();
    REQUIRE(layered_depth_from_masks(layered, true));
    for_each_device([&](Runtime& rt) {
        for (const Scene* s : {(const Scene*)&layered, &prior})
            for (bool on : {false, true}) {
                TrainConfig cfg;
                cfg.P = 2, cfg.L = 2, cfg.init_gaussians = 300, cfg.mask_depth_loss = on;
                const HostModel init = initialise_model(rt, *s, cfg);
                FitState st(rt, *s, cfg, init);
                const double depth = st.loss(1, 4).depth;
                CAPTURE(s->depth_source);
                CAPTURE(on);
                if (s == &layered && !on) CHECK(depth == 0.0);
                else CHECK(depth > 0.0);
            }
        // w_mask_depth: the metric term holds the rendered depth at the layers' lifted values, and its
        // gradient reaches the Gaussians' depths.
        const auto lifted = lifted_depths(layered);
        REQUIRE(lifted.size() == (size_t)layered.frames);
        std::vector<float> gz[2];
        for (float w : {0.f, 2.f}) {
            TrainConfig cfg;
            cfg.P = 2, cfg.L = 2, cfg.init_gaussians = 300, cfg.w_mask_depth = w;
            const HostModel init = initialise_model(rt, layered, cfg);
            FitState st(rt, layered, cfg, init);
            const double depth = st.loss(1, 4).depth;
            CAPTURE(w);
            if (w == 0.f) CHECK(depth == 0.0);
            else {
                const auto D = rt.read(st.engine().depth());
                double sum = 0;
                for (size_t i = 0; i < D.size(); ++i) sum += ((double)D[i] - lifted[1][i]) * ((double)D[i] - lifted[1][i]);
                const double want = w * sum / (double)D.size();
                CHECK(want > 1e-4);
                CHECK(std::abs(depth - want) <= 1e-4 * want);
            }
            st.gradient(1, 4);
            const auto g = rt.read(st.gradients().means, 3 * st.count());
            for (size_t i = 0; i < st.count(); ++i) gz[w > 0].push_back(g[3 * i + 2]);
        }
        double diff = 0;
        for (size_t i = 0; i < gz[0].size(); ++i) diff = std::max(diff, (double)std::abs(gz[1][i] - gz[0][i]));
        CHECK(diff > 1e-6);
    });
}

TEST_CASE("train: co-moving neighbours do not carry an object's seed off its mask") {
    // 48x32, 12 frames, no depth prior, one object: an 8x8 square (rows 8-15) whose left edge is at 6 + 2t.
    // Query frame 5 has a seed on it at (10 + 2t, 12) visible at frames 4-6 only, and two tracks beside it
    // (y 11 and 13) seen everywhere that move with the square up to frame 6 and then also 2 px a frame down,
    // off the object (as a prior's tracks do that slide onto the background). With init_neighbours and the
    // masks the seed is carried with them while it stays on the square (frame 7) and by the mask after
    // that; without masks the neighbours take it down with them.
    Scene s = moving_square_scene(130, 11);
    const int T = s.frames, W = s.width;
    s.track_points = 3;
    std::vector<float> tr((size_t)T * 3 * 4, 0.f);
    for (int t = 0; t < T; ++t) {
        const float down = 2.f * (float)std::max(0, t - 6);
        const float pts[3][3] = {{10.f + 2 * t, 12.f, (t >= 4 && t <= 6) ? 1.f : 0.f},
                                 {10.f + 2 * t, 11.f + down, 1.f},
                                 {10.f + 2 * t, 13.f + down, 1.f}};
        for (int p = 0; p < 3; ++p) {
            float* d = &tr[((size_t)t * 3 + p) * 4];
            d[0] = pts[p][0], d[1] = pts[p][1], d[2] = pts[p][2], d[3] = 1.f;
        }
    }
    s.tracks[5] = tr;
    Scene bare = s;  // the same scene without its masks
    bare.objects = 0;
    bare.label_ids.clear();
    TrainConfig cfg;
    cfg.P = 3, cfg.L = 0, cfg.init_gaussians = 100, cfg.use_labels = cfg.use_features = false;
    cfg.init_neighbours = true;
    for_each_device([&](Runtime& rt) {
        for (const Scene* sc : {&s, &bare}) {
            const bool masks = sc == &s;
            const auto m = initialise_model(rt, *sc, cfg);
            REQUIRE(m.count == 3);
            auto at = [&](size_t i, int t, int c) { return pixel_at(m, s, i, t, c); };
            size_t seed = m.count;  // the Gaussian with the colour of the seed's query pixel (20, 12) at frame 5
            for (size_t i = 0; i < m.count; ++i)
                if (m.colors[3 * i] == s.images[5][(size_t)12 * W + 20]) seed = i;
            REQUIRE(seed < m.count);
            INFO("masks " << masks << ": the seed at frame 0 (" << at(seed, 0, 0) << ", " << at(seed, 0, 1) << "), 11 ("
                          << at(seed, 11, 0) << ", " << at(seed, 11, 1) << ")");
            CHECK(std::abs(at(seed, 0, 0) - 10.0) < 3.0);  // carried back with the square either way
            CHECK(std::abs(at(seed, 11, 0) - 32.0) < 3.0);
            if (masks) CHECK(at(seed, 11, 1) < 16.0);  // on the square (rows 8-15): frame 7's 14, then the mask's
            else CHECK(at(seed, 11, 1) > 18.0);        // taken down with the neighbours (22)
        }
    });
}

TEST_CASE("train: fit options survive JSON, validate rejects bad values") {
    TrainConfig a;
    a.iters = 123, a.seed = 7, a.P = 3, a.L = 2, a.w_flow = 0.5f, a.use_arap = false, a.max_gaussians = 4242;
    a.lr_pos0 = 1e-4f, a.densify_until = 99, a.background[1] = 0.5f;
    TrainConfig b;
    b.apply_json(a.to_json(), "round trip");
    CHECK(b.to_json() == a.to_json());
    CHECK(b.iters == 123);
    CHECK(b.seed == 7u);
    CHECK(b.max_gaussians == 4242u);
    CHECK(b.use_arap == false);
    CHECK(b.background[1] == 0.5f);
    CHECK_NOTHROW(TrainConfig().validate());
    auto bad = [](auto change, const std::string& needle) {
        TrainConfig c;
        change(c);
        expect_input_error([&] { c.validate(); }, needle);
    };
    bad([](TrainConfig& c) { c.iters = -1; }, "--iters");
    bad([](TrainConfig& c) { c.P = 40, c.L = 20; }, "P + 2L");
    bad([](TrainConfig& c) { c.w_depth = -1; }, "loss weights");
    bad([](TrainConfig& c) { c.lr_color = NAN; }, "learning rates");
    bad([](TrainConfig& c) { c.init_opacity = 1.0f; }, "init_opacity");
    bad([](TrainConfig& c) { c.arap_radius = 0; }, "ARAP");

    // Where a fresh fit may write: nothing there, an empty folder, or only the scene being fitted.
    auto d = test::scratch_dir("train-outdir");
    CHECK(output_folder_free((d / "none").string(), ""));
    CHECK(output_folder_free(d.string(), (d / "scene").string()));
    fs::create_directories(d / "scene");
    CHECK(output_folder_free(d.string(), (d / "scene").string()));
    CHECK_FALSE(output_folder_free(d.string(), ""));
    CHECK_FALSE(output_folder_free(d.string(), (d / "other").string()));
    std::ofstream(d / "log.jsonl") << "{}";
    CHECK_FALSE(output_folder_free(d.string(), (d / "scene").string()));
    CHECK_FALSE(output_folder_free((d / "log.jsonl").string(), ""));
    fs::remove_all(d);
}

// ---------------------------------------------------------------------------------------------------
// End to end: prep a tiny synthetic clip, fit, resume, bad input (default device only)

namespace {

// Small and fast, constant learning rates (so a run cut at step k and resumed follows the same schedule as
// an uninterrupted one; the decays run over `iters`), densification, ARAP rebuilds and checkpoints inside.
TrainConfig small_config(int iters) {
    TrainConfig c;
    c.iters = iters;
    c.P = 2, c.L = 2;
    c.init_gaussians = 500, c.max_gaussians = 2000, c.init_opacity = 0.5f;
    // No opacity reset: with min_opacity 0.05 above the reset cap 0.01, the next densification 50 steps
    // later prunes nearly every Gaussian (562 -> 10 here); opacity_reset has its own test.
    c.densify_from = 100, c.densify_every = 50, c.densify_until = 250, c.opacity_reset_every = 0;
    c.grad_threshold = 5e-3f;  // some Gaussians densify, others not: the statistic matters on resume
    c.arap_nodes = 64, c.arap_every = 50;
    c.log_every = 10, c.checkpoint_every = 100;
    c.lr_pos0 = c.lr_pos1 = 2e-4f;
    c.lr_poly0 = c.lr_poly1 = 1e-3f;
    c.lr_fourier0 = c.lr_fourier1 = 2e-4f;
    return c;
}

FitSummary run_fit(const fs::path& scene, const fs::path& out, const TrainConfig& c, bool resume = false) {
    FitOptions o;
    o.scene_dir = scene.string();
    o.output_dir = out.string();
    o.config = c;
    o.resume = resume;
    o.quiet = true;
    return fit(o);
}

// The fit of `c` stopped after `step` steps (FitOptions::stop, as a SIGINT stops it): a checkpoint there.
void run_fit_until(const fs::path& scene, const fs::path& out, const TrainConfig& c, int step) {
    FitOptions o;
    o.scene_dir = scene.string();
    o.output_dir = out.string();
    o.config = c;
    o.quiet = true;
    o.stop = [step](int done) { return done == step; };
    CHECK_THROWS_AS(fit(o), Interrupted);
}

nlohmann::json read_json(const fs::path& p) {
    std::ifstream in(p);
    REQUIRE_MESSAGE(in.good(), "cannot open " << p.string());
    return nlohmann::json::parse(in);
}

std::vector<nlohmann::json> read_log(const fs::path& p) {
    std::ifstream in(p);
    std::vector<nlohmann::json> v;
    std::string line;
    while (std::getline(in, line)) v.push_back(nlohmann::json::parse(line));
    return v;
}

// Largest difference over every parameter array of two model folders (-1 when the counts differ).
double model_diff(const fs::path& a, const fs::path& b) {
    auto ma = load_model(a.string()), mb = load_model(b.string());
    if (ma.count != mb.count) return -1;
    double m = 0;
    for (const auto& g : param_groups(ma.config)) {
        const auto &va = group_vector(ma, g.group), &vb = group_vector(mb, g.group);
        for (size_t i = 0; i < va.size(); ++i) m = std::max(m, (double)std::abs(va[i] - vb[i]));
    }
    return m;
}

}  // namespace

TEST_CASE("train: a small fit writes its files, beats the mean colour, resumes exactly and rejects bad input") {
    using clock = std::chrono::steady_clock;
    const auto t0 = clock::now();
    auto d = test::scratch_dir("train-fit");
    const fs::path scene = make_scene(d, 6, 48, 32);
    const Scene s = load_scene(scene.string());
    REQUIRE(s.has_tracks());
    REQUIRE(s.has_depth());
    REQUIRE(s.objects == 1);

    // Mean-colour baseline: every pixel of a frame predicted by the frame's mean colour.
    double base_psnr = 0;
    const size_t hw = (size_t)s.width * s.height;
    for (const auto& img : s.images) {
        double se = 0;
        for (int c = 0; c < 3; ++c) {
            double mean = 0;
            for (size_t p = 0; p < hw; ++p) mean += img[c * hw + p] / hw;
            for (size_t p = 0; p < hw; ++p) se += std::pow(img[c * hw + p] - mean, 2);
        }
        base_psnr += psnr_from_mse(se / (3 * hw)) / s.frames;
    }

    // The uninterrupted run.
    const int N = 300;
    const auto full = run_fit(scene, d / "full", small_config(N));
    const auto sj = read_json(d / "full" / "summary.json");
    MESSAGE("fit: PSNR " << full.psnr << " dB (mean-colour baseline " << base_psnr << " dB), SSIM " << full.ssim << ", "
                         << full.gaussians << " Gaussians, " << full.seconds << " s on " << full.device);
    CHECK(sj.at("psnr").get<double>() == doctest::Approx(full.psnr).epsilon(1e-12));
    CHECK(std::isfinite(full.psnr));
    CHECK(full.psnr > base_psnr + 5.0);
    CHECK(sj.at("ssim").get<double>() == doctest::Approx(full.ssim).epsilon(1e-12));
    CHECK(full.ssim > 0.3);
    CHECK(sj.at("render_overflows").get<int>() == full.render_overflows);  // the renders' overflows, reported
    CHECK(full.ssim <= 1.0);
    CHECK(sj.at("seconds").get<double>() > 0);
    CHECK(sj.at("iterations") == N);
    CHECK(sj.at("gaussians") == full.gaussians);
    CHECK(full.gaussians > 0);
    CHECK(full.gaussians <= 2000);
    CHECK(sj.at("device") == full.device);
    CHECK(!full.device.empty());
    CHECK(sj.at("per_frame_psnr").size() == (size_t)s.frames);
    CHECK(sj.at("priors").at("tracks") == true);
    const auto log = read_log(d / "full" / "log.jsonl");
    REQUIRE(log.size() == (size_t)N / 10);
    for (size_t i = 0; i < log.size(); ++i) {
        CHECK(log[i].at("step") == 10 * (int)(i + 1));
        for (const char* k : {"loss", "l1", "ssim", "psnr", "depth", "flow", "label", "arap", "gaussians"})
            CHECK_MESSAGE(log[i].contains(k), "log line " << i << " has no '" << k << "'");
        CHECK(std::isfinite(log[i].at("loss").get<double>()));
    }
    CHECK(log.back().at("loss").get<double>() < log.front().at("loss").get<double>());
    CHECK(log.back().at("flow").get<double>() > 0);  // the flow/track loss ran
    CHECK(log.back().at("label").get<double>() > 0);
    CHECK(log.back().at("gaussians") != log.front().at("gaussians"));  // densification ran
    const auto png = io::read_image((d / "full" / "loss.png").string());
    CHECK(png.width == 800);
    CHECK(fs::exists(d / "full" / "render_mid.png"));
    CHECK(read_json(d / "full" / "checkpoint" / "state.json").at("step") == N);
    CHECK(fs::exists(d / "full" / "checkpoint" / "adam_m_means.npy"));
    CHECK(load_model((d / "full" / "model").string()).count == full.gaussians);
    CHECK(model_diff(d / "full" / "model", d / "full" / "checkpoint" / "model") == 0.0);

    // Cut at step 200 (a densification, ARAP rebuild and checkpoint step) and resumed to 300: the same fit,
    // bit for bit where the backward sums gradients in a fixed order (Records: every device without native
    // float atomics, so both CPU devices here); with float atomics (GPUs) only close.
    const char* reduce_env = std::getenv("VGR_GRAD_REDUCE");
    const bool atomic = reduce_env && *reduce_env ? std::string(reduce_env) == "atomic" : select_device("").float_atomic_add;
    auto same_fit = [&](const FitSummary& r, double diff) {
        if (!atomic) {
            CHECK(diff == 0.0);
            CHECK(r.psnr == full.psnr);
            CHECK(r.gaussians == full.gaussians);
        } else {
            CHECK(std::abs(r.psnr - full.psnr) < 1.0);
            CHECK(std::abs((double)r.gaussians - (double)full.gaussians) < 0.1 * full.gaussians);
        }
    };
    run_fit_until(scene, d / "cut", small_config(N), 200);
    CHECK(read_json(d / "cut" / "checkpoint" / "state.json").at("step") == 200);
    CHECK_FALSE(fs::exists(d / "cut" / "model"));  // stopped: no model, no summary
    CHECK_FALSE(fs::exists(d / "cut" / "summary.json"));
    const auto resumed = run_fit(scene, d / "cut", small_config(N), true);
    CHECK(resumed.iterations == N);
    CHECK(read_json(d / "cut" / "checkpoint" / "state.json").at("step") == N);
    const double diff = model_diff(d / "full" / "model", d / "cut" / "model");
    MESSAGE("resumed at 200: PSNR " << resumed.psnr << " vs " << full.psnr << ", max parameter difference " << diff);
    same_fit(resumed, diff);
    const auto log2 = read_log(d / "cut" / "log.jsonl");
    REQUIRE(log2.size() == log.size());
    for (size_t i = 0; i < log.size(); ++i) {
        INFO("log line " << i);
        CHECK(log2[i].at("step") == log[i].at("step"));
        if (!atomic) CHECK(log2[i].at("loss") == log[i].at("loss"));
    }

    // Cut between densification / ARAP rebuild steps (175) and resumed: the checkpoint carries the
    // densification statistics and the ARAP nodes and neighbours.
    run_fit_until(scene, d / "cut175", small_config(N), 175);
    const auto st175 = read_json(d / "cut175" / "checkpoint" / "state.json");
    CHECK(st175.at("arap").at("nodes").size() == 64);
    CHECK(st175.at("arap").at("neighbours").size() == 64 * 5);
    CHECK(io::read_npy((d / "cut175" / "checkpoint" / "densify_accum.npy").string()).size() == st175.at("gaussians"));
    const auto resumed175 = run_fit(scene, d / "cut175", small_config(N), true);
    const double diff175 = model_diff(d / "full" / "model", d / "cut175" / "model");
    MESSAGE("resumed at 175: PSNR " << resumed175.psnr << " vs " << full.psnr << ", max parameter difference " << diff175);
    same_fit(resumed175, diff175);

    // Bad input: one clear InputError each.
    fs::create_directories(d / "noscene");
    expect_input_error([&] { run_fit(d / "noscene", d / "o1", small_config(10)); }, "scene.json");
    expect_input_error([&] { run_fit(scene, d / "full", small_config(10)); }, "not empty");
    fs::create_directories(d / "o2");
    std::ofstream(d / "o2" / "notes.txt") << "x";
    expect_input_error([&] { run_fit(scene, d / "o2", small_config(10), true); }, "no checkpoint");
    {  // a broken scene folder names the file
        fs::copy(scene, d / "bad_scene", fs::copy_options::recursive);
        std::vector<float> v(6 * 10 * 3, 1.f);
        io::write_npy((d / "bad_scene" / "tracks" / "q00000.npy").string(), {6, 10, 3}, v.data());
        expect_input_error([&] { run_fit(d / "bad_scene", d / "o5", small_config(10)); }, "q00000.npy");
        fs::remove(d / "bad_scene" / "frames" / "00003.png");
        expect_input_error([&] { load_scene((d / "bad_scene").string()); }, "00003.png");
    }
    TrainConfig c;
    expect_input_error([&] { c.apply_json(nlohmann::json{{"iters", 5}, {"itres", 5}}, "my.json"); }, "unknown option 'itres'");
    expect_input_error([&] { c.apply_json(nlohmann::json{{"iters", 5}, {"itres", 5}}, "my.json"); }, "my.json");
    expect_input_error([&] { c.apply_json(nlohmann::json{{"iters", "many"}}, "my.json"); }, "iters");
    expect_input_error([&] { c.apply_json(nlohmann::json::array({1, 2}), "my.json"); }, "my.json");
    auto bad = small_config(10);
    bad.init_gaussians = 5000;
    expect_input_error([&] { run_fit(scene, d / "o3", bad); }, "init_gaussians");
    {  // the command line: --config with an unknown key is one line on stderr and a non-zero exit
        std::ofstream(d / "bad.json") << R"({"iters": 10, "learning_rate": 0.1})";
        const std::string cmd = std::string(VGR_CLI_PATH) + " fit " + scene.string() + " -o " + (d / "o4").string() +
                                " --config " + (d / "bad.json").string() + " 2>" + (d / "err.txt").string();
        CHECK(std::system(cmd.c_str()) != 0);
        std::ifstream in(d / "err.txt");
        std::string all((std::istreambuf_iterator<char>(in)), std::istreambuf_iterator<char>());
        INFO("stderr: " << all);
        CHECK(all.rfind("vgr: error: ", 0) == 0);
        CHECK(all.find("unknown option 'learning_rate'") != std::string::npos);
        CHECK(std::count(all.begin(), all.end(), '\n') == 1);
        CHECK_FALSE(fs::exists(d / "o4" / "model"));
    }
    {  // the command line on a frame folder: prepared into MODEL_DIR/scene; typed options win over --config
        auto cj = small_config(40).to_json();
        std::ofstream(d / "cli.json") << cj.dump();
        const std::string cmd = std::string(VGR_CLI_PATH) + " fit " + (d / "in" / "frames").string() + " -o " +
                                (d / "cli").string() + " --config " + (d / "cli.json").string() +
                                " --iters 20 --no-arap -q > " + (d / "out.txt").string() + " 2>&1";
        CHECK(std::system(cmd.c_str()) == 0);
        std::ifstream in(d / "out.txt");
        std::string all((std::istreambuf_iterator<char>(in)), std::istreambuf_iterator<char>());
        INFO("output: " << all);
        CHECK(all.rfind("psnr ", 0) == 0);
        CHECK(fs::exists(d / "cli" / "scene" / "scene.json"));
        const auto cs = read_json(d / "cli" / "summary.json");
        CHECK(cs.at("iterations") == 20);
        CHECK(cs.at("config").at("use_arap") == false);
        CHECK(cs.at("config").at("init_gaussians") == 500);
        CHECK(read_log(d / "cli" / "log.jsonl").back().at("arap") == 0.0);
    }
    {  // --quick: its schedule and cap, under --config and the typed options
        std::ofstream(d / "quick.json") << R"({"init_gaussians": 500})";
        std::ofstream(d / "quick2.json") << R"({"iters": 0, "init_gaussians": 500, "max_gaussians": 900})";
        auto quick_fit = [&](const std::string& name, const std::string& config, const std::string& extra) {
            const std::string cmd = std::string(VGR_CLI_PATH) + " fit " + scene.string() + " -o " + (d / name).string() +
                                    " --quick --config " + (d / config).string() + extra + " -q > /dev/null 2>&1";
            CHECK(std::system(cmd.c_str()) == 0);
            return read_json(d / name / "summary.json").at("config");
        };
        const auto q1 = quick_fit("quick1", "quick.json", " --iters 0");
        CHECK(q1.at("max_gaussians") == TrainConfig::kQuickMaxGaussians);  // --quick's cap
        CHECK(q1.at("iters") == 0);                                         // typed over --quick
        CHECK(TrainConfig().max_gaussians != TrainConfig::kQuickMaxGaussians);
        CHECK(quick_fit("quick2", "quick2.json", "").at("max_gaussians") == 900);  // --config over --quick
        const auto q3 = quick_fit("quick3", "quick2.json", " --max-gaussians 800");
        CHECK(q3.at("max_gaussians") == 800);  // typed over both
        TrainConfig c2;
        c2.apply_quick();
        CHECK(c2.iters == TrainConfig::kQuickIters);
        CHECK(c2.iters < TrainConfig().iters);
    }
    const double secs = std::chrono::duration<double>(clock::now() - t0).count();
    MESSAGE("end-to-end test took " << secs << " s");
    if (!std::getenv("VGR_KEEP_TEST_DIR")) fs::remove_all(d);  // keep it for a look
}

TEST_CASE("train: the ARAP term runs on steps whose frame has no query points") {
    // Tracks from frames 0 and 4 of 6 only: steps at frames 1, 2, 3, 5 have no flow term, and still compare
    // the neighbourhoods at t1 with those at a second frame (they compared t1 with itself, energy 0, before).
    auto d = test::scratch_dir("train-arap-no-tracks");
    const fs::path scene = make_scene(d, 6, 48, 32, 4);
    const Scene s = load_scene(scene.string());
    REQUIRE(s.tracks.size() == 2);
    TrainConfig c = small_config(24);
    c.log_every = 1;
    c.densify_from = 1000;
    run_fit(scene, d / "fit", c);
    const auto log = read_log(d / "fit" / "log.jsonl");
    REQUIRE(log.size() == 24);
    int with_energy = 0;
    for (const auto& l : log) with_energy += l.at("arap").get<double>() > 1e-9;
    MESSAGE(with_energy << " of 24 steps with an ARAP energy");
    // t2 = t1 by chance on about 1 in 6 steps; every other step has a non-rigid neighbourhood change.
    CHECK(with_energy >= 14);
}

// ---------------------------------------------------------------------------------------------------
// Per-Gaussian motion term (kernels/loss/gauss_flow.cl)
namespace {
struct GflowCase {
    int W = 40, H = 30, T = 5, t1 = 1, t2 = 3, NB = 4, cell = 5, gx = 8, gy = 6, npts = 48;
    std::vector<double> means, coefs, basis1, basis2, tracks, depth, alpha;
    std::vector<int> cells;
    double bg = 1.0, min_alpha = 0.05, z_margin = 0.1, max_spread = 2.0;
};
// piecewise_constant: the displacement is constant on each side of the boundary and the confidence is one
// value, so the target does not change with a Gaussian's position away from the boundary (the gradient treats
// the target as a constant, as the kernel does, and finite differences then see the same function).
GflowCase gflow_case(int n, uint32_t seed, bool piecewise_constant = false) {
    GflowCase c;
    std::mt19937 rng(seed);
    c.means = random_vec((size_t)n * 3, seed + 1, -1, 1);
    for (int i = 0; i < n; ++i) c.means[3 * i + 2] = uni(rng, 0.5, 2.0);
    c.coefs = random_vec((size_t)n * c.NB * 3, seed + 2, -0.05, 0.05);
    c.basis1 = random_vec(c.NB, seed + 3, -1, 1);
    c.basis2 = random_vec(c.NB, seed + 4, -1, 1);
    c.depth = random_vec((size_t)c.W * c.H, seed + 5, 0.5, 2.0);
    c.alpha = random_vec((size_t)c.W * c.H, seed + 6, 0.0, 1.0);
    c.tracks.assign((size_t)c.T * c.npts * 4, 0.0);
    c.cells.assign((size_t)c.gx * c.gy, -1);
    for (int j = 0; j < c.npts; ++j) {
        const int cx = j % c.gx, cy = j / c.gx;
        // A smooth displacement field with a jump (a motion boundary) at cx = 5.
        const double dx = 1.0 + (piecewise_constant ? 0.0 : 0.2 * cy) + (cx >= 5 ? 4.0 : 0.0);
        const double dy = -0.5 + (piecewise_constant ? 0.0 : 0.1 * cx);
        for (int t = 0; t < c.T; ++t) {
            double* d = &c.tracks[((size_t)t * c.npts + j) * 4];
            d[0] = (cx + 0.5) * c.cell - 0.5 + dx * (t - c.t1) * 0.5;
            d[1] = (cy + 0.5) * c.cell - 0.5 + dy * (t - c.t1) * 0.5;
            d[2] = uni(rng) < 0.93 ? 1 : 0;
            d[3] = piecewise_constant ? 0.8 : uni(rng, 0.2, 1);
        }
        if (uni(rng) < 0.95) c.cells[(size_t)cy * c.gx + cx] = j;
    }
    return c;
}
struct GflowOut {
    std::vector<float> stats, w, v_coefs, v_means;
};
GflowOut device_gflow(Runtime& rt, const GflowCase& c, float weight) {
    const size_t n = c.means.size() / 3, wg = wg_of(rt);
    const std::string opts = "-DTRAJ_P=" + std::to_string(c.NB) + " -DTRAJ_L=0 -DWG=" + std::to_string(wg);
    auto k_res = rt.kernel("loss/gauss_flow.cl", "gflow_residuals", opts);
    auto k_red = rt.kernel("loss/gauss_flow.cl", "gflow_reduce", opts);
    auto k_grad = rt.kernel("loss/gauss_flow.cl", "gflow_grad", opts);
    auto means = rt.upload(to_f(c.means), "means"), coefs = rt.upload(to_f(c.coefs), "coefs");
    auto b1 = rt.upload(to_f(c.basis1), "b1"), b2 = rt.upload(to_f(c.basis2), "b2");
    auto tr = rt.upload(to_f(c.tracks), "tracks");
    auto cells = rt.upload(std::vector<int32_t>(c.cells.begin(), c.cells.end()), "cells");
    auto depth = rt.upload(to_f(c.depth), "depth"), alpha = rt.upload(to_f(c.alpha), "alpha");
    const size_t groups = (n + wg - 1) / wg;
    auto resid = rt.alloc<float>(2 * n, "resid"), w = rt.alloc<float>(n, "w"), partials = rt.alloc<float>(3 * groups, "partials");
    auto stats = rt.alloc<float>(2, "stats");
    auto v1 = rt.upload(std::vector<float>(3 * n, 0.f), "v_mu1"), v2 = rt.upload(std::vector<float>(3 * n, 0.f), "v_mu2");
    // The positions at t1 and t2 as the trainer evaluates them (train/extras.cl).
    auto k_pos = rt.kernel("train/extras.cl", "eval_positions", opts);
    auto pos1 = rt.alloc<float>(3 * n, "pos1"), pos2 = rt.alloc<float>(3 * n, "pos2");
    k_pos.args((uint32_t)n, means, coefs, b1, pos1);
    rt.launch(k_pos, Range(round_up(n, wg)), Range(wg));
    k_pos.args((uint32_t)n, means, coefs, b2, pos2);
    rt.launch(k_pos, Range(round_up(n, wg)), Range(wg));
    k_res.args((uint32_t)n, c.W, c.H, c.t1, c.t2, c.T, (uint32_t)c.npts, c.cell, c.gx, c.gy, (float)c.bg, (float)c.min_alpha,
               (float)c.z_margin, (float)c.max_spread, pos1, pos2, tr, cells, depth, alpha, resid, w, partials);
    rt.launch(k_res, Range(groups * wg), Range(wg));
    k_red.args((uint32_t)groups, c.W, c.H, partials, stats);
    rt.launch(k_red, Range(wg), Range(wg));
    k_grad.args((uint32_t)n, c.W, c.H, weight, resid, w, stats, v1, v2);
    rt.launch(k_grad, Range(round_up(n, wg)), Range(wg));
    GflowOut o{rt.read(stats), rt.read(w), {}, {}};
    std::tie(o.v_means, o.v_coefs) = expand_positions(rt, v1, v2, b1, b2, c.NB, n);
    return o;
}
ref::GaussFlowResult ref_gflow(const GflowCase& c, const std::vector<double>& coefs, double weight = 1.0) {
    return ref::gauss_flow(c.means, coefs, c.NB, c.basis1, c.basis2, c.tracks, c.npts, c.cells, c.cell, c.gx, c.gy, c.depth,
                           c.alpha, c.bg, c.min_alpha, c.z_margin, c.max_spread, c.W, c.H, c.t1, c.t2, c.T, weight);
}
}  // namespace

TEST_CASE("train: reference Gaussian motion term gradient matches central finite differences") {
    const auto c = gflow_case(300, 11, true);
    const auto r = ref_gflow(c, c.coefs, 2.0);
    REQUIRE(r.count > 30);
    REQUIRE(r.count < 250);  // hidden, undrawn, boundary and off-image Gaussians are left out
    const double h = 1e-7;
    double worst = 0, gmax = max_abs(r.grad_coefs);
    int checked = 0;
    for (size_t i = 0; i < r.w.size() && checked < 60; ++i) {
        if (r.w[i] <= 0) continue;
        for (int e = 0; e < c.NB * 3; ++e) {
            const size_t k = i * c.NB * 3 + e;
            auto cp = c.coefs, cm = c.coefs;
            cp[k] += h;
            cm[k] -= h;
            const auto rp = ref_gflow(c, cp), rm = ref_gflow(c, cm);
            if (rp.count != r.count || rm.count != r.count) continue;  // crossed a pixel or cell boundary
            const double fd = 2.0 * (rp.loss - rm.loss) / (2 * h);
            worst = std::max(worst, std::abs(fd - r.grad_coefs[k]));
        }
        ++checked;
    }
    MESSAGE("Gaussian motion term: " << r.count << " of 300 counted, max |fd - grad| " << worst << " (max |grad| " << gmax << ")");
    CHECK(checked == 60);
    CHECK(worst <= 1e-5 * gmax);
    for (size_t i = 0; i < r.w.size(); ++i)  // z (column 2) never gets a gradient: the term is 2-D motion
        for (int j = 0; j < c.NB; ++j) CHECK(r.grad_coefs[(i * c.NB + j) * 3 + 2] == 0.0);
}

TEST_CASE("train: Gaussian motion term matches the reference on every device, exact motion costs nothing") {
    for_each_device([&](Runtime& rt) {
        const auto c = gflow_case(500, 21);
        const auto r = ref_gflow(c, c.coefs, 2.0);
        const auto o = device_gflow(rt, c, 2.0f);
        MESSAGE("counted: reference " << r.count << ", device " << o.stats[1]);
        CHECK(std::abs(o.stats[1] - r.count) <= 2);  // float rounding at a pixel or cell edge may differ
        int both = 0;
        double worst = 0;
        for (size_t i = 0; i < r.w.size(); ++i) {
            if (!(r.w[i] > 0 && o.w[i] > 0)) continue;
            ++both;
            CHECK(std::abs(o.w[i] - r.w[i]) <= 1e-5);
            for (int e = 0; e < c.NB * 3; ++e) {
                const size_t k = i * c.NB * 3 + e;
                // The device divides by its own count.
                worst = std::max(worst, std::abs(o.v_coefs[k] * o.stats[1] / r.count - r.grad_coefs[k]));
            }
        }
        CHECK(both >= r.count - 2);
        CHECK(worst <= 1e-4 * max_abs(r.grad_coefs));
        CHECK(max_abs(to_d(o.v_means)) == 0.0);  // motion only: -g at t1 and +g at t2 cancel in the means
        if (o.stats[1] == (float)r.count) CHECK(std::abs(o.stats[0] - r.loss) <= 1e-4 * r.loss);

        // Every Gaussian moving exactly as the prior says where it sits: no loss, no gradient. One Gaussian,
        // drawn on the surface, on a smooth part of the field (the cells around it agree).
        GflowCase e = c;
        e.means = {-0.4, -0.3, 1.0};
        e.coefs.assign((size_t)e.NB * 3, 0.0);
        std::fill(e.alpha.begin(), e.alpha.end(), 1.0);
        std::fill(e.depth.begin(), e.depth.end(), 1.0);
        for (auto& v : e.cells) v = v < 0 ? 0 : v;
        for (int j = 0; j < e.npts; ++j)
            for (int t = 0; t < e.T; ++t) e.tracks[((size_t)t * e.npts + j) * 4 + 2] = 1.0;
        // Uniform displacement (3, -1) px from t1 to t2 everywhere: coefficient 0 carries it.
        for (int j = 0; j < e.npts; ++j) {
            double* a = &e.tracks[((size_t)e.t1 * e.npts + j) * 4];
            double* b = &e.tracks[((size_t)e.t2 * e.npts + j) * 4];
            b[0] = a[0] + 3.0, b[1] = a[1] - 1.0;
        }
        e.basis1 = {0.0, 0.0, 0.0, 0.0};
        e.basis2 = {1.0, 0.0, 0.0, 0.0};
        e.coefs[0] = 3.0 / (0.5 * e.W), e.coefs[1] = -1.0 / (0.5 * e.H);
        const auto oe = device_gflow(rt, e, 1.0f);
        CHECK(oe.stats[1] == 1.f);
        CHECK(std::abs(oe.stats[0]) < 1e-6);
        // The same Gaussian behind the rendered surface by more than the margin is not counted.
        e.means[2] = 1.0 + 2 * e.z_margin;
        CHECK(device_gflow(rt, e, 1.0f).stats[1] == 0.f);
    });
}

// ---------------------------------------------------------------------------------------------------
// Per-Gaussian mask term (kernels/loss/gauss_mask.cl)
namespace {
struct GmaskCase {
    int W = 40, H = 30, T = 4, t = 2, NB = 4, K = 2, A = 3;
    Scene scene;  // the masks (label_ids) only
    std::vector<uint16_t> dist;
    std::vector<double> means, coefs, basis, attrs;
    double range = 8.0;
};
// Object 1 a disc at (12, 15) radius 6, object 2 a rectangle x 25..34, y 5..20, absent from frame 1.
GmaskCase gmask_case(int n, uint32_t seed) {
    GmaskCase c;
    c.scene.width = c.W, c.scene.height = c.H, c.scene.frames = c.T, c.scene.objects = c.K;
    for (int t = 0; t < c.T; ++t) {
        std::vector<uint8_t> ids((size_t)c.W * c.H, 0);
        for (int y = 0; y < c.H; ++y)
            for (int x = 0; x < c.W; ++x) {
                const double dx = x - 12.0 - t, dy = y - 15.0;
                if (dx * dx + dy * dy <= 36.0) ids[(size_t)y * c.W + x] = 1;
                if (t != 1 && x >= 25 && x <= 34 && y >= 5 && y <= 20) ids[(size_t)y * c.W + x] = 2;
            }
        c.scene.label_ids.push_back(ids);
    }
    c.dist = mask_distance_field(c.scene);
    c.means = random_vec((size_t)n * 3, seed + 1, -1.1, 1.1);
    c.coefs = random_vec((size_t)n * c.NB * 3, seed + 2, -0.05, 0.05);
    c.basis = random_vec(c.NB, seed + 3, -1, 1);
    c.attrs = random_vec((size_t)n * c.A, seed + 4, 0, 1);
    return c;
}
ref::GaussMaskResult ref_gmask(const GmaskCase& c, const std::vector<double>& means, const std::vector<double>& coefs,
                               int t, double weight = 1.0) {
    return ref::gauss_mask(means, coefs, c.NB, c.basis, c.attrs, c.A, c.K, c.dist, c.W, c.H, t, c.T, c.range, weight);
}
struct GmaskOut {
    std::vector<float> stats, v_means, v_coefs;
};
GmaskOut device_gmask(Runtime& rt, const GmaskCase& c, int t, float weight) {
    const size_t n = c.means.size() / 3, wg = wg_of(rt);
    const std::string opts = "-DTRAJ_P=" + std::to_string(c.NB) + " -DTRAJ_L=0 -DWG=" + std::to_string(wg);
    auto k_res = rt.kernel("loss/gauss_mask.cl", "gmask_residuals", opts);
    auto k_red = rt.kernel("loss/gauss_mask.cl", "gmask_reduce", opts);
    auto k_grad = rt.kernel("loss/gauss_mask.cl", "gmask_grad", opts);
    auto means = rt.upload(to_f(c.means), "means"), coefs = rt.upload(to_f(c.coefs), "coefs");
    auto b = rt.upload(to_f(c.basis), "basis"), attrs = rt.upload(to_f(c.attrs), "attrs");
    auto dist = rt.upload(c.dist, "dist");
    const size_t groups = (n + wg - 1) / wg;
    auto dpix = rt.alloc<float>(2 * n, "dpix"), partials = rt.alloc<float>(3 * groups, "partials");
    auto stats = rt.alloc<float>(2, "stats");
    auto zero = rt.upload(std::vector<float>(3 * n, 0.f), "v_zero"), v = rt.upload(std::vector<float>(3 * n, 0.f), "v_mu");
    k_res.args((uint32_t)n, c.W, c.H, t, c.T, c.K, c.A, (float)c.range, means, coefs, b, attrs, dist, dpix, partials);
    rt.launch(k_res, Range(groups * wg), Range(wg));
    k_red.args((uint32_t)groups, c.W, c.H, partials, stats);
    rt.launch(k_red, Range(wg), Range(wg));
    k_grad.args((uint32_t)n, c.W, c.H, weight, dpix, stats, v);
    rt.launch(k_grad, Range(round_up(n, wg)), Range(wg));
    GmaskOut o{rt.read(stats), {}, {}};
    std::tie(o.v_means, o.v_coefs) = expand_positions(rt, zero, v, b, b, c.NB, n);
    return o;
}
}  // namespace

TEST_CASE("train: the masks' distance field is exact on the mask, Euclidean off it, and marks unseen objects") {
    const auto c = gmask_case(1, 1);
    const size_t hw = (size_t)c.W * c.H;
    auto at = [&](int k, int t, int x, int y) { return c.dist[((size_t)k * c.T + t) * hw + (size_t)y * c.W + x]; };
    CHECK(at(0, 0, 12, 15) == 0);                          // inside the disc
    CHECK(at(0, 0, 12 + 6, 15) == 0);                      // on its edge
    CHECK(std::abs(at(0, 0, 22, 15) / 32.0 - 4.0) < 0.05);  // 4 px right of the edge pixel (18, 15)
    CHECK(std::abs(at(1, 0, 20, 5) / 32.0 - 5.0) < 0.05);   // 5 px left of the rectangle
    CHECK(at(0, 0, 30, 12) == GaussMaskLoss::kOther);      // on the rectangle: the disc may be behind it
    CHECK(at(1, 0, 12, 15) == GaussMaskLoss::kOther);      // and the rectangle's field on the disc
    CHECK(at(0, 1, 30, 12) / 32.0 > 10.0);                 // frame 1 has no rectangle: a distance again
    for (size_t p = 0; p < hw; ++p) CHECK(c.dist[((size_t)1 * c.T + 1) * hw + p] == GaussMaskLoss::kUnseen);
}

TEST_CASE("train: reference Gaussian mask term gradient matches central finite differences") {
    const auto c = gmask_case(400, 31);
    const auto r = ref_gmask(c, c.means, c.coefs, c.t, 2.0);
    int outside = 0;
    for (size_t i = 0; i < r.counted.size(); ++i) outside += r.counted[i] && std::abs(r.grad_means[3 * i]) + std::abs(r.grad_means[3 * i + 1]) > 0;
    MESSAGE("mask term: " << r.count << " of 400 counted, " << outside << " off their masks");
    REQUIRE(r.count > 60);
    REQUIRE(r.count < 300);  // unlabelled and off-image Gaussians are left out
    REQUIRE(outside > 30);
    const double h = 1e-7, gmax = std::max(max_abs(r.grad_coefs), max_abs(r.grad_means));
    double worst = 0;
    int checked = 0;
    for (size_t i = 0; i < r.counted.size() && checked < 60; ++i) {
        if (!r.counted[i]) continue;
        for (int e = 0; e < c.NB * 3 + 3; ++e) {
            auto mp = c.means, mm = c.means, cp = c.coefs, cm = c.coefs;
            const bool mean = e >= c.NB * 3;
            const size_t k = mean ? 3 * i + (size_t)(e - c.NB * 3) : i * c.NB * 3 + (size_t)e;
            (mean ? mp : cp)[k] += h;
            (mean ? mm : cm)[k] -= h;
            const auto rp = ref_gmask(c, mp, cp, c.t), rm = ref_gmask(c, mm, cm, c.t);
            if (rp.count != r.count || rm.count != r.count) continue;
            const double fd = 2.0 * (rp.loss - rm.loss) / (2 * h);
            worst = std::max(worst, std::abs(fd - (mean ? r.grad_means : r.grad_coefs)[k]));
        }
        ++checked;
    }
    MESSAGE("max |fd - grad| " << worst << " (max |grad| " << gmax << ")");
    CHECK(checked == 60);
    CHECK(worst <= 1e-4 * gmax);
    for (size_t i = 0; i < r.counted.size(); ++i) CHECK(r.grad_means[3 * i + 2] == 0.0);  // x and y only
}

TEST_CASE("train: Gaussian mask term matches the reference on every device, a Gaussian on its mask costs nothing") {
    for_each_device([&](Runtime& rt) {
        const auto c = gmask_case(500, 41);
        for (int t : {c.t, 1}) {  // frame 1: object 2 is not seen, its Gaussians are not counted
            const auto r = ref_gmask(c, c.means, c.coefs, t, 2.0);
            const auto o = device_gmask(rt, c, t, 2.0f);
            MESSAGE("frame " << t << ": counted " << r.count << " (device " << o.stats[1] << "), loss " << r.loss << " (device " << o.stats[0] << ")");
            REQUIRE(o.stats[1] == (float)r.count);
            CHECK(std::abs(o.stats[0] - r.loss) <= 1e-4 * r.loss);
            double worst = 0;
            for (size_t k = 0; k < r.grad_coefs.size(); ++k) worst = std::max(worst, std::abs(o.v_coefs[k] - r.grad_coefs[k]));
            for (size_t k = 0; k < r.grad_means.size(); ++k) worst = std::max(worst, std::abs(o.v_means[k] - r.grad_means[k]));
            CHECK(worst <= 1e-4 * max_abs(r.grad_coefs));
        }
        const auto r1 = ref_gmask(c, c.means, c.coefs, 1), r2 = ref_gmask(c, c.means, c.coefs, c.t);
        CHECK(r1.count < r2.count);

        // One Gaussian labelled object 1 at the disc's centre: counted, no loss, no gradient; labelled object 2
        // there, not counted (it may be behind the disc); on the background 4 px left of the rectangle, pulled;
        // with no label above 0.5, not counted.
        GmaskCase e = c;
        e.means = {(12.0 + 2 + 0.5) / (0.5 * e.W) - 1, (15.0 + 0.5) / (0.5 * e.H) - 1, 1.0};
        e.coefs.assign((size_t)e.NB * 3, 0.0);
        e.attrs = {0.9, 0.1, 0.3};
        auto o = device_gmask(rt, e, e.t, 1.0f);
        CHECK(o.stats[1] == 1.f);
        CHECK(o.stats[0] == 0.f);
        CHECK(max_abs(to_d(o.v_means)) == 0.0);
        e.attrs = {0.1, 0.9, 0.3};
        CHECK(device_gmask(rt, e, e.t, 1.0f).stats[1] == 0.f);
        e.means = {(21.0 + 0.5) / (0.5 * e.W) - 1, (10.0 + 0.5) / (0.5 * e.H) - 1, 1.0};
        o = device_gmask(rt, e, e.t, 1.0f);
        CHECK(o.stats[1] == 1.f);
        CHECK(o.stats[0] > 0.f);
        CHECK(o.v_means[0] < 0.f);  // the rectangle is to the right: a step against the gradient moves right
        e.attrs = {0.4, 0.45, 0.9};
        CHECK(device_gmask(rt, e, e.t, 1.0f).stats[1] == 0.f);
        // Labelled as the disc on the rectangle (another object, which may hide it): not counted.
        e.attrs = {0.9, 0.1, 0.3};
        e.means = {(30.0 + 0.5) / (0.5 * e.W) - 1, (12.0 + 0.5) / (0.5 * e.H) - 1, 1.0};
        CHECK(device_gmask(rt, e, e.t, 1.0f).stats[1] == 0.f);
    });
}

TEST_CASE("train: the Gaussian mask term brings labelled Gaussians that lie off their object back onto its mask") {
    auto d = test::scratch_dir("gmask-fit");
    const Scene s = load_scene(make_scene(d, 6, 48, 32).string());
    REQUIRE(s.objects == 1);
    const auto field = mask_distance_field(s);
    const size_t hw = (size_t)s.width * s.height;
    for_each_device([&](Runtime& rt) {
        TrainConfig cfg;
        cfg.P = 2, cfg.L = 2, cfg.init_gaussians = 600, cfg.iters = 150;
        cfg.lr_poly0 = cfg.lr_poly1 = 3e-3f;  // a short run: faster, and no decay
        HostModel m = initialise_model(rt, s, cfg);
        // The field's nearest-pixel distance (px) of Gaussian i from the disc's mask at frame t (-1 off the image).
        auto dist_at = [&](const HostModel& h, size_t i, int t) {
            const auto b = trajectory_basis(h.config.P, h.config.L, h.config.tau(t));
            double x = h.means[3 * i], y = h.means[3 * i + 1];
            for (int j = 0; j < h.config.nb(); ++j)
                x += b[j] * h.pos_coefs[(i * h.config.nb() + j) * 3], y += b[j] * h.pos_coefs[(i * h.config.nb() + j) * 3 + 1];
            const int u = (int)std::lround((x + 1) * 0.5 * s.width - 0.5), v = (int)std::lround((y + 1) * 0.5 * s.height - 0.5);
            if (u < 0 || v < 0 || u >= s.width || v >= s.height) return -1.0;
            return field[(size_t)t * hw + (size_t)v * s.width + u] / (double)GaussMaskLoss::kScale;
        };
        // The Gaussians on the disc at frame 0 labelled as the disc (labels start at 0: the label loss learns
        // them), then moved 4 px right (most now off the disc, whose radius is 6 px, in every frame).
        const int A = m.config.attributes();
        std::vector<size_t> disc;
        for (size_t i = 0; i < m.count; ++i)
            if (dist_at(m, i, 0) == 0.0) disc.push_back(i);
        REQUIRE(disc.size() > 20);
        for (size_t i : disc) m.attributes[i * A] = 1.f, m.means[3 * i] += 4.f * 2.f / s.width;
        // Their mean distance from the mask over the frames.
        auto off = [&](const HostModel& h) {
            double sum = 0;
            int cnt = 0;
            for (int t = 0; t < s.frames; ++t)
                for (size_t i : disc)
                    if (const double dd = dist_at(h, i, t); dd >= 0) sum += dd, ++cnt;
            return sum / std::max(cnt, 1);
        };
        const double before = off(m);
        auto run = [&](float w) {
            TrainConfig c = cfg;
            c.w_render = c.w_depth = c.w_flow = c.w_gflow = c.w_arap = c.w_label = c.w_feature = 0.f;
            c.w_gmask = w;
            FitState st(rt, s, c, m);
            std::mt19937 rng(3);
            std::vector<int> order;
            for (int it = 0; it < c.iters; ++it) st.step(it, rng, order);
            return off(download_model(rt, st.params(), st.model_config()));
        };
        const double with = run(2.f), without = run(0.f);
        MESSAGE(disc.size() << " disc Gaussians, mean px off the mask: moved " << before << ", after 150 steps of the mask term "
                            << with << ", of no term " << without);
        CHECK(before > 1.0);
        CHECK(without == doctest::Approx(before).epsilon(0.01));
        CHECK(with < 0.3 * before);
    });
}

TEST_CASE("train: with init_labels a seed on an object starts labelled as it, the others at 0") {
    auto d = test::scratch_dir("init-labels");
    const Scene s = load_scene(make_scene(d, 6, 48, 32).string());
    REQUIRE(s.objects == 1);
    for_each_device([&](Runtime& rt) {
        TrainConfig cfg;
        cfg.P = 2, cfg.L = 2, cfg.init_gaussians = 600;
        std::string how;
        const HostModel m = initialise_model(rt, s, cfg, &how);
        const int A = m.config.attributes();
        REQUIRE(A >= 1);
        // A labelled Gaussian's seed lay on the disc at its query frame: its initial trajectory (fitted to
        // targets kept on the disc's mask) is on the mask in most frames; an unlabelled one's in few.
        auto on_disc = [&](size_t i) {
            int on = 0;
            for (int t = 0; t < s.frames; ++t) {
                const auto b = trajectory_basis(m.config.P, m.config.L, m.config.tau(t));
                double x = m.means[3 * i], y = m.means[3 * i + 1];
                for (int j = 0; j < m.config.nb(); ++j)
                    x += b[j] * m.pos_coefs[(i * m.config.nb() + j) * 3], y += b[j] * m.pos_coefs[(i * m.config.nb() + j) * 3 + 1];
                const int u = std::clamp((int)std::lround((x + 1) * 0.5 * s.width - 0.5), 0, s.width - 1);
                const int v = std::clamp((int)std::lround((y + 1) * 0.5 * s.height - 0.5), 0, s.height - 1);
                on += s.label_ids[(size_t)t][(size_t)v * s.width + u] == 1;
            }
            return on >= s.frames / 2;
        };
        int labelled = 0, labelled_on = 0, other = 0, other_on = 0;
        for (size_t i = 0; i < m.count; ++i) {
            const float a = m.attributes[i * A];
            CHECK((a == 0.f || a == 1.f));
            (a == 1.f ? labelled : other) += 1;
            (a == 1.f ? labelled_on : other_on) += on_disc(i);
        }
        MESSAGE(labelled << " seeds labelled (" << labelled_on << " on the disc in most frames), " << other << " not ("
                         << other_on << ")");
        CHECK(how.find("labels from the masks") != std::string::npos);
        CHECK(labelled > 20);
        CHECK(labelled_on >= 0.9 * labelled);
        CHECK(other_on <= 0.05 * other);
        cfg.init_labels = false;
        const HostModel z = initialise_model(rt, s, cfg);
        CHECK(max_abs(to_d(z.attributes)) == 0.0);
    });
}

TEST_CASE("train: the occlusion-order term puts the pixels its pairs name in front, without a depth prior") {
    // A textured disc moving left over a still texture, without depth or masks: prep's occlusion pairs say
    // the disc covers the texture at its edges. Fitted with and without the term, the rendered depth of each
    // pair's front pixel is nearer than its behind pixel's in most pairs with it, and in about as many as
    // chance gives without it (every depth starts at 1: the occlusion depth off in both). With the occlusion
    // depth instead of the term, the disc starts in front and the pairs come out in order too.
    auto d = test::scratch_dir("train-order");
    const int T = 8, W = 128, H = 96;
    fs::create_directories(d / "in");
    for (int t = 0; t < T; ++t) {
        std::vector<uint8_t> rgb((size_t)W * H * 3);
        const double cx = 84 - 3.0 * t, cy = 48;
        for (int y = 0; y < H; ++y)
            for (int x = 0; x < W; ++x)
                for (int c = 0; c < 3; ++c) {
                    const double u = x - cx, v = y - cy;  // the disc's texture moves with it
                    const double val = std::hypot(u, v) <= 18
                                           ? 0.6 + 0.3 * std::sin(0.9 * u + 1.3 * c) * std::cos(0.7 * v - c)
                                           : 0.45 + 0.25 * std::sin(0.5 * x + 0.4 * y + c) + 0.15 * std::cos(0.3 * x - 0.6 * y);
                    rgb[((size_t)y * W + x) * 3 + c] = (uint8_t)std::lround(255 * std::clamp(val, 0.0, 1.0));
                }
        char name[32];
        std::snprintf(name, sizeof name, "%03d.png", t);
        io::write_png_u8((d / "in" / name).string(), W, H, 3, rgb.data());
    }
    prep::PrepOptions po;
    po.input = (d / "in").string();
    po.output = (d / "scene").string();
    po.grid = 4;
    po.occlusion_order = true;
    po.quiet = true;
    prep::run_prep(po);
    const fs::path scene = d / "scene";
    const Scene s = load_scene(scene.string());
    const size_t P = s.order_pairs.size() / 5;
    MESSAGE(P << " order pairs");
    REQUIRE(P >= 10);
    REQUIRE(!s.has_depth());
    auto nearer_share = [&](const fs::path& fit) {
        const HostModel m = load_model((fit / "model").string());
        Runtime rt(test::test_devices().front());
        serve::ModelRenderer r(rt, m, serve::Channels::None);
        const SplatCamera cam = serve::view_camera(m.config, {}, serve::scene_centre_depth(m));
        serve::RenderMaps maps;
        int nearer = 0, last = -1;
        for (size_t i = 0; i < P; ++i) {
            const float* p = &s.order_pairs[5 * i];
            if ((int)p[0] != last) r.render(p[0], cam, maps), last = (int)p[0];
            const float db = maps.depth[(size_t)p[2] * W + (size_t)p[1]], df = maps.depth[(size_t)p[4] * W + (size_t)p[3]];
            nearer += df < db - 0.01f;
        }
        return (double)nearer / P;
    };
    TrainConfig on = small_config(150);
    on.densify_from = 1000;
    on.depth_from_occlusions = false;
    TrainConfig off = on;
    off.use_order = false;
    TrainConfig occ = off;
    occ.depth_from_occlusions = true;
    run_fit(scene, d / "on", on);
    run_fit(scene, d / "off", off);
    run_fit(scene, d / "occ", occ);
    const double with = nearer_share(d / "on"), without = nearer_share(d / "off"), layered = nearer_share(d / "occ");
    MESSAGE("front pixel nearer by 0.01: " << with << " of the pairs with the term, " << without << " without, "
                                           << layered << " with the occlusion depth instead");
    CHECK(with > 0.7);
    CHECK(without < 0.5);
    CHECK(layered > 0.7);
}
