// Owns: the trainer's loss and optimiser tests — render loss (L1 + SSIM), MSE/PSNR, depth loss, Adam,
// exponential_lr and LossSums: device against the double-precision reference on every device, and the
// reference gradients against central finite differences.
#include <algorithm>
#include <cmath>
#include <numeric>
#include <random>

#include "reference/loss_reference.hpp"
#include "splat_scene.hpp"
#include "test_devices.hpp"
#include "train/adam.hpp"
#include "train/depth_loss.hpp"
#include "train/image_loss.hpp"
#include "train/loss_sums.hpp"
#include "train/order_loss.hpp"
#include "train/scene.hpp"
#include "train/smooth_term.hpp"

using namespace vgr;
using namespace vgr::test;

namespace {

double uni(std::mt19937& rng) { return rng() / 4294967296.0; }

// A target with structure (smooth waves + noise) and a render that differs from it by at least 0.01 per
// value (so |x - y| has no kink within finite-difference steps). Values exactly representable as float.
struct ImagePair {
    int W, H;
    std::vector<double> x, y;
};
ImagePair image_pair(int W, int H, uint32_t seed) {
    std::mt19937 rng(seed);
    ImagePair p{W, H, {}, {}};
    const size_t n = 3 * (size_t)W * H;
    p.x.resize(n);
    p.y.resize(n);
    for (int c = 0; c < 3; ++c)
        for (int i = 0; i < H; ++i)
            for (int j = 0; j < W; ++j) {
                const size_t k = ((size_t)c * H + i) * W + j;
                const double base = 0.5 + 0.3 * std::sin(0.4 * j + 1.3 * c) * std::cos(0.3 * i - 0.7 * c);
                p.y[k] = (double)(float)(base + 0.15 * (uni(rng) - 0.5));
                const double off = (0.01 + 0.12 * uni(rng)) * (uni(rng) < 0.5 ? -1.0 : 1.0);
                p.x[k] = (double)(float)(p.y[k] + off + 0.1 * std::sin(0.9 * j + 0.5 * i));
                if (std::abs(p.x[k] - p.y[k]) < 0.01) p.x[k] = (double)(float)(p.y[k] + 0.02);
            }
    return p;
}

double max_abs(const std::vector<double>& v) {
    double m = 0;
    for (double a : v) m = std::max(m, std::abs(a));
    return m;
}

std::vector<float> random_floats(size_t n, uint32_t seed, double lo, double hi) {
    std::mt19937 rng(seed);
    std::vector<float> v(n);
    for (auto& a : v) a = (float)(lo + (hi - lo) * uni(rng));
    return v;
}

// Positive depths: a random permutation of a progression with jitter, so the gap between any two values
// (and so around the median) is at least spacing / 2.
std::vector<double> spaced_depths(size_t n, uint32_t seed) {
    std::mt19937 rng(seed);
    std::vector<size_t> perm(n);
    std::iota(perm.begin(), perm.end(), 0);
    std::shuffle(perm.begin(), perm.end(), rng);
    std::vector<double> d(n);
    for (size_t i = 0; i < n; ++i) d[i] = (double)(float)(0.5 + 1.5 * ((double)perm[i] + 0.5 * uni(rng)) / (double)n);
    return d;
}

std::vector<uint8_t> random_mask(size_t n, uint32_t seed, double keep) {
    std::mt19937 rng(seed);
    std::vector<uint8_t> m(n);
    for (auto& v : m) v = uni(rng) < keep ? 1 : 0;
    return m;
}

}  // namespace

// ---------------------------------------------------------------------------------------------------
// Render loss

TEST_CASE("loss: reference render loss gradient matches central finite differences") {
    for (auto [W, H] : {std::pair{13, 11}, std::pair{6, 4}}) {  // 6x4 is smaller than the window
        INFO("image " << W << "x" << H);
        auto p = image_pair(W, H, 7 + W);
        const auto r = ref::image_loss(p.x, p.y, W, H, 1.0, true);
        CHECK(r.loss == doctest::Approx(0.8 * r.l1 + 0.2 * (1 - r.ssim)).epsilon(1e-14));
        const double h = 1e-6, gmax = max_abs(r.grad);
        double worst = 0;
        for (size_t i = 0; i < p.x.size(); ++i) {
            auto xp = p.x, xm = p.x;
            xp[i] += h;
            xm[i] -= h;
            const double fd = (ref::image_loss(xp, p.y, W, H, 1.0, false).loss -
                               ref::image_loss(xm, p.y, W, H, 1.0, false).loss) / (2 * h);
            worst = std::max(worst, std::abs(fd - r.grad[i]));
        }
        MESSAGE(W << "x" << H << ": max |fd - grad| " << worst << " (max |grad| " << gmax << ")");
        CHECK(worst <= 1e-6 * gmax);
        // The weight scales the gradient.
        const auto r5 = ref::image_loss(p.x, p.y, W, H, 5.0, true);
        CHECK(r5.grad[3] == doctest::Approx(5.0 * r.grad[3]).epsilon(1e-12));
    }
}

TEST_CASE("loss: reference SSIM of identical images is 1 and window is normalised") {
    const auto w = ref::ssim_window();
    CHECK(std::accumulate(w.begin(), w.end(), 0.0) == doctest::Approx(1.0).epsilon(1e-15));
    CHECK(w[5] == doctest::Approx(0.266011724).epsilon(1e-8));
    auto p = image_pair(20, 9, 3);
    const auto r = ref::image_loss(p.y, p.y, 20, 9);
    CHECK(r.ssim == doctest::Approx(1.0).epsilon(1e-12));
    CHECK(r.l1 == 0.0);
    CHECK(max_abs(r.grad) <= 1e-12);  // sign(0) = 0 and SSIM is stationary at its maximum
}

TEST_CASE("loss: render loss terms and gradient match the reference on every device") {
    struct Size { int W, H; };
    const Size sizes[] = {{37, 23}, {64, 48}, {5, 3}, {130, 17}};
    for_each_device([&](Runtime& rt) {
        for (const auto& s : sizes) {
            INFO("image " << s.W << "x" << s.H);
            auto p = image_pair(s.W, s.H, 100 + s.W);
            const double weight = 5.0;
            const auto r = ref::image_loss(p.x, p.y, s.W, s.H, weight, true);
            ImageLoss loss(rt, s.W, s.H);
            auto x = rt.upload(to_f(p.x), "x");
            auto y = rt.upload(to_f(p.y), "y");
            auto grad = rt.alloc<float>(p.x.size(), "v_x");
            loss.compute(x, y, (float)weight, grad, false);
            const auto t = rt.read(loss.terms());
            const double e_l1 = std::abs(t[0] - r.l1) / r.l1, e_ssim = std::abs(t[1] - r.ssim),
                         e_mse = std::abs(t[2] - r.mse) / r.mse;
            const auto d = compare(r.grad, rt.read(grad));
            MESSAGE(s.W << "x" << s.H << ": l1 " << r.l1 << " rel err " << e_l1 << ", ssim " << r.ssim << " abs err "
                        << e_ssim << ", mse rel err " << e_mse << "; grad rel l2 " << d.rel_l2 << ", max abs "
                        << d.max_abs << " (max |ref| " << max_abs(r.grad) << ")");
            CHECK(e_l1 <= 1e-6);
            CHECK(e_ssim <= 1e-6);
            CHECK(e_mse <= 1e-6);
            CHECK(d.rel_l2 <= 2e-6);
            CHECK(d.max_abs <= 1e-5 * max_abs(r.grad));

            // Accumulate adds to what is there; evaluate() gives the same terms without a gradient.
            const auto pre = random_floats(p.x.size(), 9, -1, 1);
            rt.write(grad, pre);
            loss.compute(x, y, (float)weight, grad, true);
            std::vector<double> sum(pre.size());
            for (size_t i = 0; i < sum.size(); ++i) sum[i] = (double)pre[i] + r.grad[i];
            CHECK(compare(sum, rt.read(grad)).max_abs <= 1e-6);
            loss.evaluate(y, y);
            CHECK(rt.read(loss.terms())[1] == doctest::Approx(1.0).epsilon(1e-6));
            loss.evaluate(x, y);
            CHECK(rt.read(loss.terms()) == t);
        }
    });
}

TEST_CASE("loss: render loss is deterministic and rejects short buffers") {
    for_each_device([&](Runtime& rt) {
        auto p = image_pair(50, 31, 5);
        ImageLoss loss(rt, 50, 31);
        auto x = rt.upload(to_f(p.x), "x");
        auto y = rt.upload(to_f(p.y), "y");
        auto g1 = rt.alloc<float>(p.x.size(), "g1");
        auto g2 = rt.alloc<float>(p.x.size(), "g2");
        loss.compute(x, y, 1.0f, g1);
        const auto t1 = rt.read(loss.terms());
        loss.compute(x, y, 1.0f, g2);
        CHECK(rt.read(loss.terms()) == t1);  // bitwise
        CHECK(rt.read(g1) == rt.read(g2));
        auto small = rt.alloc<float>(10, "small");
        CHECK_THROWS_AS(loss.compute(x, small, 1.0f, g1), LaunchError);
        CHECK_THROWS_AS(loss.compute(x, y, 1.0f, small), LaunchError);
        CHECK_THROWS_AS(ImageLoss(rt, 0, 4), InputError);
    });
}

// ---------------------------------------------------------------------------------------------------
// MSE / PSNR

TEST_CASE("loss: MSE reduction and PSNR") {
    CHECK(psnr_from_mse(0.01) == doctest::Approx(20.0).epsilon(1e-14));
    CHECK(psnr_from_mse(1.0) == 0.0);
    CHECK(std::isinf(psnr_from_mse(0.0)));
    for_each_device([&](Runtime& rt) {
        for (size_t n : {size_t(1), size_t(1000), size_t(3 * 384 * 288 + 7)}) {
            INFO("n = " << n);
            const auto a = random_floats(n, 11, 0, 1), b = random_floats(n, 12, 0, 1);
            const double want = ref::mse(to_d(a), to_d(b));
            MeanSquaredError mse(rt, n);
            auto da = rt.upload(a, "a");
            auto db = rt.upload(b, "b");
            mse.compute(da, db);
            const double got = rt.read(mse.value())[0];
            CHECK(std::abs(got - want) <= 1e-6 * want);
        }
        // The render loss's MSE term is the same number.
        auto p = image_pair(40, 20, 13);
        ImageLoss il(rt, 40, 20);
        MeanSquaredError mse(rt, p.x.size());
        auto x = rt.upload(to_f(p.x), "x");
        auto y = rt.upload(to_f(p.y), "y");
        il.evaluate(x, y);
        mse.compute(x, y);
        CHECK(rt.read(il.terms())[2] == doctest::Approx(rt.read(mse.value())[0]).epsilon(1e-6));
    });
}

// ---------------------------------------------------------------------------------------------------
// Depth loss

TEST_CASE("loss: reference depth gradient matches central finite differences (median moves)") {
    for (auto [n, masked] : {std::pair{63, false}, std::pair{64, false}, std::pair{80, true}}) {
        INFO("n = " << n << (masked ? ", masked" : ""));
        const auto D = spaced_depths((size_t)n, 21 + n);
        const auto mask = masked ? random_mask((size_t)n, 5, 0.7) : std::vector<uint8_t>{};
        const auto Pn = ref::normalize_depth(spaced_depths((size_t)n, 99), mask).xn;
        const double weight = 1.5;
        const auto r = ref::depth_loss(D, Pn, mask, weight);
        REQUIRE(r.n > 2);
        const double h = 1e-7;
        double worst = 0, median_term = 0;
        for (size_t i = 0; i < D.size(); ++i) {
            auto dp = D, dm = D;
            dp[i] += h;
            dm[i] -= h;
            const double fd =
                weight * (ref::depth_loss(dp, Pn, mask, 1).loss - ref::depth_loss(dm, Pn, mask, 1).loss) / (2 * h);
            worst = std::max(worst, std::abs(fd - r.grad[i]));
            if (D[i] == r.median) {
                // Holding the median fixed would miss this pixel's derivative by dL/dm.
                const double fixed = weight * (2.0 / r.n) * ((D[i] - r.median) / r.scale - Pn[i]) / r.scale;
                median_term = std::abs(r.grad[i] - fixed);
            }
        }
        const double gmax = max_abs(r.grad);
        MESSAGE("n " << r.n << ": max |fd - grad| " << worst << " (max |grad| " << gmax << "), median's own term "
                     << median_term);
        CHECK(worst <= 1e-6 * gmax);
        CHECK(median_term > 1e-3 * gmax);  // the median's derivative is not negligible
        if (masked)
            for (size_t i = 0; i < D.size(); ++i)
                if (!mask[i]) CHECK(r.grad[i] == 0.0);
    }
}

TEST_CASE("loss: depth normalisation matches the reference, median exact") {
    struct Case { int W, H; bool masked; double lo, hi; };
    // odd and even counts, with and without mask, and values of both signs (the keys order negatives too)
    const Case cases[] = {{37, 23, false, 0.5, 2.0}, {32, 16, false, 0.5, 2.0}, {41, 29, true, 0.2, 3.0},
                          {20, 10, true, -2.0, 1.0}, {384, 288, false, 0.5, 2.0}};
    for_each_device([&](Runtime& rt) {
        for (const auto& c : cases) {
            const size_t n = (size_t)c.W * c.H;
            INFO(c.W << "x" << c.H << (c.masked ? " masked" : ""));
            const auto X = random_floats(n, 31 + c.W, c.lo, c.hi);
            const auto mask = c.masked ? random_mask(n, 17, 0.6) : std::vector<uint8_t>{};
            const auto r = ref::normalize_depth(to_d(X), mask);
            DepthLoss dl(rt, c.W, c.H);
            auto dx = rt.upload(X, "X");
            auto xn = rt.alloc<float>(n, "Xn");
            Buffer<uint8_t> dm;
            if (c.masked) dm = rt.upload(mask, "mask");
            dl.normalize(dx, c.masked ? &dm : nullptr, xn);
            const auto info = rt.read(dl.normalize_info());
            CHECK(info[0] == (float)r.median);  // exact: the median is one of the values
            CHECK(std::abs(info[1] - r.scale) <= 1e-6 * r.scale);
            CHECK(info[2] == (float)r.n);
            const auto d = compare(r.xn, rt.read(xn));
            INFO("Xn max abs " << d.max_abs);
            CHECK(d.max_abs <= 1e-5);
        }
    });
}

TEST_CASE("loss: depth loss and gradient match the reference on every device") {
    struct Case { int W, H; bool masked; };
    const Case cases[] = {{37, 23, false}, {32, 16, false}, {41, 29, true}, {7, 5, true}, {384, 288, true}};
    for_each_device([&](Runtime& rt) {
        for (const auto& c : cases) {
            const size_t n = (size_t)c.W * c.H;
            INFO(c.W << "x" << c.H << (c.masked ? " masked" : ""));
            const auto D = random_floats(n, 41 + c.W, 0.5, 2.0);
            const auto P = random_floats(n, 43 + c.W, 0.1, 5.0);
            // correlated with D so that the loss is not trivially ~2
            std::vector<float> Pc(n);
            for (size_t i = 0; i < n; ++i) Pc[i] = 3.0f * D[i] + 0.3f * P[i];
            const auto mask = c.masked ? random_mask(n, 19, 0.7) : std::vector<uint8_t>{};
            const double weight = 2.5;
            const auto pr = ref::normalize_depth(to_d(Pc), mask);
            DepthLoss dl(rt, c.W, c.H);
            auto dD = rt.upload(D, "D");
            auto dP = rt.upload(Pc, "P");
            auto dPn = rt.alloc<float>(n, "Pn");
            auto grad = rt.alloc<float>(n, "v_depth");
            Buffer<uint8_t> dm;
            if (c.masked) dm = rt.upload(mask, "mask");
            const Buffer<uint8_t>* mp = c.masked ? &dm : nullptr;
            dl.normalize(dP, mp, dPn);
            // The reference takes the device's normalised prior, so the loss comparison isolates compute().
            const auto Pn_dev = to_d(rt.read(dPn));
            CHECK(compare(pr.xn, rt.read(dPn)).max_abs <= 1e-5);
            const auto r = ref::depth_loss(to_d(D), Pn_dev, mask, weight);
            dl.compute(dD, dPn, mp, (float)weight, grad, false);
            const auto t = rt.read(dl.terms());
            const auto d = compare(r.grad, rt.read(grad));
            MESSAGE(c.W << "x" << c.H << ": n " << r.n << ", loss " << r.loss << " rel err "
                        << std::abs(t[0] - r.loss) / r.loss << ", grad rel l2 " << d.rel_l2 << ", max abs "
                        << d.max_abs << " (max |ref| " << max_abs(r.grad) << ")");
            CHECK(std::abs(t[0] - r.loss) <= 1e-5 * r.loss);
            CHECK(t[1] == (float)r.median);
            CHECK(std::abs(t[2] - r.scale) <= 1e-6 * r.scale);
            CHECK(t[3] == (float)r.n);
            CHECK(d.rel_l2 <= 1e-5);
            CHECK(d.max_abs <= 1e-4 * max_abs(r.grad));
            // The median pixel carries dL/dm.
            size_t med = n;
            for (size_t i = 0; i < n; ++i)
                if ((mask.empty() || mask[i]) && (double)D[i] == r.median) med = i;
            REQUIRE(med < n);
            CHECK(std::abs(rt.read(grad)[med] - r.grad[med]) <= 1e-4 * max_abs(r.grad));

            // Accumulate adds; invalid pixels get exactly 0 added.
            const auto pre = random_floats(n, 3, -1, 1);
            rt.write(grad, pre);
            dl.compute(dD, dPn, mp, (float)weight, grad, true);
            const auto acc = rt.read(grad);
            std::vector<double> sum(n);
            for (size_t i = 0; i < n; ++i) sum[i] = (double)pre[i] + r.grad[i];
            CHECK(compare(sum, acc).max_abs <= 1e-5);
            if (c.masked)
                for (size_t i = 0; i < n; ++i)
                    if (!mask[i]) CHECK(acc[i] == pre[i]);
        }
    });
}

TEST_CASE("loss: the metric depth term matches its reference and finite differences on every device") {
    struct Case { int W, H; bool masked; };
    const Case cases[] = {{37, 23, false}, {41, 29, true}, {7, 5, true}, {384, 288, true}};
    for_each_device([&](Runtime& rt) {
        for (const auto& c : cases) {
            const size_t n = (size_t)c.W * c.H;
            INFO(c.W << "x" << c.H << (c.masked ? " masked" : ""));
            const auto D = random_floats(n, 51 + c.W, 0.1, 2.0);
            const auto P = random_floats(n, 53 + c.W, 0.1, 2.0);
            const auto mask = c.masked ? random_mask(n, 23, 0.7) : std::vector<uint8_t>{};
            const double weight = 1.5;
            // Reference: L = mean over valid (D - P)^2, dL/dD = 2 (D - P) / n.
            double sum = 0;
            size_t nv = 0;
            for (size_t i = 0; i < n; ++i)
                if (mask.empty() || mask[i]) sum += ((double)D[i] - P[i]) * ((double)D[i] - P[i]), ++nv;
            const double loss = sum / (double)nv;
            std::vector<double> g(n, 0.0);
            for (size_t i = 0; i < n; ++i)
                if (mask.empty() || mask[i]) g[i] = weight * 2.0 * ((double)D[i] - P[i]) / (double)nv;
            DepthLoss dl(rt, c.W, c.H);
            auto dD = rt.upload(D, "D");
            auto dP = rt.upload(P, "P");
            auto grad = rt.alloc<float>(n, "v_depth");
            Buffer<uint8_t> dm;
            if (c.masked) dm = rt.upload(mask, "mask");
            const Buffer<uint8_t>* mp = c.masked ? &dm : nullptr;
            dl.compute_metric(dD, dP, mp, (float)weight, grad, false);
            const auto t = rt.read(dl.terms());
            CHECK(std::abs(t[0] - loss) <= 1e-5 * loss);
            CHECK(t[1] == 0.0f);
            CHECK(t[2] == 1.0f);
            CHECK(t[3] == (float)nv);
            const auto got = rt.read(grad);
            CHECK(compare(g, got).max_abs <= 1e-5 * max_abs(g));
            // Central differences of the device's own loss at a few valid pixels (the loss is quadratic in
            // D, so they are exact up to rounding; on small maps, where one pixel moves the float mean).
            std::mt19937 rng(7);
            int checked = 0;
            const int fd_points = n <= 2000 ? 6 : 0;
            for (int k = 0; k < 40 && checked < fd_points; ++k) {
                const size_t i = rng() % n;
                if (!(mask.empty() || mask[i])) continue;
                const float h = 0.1f;
                auto at = [&](float v) {
                    auto Dh = D;
                    Dh[i] = v;
                    rt.write(dD, Dh);
                    dl.compute_metric(dD, dP, mp, (float)weight, grad, false);
                    return (double)rt.read(dl.terms())[0];
                };
                const double fd = weight * (at(D[i] + h) - at(D[i] - h)) / (2.0 * h);
                CHECK(std::abs(fd - got[i]) <= 2e-3 * max_abs(g) + 1e-7);
                ++checked;
            }
            CHECK(checked == fd_points);
            // Accumulate adds; invalid pixels get exactly 0 added.
            rt.write(dD, D);
            const auto pre = random_floats(n, 5, -1, 1);
            rt.write(grad, pre);
            dl.compute_metric(dD, dP, mp, (float)weight, grad, true);
            const auto acc = rt.read(grad);
            std::vector<double> want(n);
            for (size_t i = 0; i < n; ++i) want[i] = (double)pre[i] + g[i];
            CHECK(compare(want, acc).max_abs <= 1e-5);
            if (c.masked)
                for (size_t i = 0; i < n; ++i)
                    if (!mask[i]) CHECK(acc[i] == pre[i]);
        }
    });
}

TEST_CASE("loss: depth loss edge cases (ties at the median, empty mask, constant depth)") {
    for_each_device([&](Runtime& rt) {
        const int W = 9, H = 7;
        const size_t n = (size_t)W * H;
        DepthLoss dl(rt, W, H);
        auto dD = rt.alloc<float>(n, "D");
        auto dPn = rt.alloc<float>(n, "Pn");
        auto grad = rt.alloc<float>(n, "v_depth");
        const auto Pn = to_d(random_floats(n, 8, -1, 1));
        rt.write(dPn, to_f(Pn));
        {  // ties: values on a coarse grid, several equal to the median
            std::vector<float> D(n);
            std::mt19937 rng(4);
            for (auto& v : D) v = 1.0f + 0.25f * (float)(rng() % 5);
            const auto r = ref::depth_loss(to_d(D), Pn, {}, 1.0);
            dl.compute(dD = rt.upload(D, "D"), dPn, nullptr, 1.0f, grad);
            const auto t = rt.read(dl.terms());
            CHECK(t[1] == (float)r.median);
            CHECK(std::abs(t[0] - r.loss) <= 1e-5 * r.loss);
            CHECK(compare(r.grad, rt.read(grad)).rel_l2 <= 1e-5);
        }
        {  // nothing valid: zero terms and gradient
            std::vector<uint8_t> none(n, 0);
            auto dm = rt.upload(none, "mask");
            rt.write(dD, random_floats(n, 2, 0.5, 2));
            dl.compute(dD, dPn, &dm, 1.0f, grad);
            for (float v : rt.read(dl.terms())) CHECK(v == 0.0f);
            for (float v : rt.read(grad)) CHECK(v == 0.0f);
            auto xn = rt.alloc<float>(n, "Xn");
            dl.normalize(dD, &dm, xn);
            for (float v : rt.read(xn)) CHECK(v == 0.0f);
            CHECK(rt.read(dl.normalize_info())[2] == 0.0f);
        }
        {  // constant depth: the scale is clamped, everything finite and as the reference says
            rt.fill(dD, 1.25f);
            const auto r = ref::depth_loss(std::vector<double>(n, 1.25), Pn, {}, 1.0);
            dl.compute(dD, dPn, nullptr, 1.0f, grad);
            const auto t = rt.read(dl.terms());
            CHECK(std::abs(t[0] - r.loss) <= 1e-5 * r.loss);
            CHECK(t[2] == doctest::Approx(ref::kDepthScaleEps).epsilon(1e-6));
            CHECK(compare(r.grad, rt.read(grad)).rel_l2 <= 1e-5);
        }
        auto small = rt.alloc<float>(10, "small");
        CHECK_THROWS_AS(dl.compute(small, dPn, nullptr, 1.0f, grad), LaunchError);
        auto small_mask = rt.alloc<uint8_t>(10, "small_mask");
        CHECK_THROWS_AS(dl.compute(dD, dPn, &small_mask, 1.0f, grad), LaunchError);
    });
}

// ---------------------------------------------------------------------------------------------------
// Adam and the learning-rate schedule

TEST_CASE("loss: Adam steps match the reference on every device") {
    const size_t n = 1000;  // not a multiple of the work-group
    const AdamParams prm;
    CHECK(prm.beta1 == 0.9f);
    CHECK(prm.beta2 == 0.999f);
    CHECK(prm.eps == 1e-15f);
    for_each_device([&](Runtime& rt) {
        auto p0 = random_floats(n, 1, -1, 1);
        std::vector<double> p = to_d(p0), m(n, 0.0), v(n, 0.0);
        auto dp = rt.upload(p0, "p");
        auto dg = rt.alloc<float>(n, "g");
        auto dm = rt.alloc<float>(n, "m");
        auto dv = rt.alloc<float>(n, "v");
        rt.fill(dm, 0.0f);
        rt.fill(dv, 0.0f);
        Adam adam(rt);
        for (int t = 1; t <= 6; ++t) {
            auto g = random_floats(n, 100 + t, -2, 2);
            for (size_t i = 0; i < n; i += 7) g[i] = 0.0f;  // some zero gradients
            for (size_t i = 3; i < n; i += 11) g[i] *= 1e-6f;  // and tiny ones
            const float lr = (float)exponential_lr(1e-2, 1e-4, t, 6);
            rt.write(dg, g);
            // the reference takes the float parameters the device gets (1 - 0.999f differs from 0.001 by 1e-5)
            ref::adam_step(p, to_d(g), m, v, (double)lr, t, (double)prm.beta1, (double)prm.beta2, (double)prm.eps);
            if (t % 2) adam.step(dp, dg, dm, dv, n, lr, t);
            else adam_step(rt, dp, dg, dm, dv, n, lr, t);
        }
        const auto ep = compare(p, rt.read(dp)), em = compare(m, rt.read(dm)), ev = compare(v, rt.read(dv));
        MESSAGE("after 6 steps: p max abs " << ep.max_abs << ", m rel l2 " << em.rel_l2 << ", v rel l2 " << ev.rel_l2);
        CHECK(ep.max_abs <= 1e-6);
        CHECK(em.rel_l2 <= 1e-6);
        CHECK(ev.rel_l2 <= 1e-6);
        CHECK_THROWS_AS(adam.step(dp, dg, dm, dv, n, 1e-3f, 0), InputError);
        CHECK_THROWS_AS(adam.step(dp, dg, dm, dv, n + 1, 1e-3f, 1), LaunchError);
        CHECK_NOTHROW(adam.step(dp, dg, dm, dv, 0, 1e-3f, 1));
    });
}

TEST_CASE("loss: exponential_lr interpolates log-linearly") {
    CHECK(exponential_lr(6e-5, 1.6e-6, 0, 20000) == doctest::Approx(6e-5).epsilon(1e-14));
    CHECK(exponential_lr(6e-5, 1.6e-6, 20000, 20000) == doctest::Approx(1.6e-6).epsilon(1e-14));
    CHECK(exponential_lr(6e-5, 1.6e-6, 10000, 20000) == doctest::Approx(std::sqrt(6e-5 * 1.6e-6)).epsilon(1e-14));
    CHECK(exponential_lr(1e-3, 1e-5, 5000, 20000) == doctest::Approx(1e-3 * std::pow(1e-2, 0.25)).epsilon(1e-14));
    CHECK(exponential_lr(6e-5, 1.6e-6, 30000, 20000) == doctest::Approx(1.6e-6).epsilon(1e-14));  // clamped
    CHECK(exponential_lr(6e-5, 1.6e-6, -1, 20000) == 0.0);
    CHECK(exponential_lr(0.0, 0.0, 10, 100) == 0.0);
    CHECK(exponential_lr(2e-3, 2e-3, 77, 100) == doctest::Approx(2e-3).epsilon(1e-14));
    CHECK(exponential_lr(1e-3, 1e-5, 5, 0) == 1e-5);
    double prev = 1;
    for (long s = 0; s <= 100; ++s) {
        const double lr = exponential_lr(1e-3, 1e-5, s, 100);
        CHECK(lr < prev);
        prev = lr;
    }
    CHECK_THROWS_AS(exponential_lr(1e-3, 0.0, 1, 10), InputError);
}

// ---------------------------------------------------------------------------------------------------
// Read-back

TEST_CASE("loss: LossSums reads every scalar buffer in one read, also asynchronously") {
    for_each_device([&](Runtime& rt) {
        auto p = image_pair(24, 16, 2);
        ImageLoss il(rt, 24, 16);
        DepthLoss dl(rt, 24, 16);
        auto x = rt.upload(to_f(p.x), "x");
        auto y = rt.upload(to_f(p.y), "y");
        auto gx = rt.alloc<float>(p.x.size(), "v_x");
        auto D = rt.upload(random_floats(24 * 16, 3, 0.5, 2), "D");
        auto P = rt.upload(random_floats(24 * 16, 4, 0.5, 2), "P");
        auto Pn = rt.alloc<float>(24 * 16, "Pn");
        auto gd = rt.alloc<float>(24 * 16, "v_depth");
        dl.normalize(P, nullptr, Pn);
        LossSums sums(rt, 16);
        il.compute(x, y, 1.0f, gx);
        dl.compute(D, Pn, nullptr, 1.0f, gd);
        const size_t a = sums.gather(il.terms());
        const size_t b = sums.gather(dl.terms(), 1);  // the loss only
        CHECK(a == 0);
        CHECK(b == 3);
        CHECK(sums.pending() == 4);
        sums.start_read();
        // Work enqueued after the read does not disturb its values.
        const auto it = rt.read(il.terms());
        const float dloss = rt.read(dl.terms())[0];
        il.compute(y, x, 1.0f, gx);
        const auto got = sums.wait();
        REQUIRE(got.size() == 4);
        CHECK(got[0] == it[0]);
        CHECK(got[1] == it[1]);
        CHECK(got[2] == it[2]);
        CHECK(got[3] == dloss);
        CHECK(sums.wait().empty());
        sums.gather(dl.terms());
        CHECK(sums.read() == rt.read(dl.terms()));
        auto big = rt.alloc<float>(20, "big");
        CHECK_THROWS_AS(sums.gather(big), LaunchError);
    });
}

TEST_CASE("loss: the acceleration Gram matrix integrates the basis' second derivatives (finite differences)") {
    const int P = 3, L = 2, NB = P + 2 * L;
    const auto G = acceleration_gram(P, L);
    // Second derivatives of trajectory_basis by central differences, integrated by the midpoint rule.
    const int n = 2000;
    const double h = 1e-3;
    std::vector<double> ref((size_t)NB * NB, 0.0);
    for (int s = 0; s < n; ++s) {
        const double tau = (s + 0.5) / n;
        const auto bm = trajectory_basis(P, L, tau - h), b0 = trajectory_basis(P, L, tau), bp = trajectory_basis(P, L, tau + h);
        std::vector<double> d(NB);
        for (int j = 0; j < NB; ++j) d[j] = (bp[j] - 2 * b0[j] + bm[j]) / (h * h);
        for (int j = 0; j < NB; ++j)
            for (int k = 0; k < NB; ++k) ref[(size_t)j * NB + k] += d[j] * d[k] / n;
    }
    for (size_t k = 0; k < G.size(); ++k) {
        INFO("entry " << k);
        CHECK(G[k] == doctest::Approx(ref[k]).epsilon(1e-3).scale(1.0));
    }
    // Linear motion costs nothing; tau^2 costs 4 (its acceleration is 2 throughout).
    CHECK(G[0] == 0.0);
    CHECK(G[(size_t)1 * NB + 1] == doctest::Approx(4.0));
}

TEST_CASE("loss: the smoothness term and its gradient match a CPU reference on every device") {
    const int P = 2, L = 3, NB = P + 2 * L;
    const size_t N = 333;
    ModelConfig mc;
    mc.P = P, mc.L = L, mc.frames = 10;
    std::mt19937 rng(17);
    std::vector<float> coefs(N * NB * 3);
    for (auto& c : coefs) c = (float)(uni(rng) - 0.5) * 0.2f;
    const auto G = acceleration_gram(P, L);
    const float w = 0.7f;
    double e_ref = 0;
    std::vector<double> g_ref(coefs.size(), 0.0);
    for (size_t i = 0; i < N; ++i)
        for (int d = 0; d < 3; ++d)
            for (int j = 0; j < NB; ++j) {
                double gc = 0;
                for (int k = 0; k < NB; ++k) gc += (double)(float)G[(size_t)j * NB + k] * coefs[(i * NB + k) * 3 + d];
                e_ref += coefs[(i * NB + j) * 3 + d] * gc;
                g_ref[(i * NB + j) * 3 + d] += 2.0 * w / N * gc;
            }
    e_ref *= w / N;
    for_each_device([&](Runtime& rt) {
        SplatConfig sc;
        sc.P = P, sc.L = L;
        GaussianBuffers params = GaussianBuffers::allocate(rt, sc, N, "p");
        rt.write(params.pos_coefs, coefs);
        SmoothTerm term(rt, mc);
        term.compute(params, N, w);
        CHECK(rt.read(term.energy())[0] == doctest::Approx(e_ref).epsilon(1e-4));
        const auto got = rt.read(term.gradient(), N * NB * 3);
        double worst = 0;
        for (size_t k = 0; k < got.size(); ++k) worst = std::max(worst, std::abs(got[k] - g_ref[k]));
        CHECK(worst < 1e-5);
    });
}

TEST_CASE("loss: the occlusion-order hinge matches its reference on every device, and the reference its finite differences") {
    // 40x30, 3 frames; frame 1 holds 300 pairs on distinct pixels, frame 0 none, frame 2 five. Depths at
    // least 0.01 from every hinge's kink, so central differences with step 1e-4 see no kink.
    const int W = 40, H = 30, T = 3;
    std::mt19937 rng(23);
    std::vector<int> perm(W * H);
    std::iota(perm.begin(), perm.end(), 0);
    std::shuffle(perm.begin(), perm.end(), rng);
    Scene s;
    s.width = W, s.height = H, s.frames = T;
    std::vector<int> frame1;  // x, y behind, x, y in front
    for (int i = 0; i < 305; ++i) {
        const int t = i < 300 ? 1 : 2, b = perm[2 * i], f = perm[2 * i + 1];
        s.order_pairs.insert(s.order_pairs.end(), {(float)t, (float)(b % W), (float)(b / W), (float)(f % W), (float)(f / W)});
        if (t == 1) frame1.insert(frame1.end(), {b % W, b / W, f % W, f / W});
    }
    const double margin = 0.03, w = 0.8;
    std::vector<double> D(W * H);
    for (auto& d : D) d = 0.5 + uni(rng);
    for (size_t i = 0; i < frame1.size() / 4; ++i) {  // move each front pixel off its kink
        const size_t b = (size_t)frame1[4 * i + 1] * W + frame1[4 * i], f = (size_t)frame1[4 * i + 3] * W + frame1[4 * i + 2];
        if (std::abs(D[f] - D[b] + margin) < 0.01) D[f] += 0.02;
    }
    std::vector<float> Df(D.begin(), D.end());
    for (size_t k = 0; k < D.size(); ++k) D[k] = Df[k];
    const auto ref = ref::order_loss(D, W, frame1, margin, w);
    int active = 0;
    for (double g : ref.grad) active += g > 0;
    MESSAGE("active hinges: " << active << " of 300, loss " << ref.loss);
    CHECK(active > 50);
    CHECK(active < 250);
    {  // the reference against central differences of its own loss
        double worst = 0;
        for (int k = 0; k < 60; ++k) {
            const size_t p = (size_t)perm[k];
            auto Dp = D, Dm = D;
            Dp[p] += 1e-4, Dm[p] -= 1e-4;
            const double fd = w * (ref::order_loss(Dp, W, frame1, margin).loss - ref::order_loss(Dm, W, frame1, margin).loss) / 2e-4;
            worst = std::max(worst, std::abs(fd - ref.grad[p]));
        }
        CHECK(worst < 1e-6);
    }
    for_each_device([&](Runtime& rt) {
        OrderLoss term(rt, s);
        CHECK(term.pairs() == 305);
        CHECK(!term.has(0));
        CHECK(term.has(1));
        CHECK(term.has(2));
        auto depth = rt.upload(Df, "depth");
        std::vector<float> before(W * H);
        for (auto& g : before) g = (float)(uni(rng) - 0.5);
        auto grad = rt.upload(before, "grad");
        term.compute(0, depth, (float)w, (float)margin, grad);  // no pairs: nothing
        CHECK(rt.read(grad) == before);
        term.compute(1, depth, (float)w, (float)margin, grad);
        const auto st = rt.read(term.stats());
        CHECK(st[0] == doctest::Approx(ref.loss).epsilon(1e-5));
        CHECK(st[1] == 300.f);
        const auto got = rt.read(grad);
        double worst = 0;
        for (size_t k = 0; k < got.size(); ++k) worst = std::max(worst, std::abs(got[k] - before[k] - ref.grad[k]));
        CHECK(worst < 1e-6);
    });
}
