// Deterministic generator of hard random test scenes, and their float-vs-double boundary screening.
// Owns: random_scene() and boundary_cases() of random_scene.hpp.
#include "random_scene.hpp"

#include <algorithm>
#include <cmath>
#include <random>
#include <stdexcept>
#include <string>

namespace vgr::ref {
namespace {

constexpr double kPi = 3.14159265358979323846;

// Portable random numbers: only the raw std::mt19937 output (fixed by the standard) is used.
class Rng {
public:
    explicit Rng(uint32_t seed) : engine_(seed) {}
    // Uniform in [0, 1) with 53 random bits.
    double uniform() {
        const uint64_t a = engine_() >> 5;  // 27 bits
        const uint64_t b = engine_() >> 6;  // 26 bits
        return (static_cast<double>(a) * 67108864.0 + static_cast<double>(b)) / 9007199254740992.0;
    }
    double uniform(double lo, double hi) { return lo + (hi - lo) * uniform(); }
    double log_uniform(double lo, double hi) { return std::exp(uniform(std::log(lo), std::log(hi))); }
    double sign() { return uniform() < 0.5 ? -1.0 : 1.0; }
    int below(int n) { return std::min(n - 1, static_cast<int>(uniform() * n)); }
    double normal() {  // Box-Muller
        const double u1 = 1.0 - uniform();  // (0, 1]
        const double u2 = uniform();
        return std::sqrt(-2.0 * std::log(u1)) * std::cos(2.0 * kPi * u2);
    }

private:
    std::mt19937 engine_;
};

double to_float(double x) { return static_cast<double>(static_cast<float>(x)); }

enum class Kind { Regular, Tiny, Huge, Faint, Offscreen, Culled };

double dist_to_integer(double x) { return std::abs(x - std::round(x)); }

// Per-Gaussian decision boundaries (independent of the other Gaussians): the cull thresholds, the radius
// ceil, the tile-edge floors and which tiles of the rectangle it reaches.
bool near_own_boundary(const Projected& pr, int i, int W, int H) {
    const double x = (pr.uv[2 * i] + 0.5) * 2.0 / W - 1.0;
    const double y = (pr.uv[2 * i + 1] + 0.5) * 2.0 / H - 1.0;
    const double z = pr.depth[i];
    if (std::abs(z - 0.01) < 1e-3 || std::abs(std::abs(x) - 1.3) < 1e-3 || std::abs(std::abs(y) - 1.3) < 1e-3)
        return true;
    if (z <= 0.01 || std::abs(x) > 1.3 || std::abs(y) > 1.3) return false;  // robustly culled
    if (dist_to_integer(pr.radius_real[i]) < 1e-3) return true;
    if (std::abs(pr.log_255o[i]) < 1e-3) return true;  // alpha 1/255 reachable or not
    for (int k = 0; k < 4; ++k)
        if (dist_to_integer(pr.tile_edges[4 * i + k]) < 1e-3) return true;
    const int* r = &pr.tile_rect[4 * i];
    if ((r[2] - r[0]) * (r[3] - r[1]) > 1)  // which tiles of the rectangle the Gaussian reaches
        for (int ty = r[1]; ty < r[3]; ++ty)
            for (int tx = r[0]; tx < r[2]; ++tx)
                if (std::abs(tile_reach_gap(pr, i, tx, ty)) < 1e-3 * (1 + std::abs(pr.log_255o[i]))) return true;
    return false;
}

// What the per-pixel screening computes for Gaussian gi at pixel (px, py).
struct PixelTerm {
    double sigma;
    double raw;        // opacity * exp(-sigma), before the clamp
    double tol;        // margin on log(raw)
    bool near_alpha;   // log(raw) within tol of log(1/255) or log(0.99)
};

PixelTerm pixel_term(const Projected& pr, int gi, int px, int py, double margin_rel, double margin_px) {
    PixelTerm t;
    const double dx = px - pr.uv[2 * gi], dy = py - pr.uv[2 * gi + 1];
    const double a = pr.conic[3 * gi], b = pr.conic[3 * gi + 1], c = pr.conic[3 * gi + 2];
    t.sigma = 0.5 * (a * dx * dx + c * dy * dy) + b * dx * dy;
    t.raw = pr.opacity[gi] * std::exp(-t.sigma);
    const double grad = std::hypot(a * dx + b * dy, b * dx + c * dy);
    t.tol = margin_rel + margin_px * grad + 1e-6 * std::abs(t.sigma);
    const double log_raw = std::log(pr.opacity[gi]) - t.sigma;
    t.near_alpha = std::abs(log_raw - std::log(1.0 / 255.0)) < t.tol || std::abs(log_raw - std::log(0.99)) < t.tol;
    return t;
}

double margin_px_of(const SceneSpec& spec, int W, int H) {
    return spec.margin_px > 0 ? spec.margin_px : 1e-6 * (W + H);
}

class Builder {
public:
    Builder(const SceneSpec& spec, const Camera& cam) : spec_(spec), cam_(cam), rng_(spec.seed) {
        const int n = spec.n;
        g_.n = n;
        g_.P = spec.P;
        g_.L = spec.L;
        g_.Lr = spec.Lr;
        g_.C = spec.C;
        const int nb = g_.nb();
        g_.means.assign(3 * n, 0.0);
        g_.quats.assign(4 * n, 0.0);
        g_.log_scales.assign(3 * n, 0.0);
        g_.opacity_logits.assign(n, 0.0);
        g_.colors.assign(3 * n, 0.0);
        g_.pos_coefs.assign(static_cast<size_t>(n) * nb * 3, 0.0);
        g_.rot_coefs.assign(static_cast<size_t>(n) * g_.nb_rot() * 4, 0.0);
        g_.extras.assign(static_cast<size_t>(n) * spec.C, 0.0);
        basis_ = trajectory_basis(spec.tau, spec.P, spec.L);

        // Depth slots: a random permutation of n log-spaced slots, wide enough that two slots are at least
        // ~1.5e-4 apart (relative) even after the +-0.2 slot jitter.
        depth_log_range_ = std::max(std::log(spec.depth_max / spec.depth_min), 2.5e-4 * n);
        slot_.resize(n);
        for (int i = 0; i < n; ++i) slot_[i] = i;
        for (int i = n - 1; i > 0; --i) std::swap(slot_[i], slot_[rng_.below(i + 1)]);

        kind_.resize(n);
        for (int i = 0; i < n; ++i) {
            double u = rng_.uniform();
            const double fr[5] = {spec.frac_tiny, spec.frac_huge, spec.frac_faint, spec.frac_offscreen,
                                  spec.frac_culled};
            const Kind kinds[5] = {Kind::Tiny, Kind::Huge, Kind::Faint, Kind::Offscreen, Kind::Culled};
            kind_[i] = Kind::Regular;
            for (int k = 0; k < 5; ++k) {
                if (u < fr[k]) {
                    kind_[i] = kinds[k];
                    break;
                }
                u -= fr[k];
            }
        }
        for (int i = 0; i < n; ++i) sample(i);
    }

    // (Re-)draws Gaussian i until it is clear, on its own, of the boundaries that do not depend on the
    // other Gaussians (cull thresholds, radius, tile edges, and its alpha contours at 1/255 and 0.99 over
    // the pixels of its tile rectangle). The whole-scene screening then only has depth ties and the
    // transmittance test left to catch, so it converges in a few rounds even with huge Gaussians.
    void sample(int i) {
        for (int attempt = 0; attempt < 1000; ++attempt) {
            draw(i);
            if (clear_on_its_own(i)) return;
        }
    }

    Gaussians& gaussians() { return g_; }

private:
    bool clear_on_its_own(int i) const {
        const int nb = g_.nb(), C = g_.C, W = cam_.width, H = cam_.height;
        Gaussians one;
        one.n = 1;
        one.P = g_.P;
        one.L = g_.L;
        one.Lr = g_.Lr;
        one.C = C;
        auto slice = [i](const std::vector<double>& v, size_t per) {
            return std::vector<double>(v.begin() + i * per, v.begin() + (i + 1) * per);
        };
        one.means = slice(g_.means, 3);
        one.quats = slice(g_.quats, 4);
        one.log_scales = slice(g_.log_scales, 3);
        one.opacity_logits = slice(g_.opacity_logits, 1);
        one.colors = slice(g_.colors, 3);
        one.pos_coefs = slice(g_.pos_coefs, static_cast<size_t>(nb) * 3);
        one.rot_coefs = slice(g_.rot_coefs, static_cast<size_t>(g_.nb_rot()) * 4);
        one.extras = slice(g_.extras, static_cast<size_t>(C));
        const Projected pr = project(one, cam_, spec_.tau);
        if (near_own_boundary(pr, 0, W, H)) return false;
        if (!spec_.screen_pixels || !pr.visible[0]) return true;
        const double margin_px = margin_px_of(spec_, W, H);
        const int* rect = &pr.tile_rect[0];
        for (int py = rect[1] * 16; py < std::min(H, rect[3] * 16); ++py)
            for (int px = rect[0] * 16; px < std::min(W, rect[2] * 16); ++px)
                if (pixel_term(pr, 0, px, py, spec_.margin_rel, margin_px).near_alpha) return false;
        return true;
    }

    // Draws every parameter of Gaussian i, keeping its kind and depth slot.
    void draw(int i) {
        const SceneSpec& s = spec_;
        const int nb = g_.nb();
        const Kind kind = kind_[i];

        // Camera-space position at spec.tau.
        double p[3];
        p[0] = rng_.uniform(-1, 1);
        p[1] = rng_.uniform(-1, 1);
        p[2] = s.depth_min * std::exp(depth_log_range_ * (slot_[i] + 0.5 + rng_.uniform(-0.2, 0.2)) / s.n);
        if (kind == Kind::Offscreen) {
            const int axis = rng_.below(2);
            p[axis] = rng_.sign() * rng_.uniform(0.97, 1.25);
            p[1 - axis] = rng_.uniform(-1.2, 1.2);
        } else if (kind == Kind::Culled) {
            const int how = rng_.below(3);
            if (how == 2) {
                p[2] = rng_.uniform(-0.5, 0.0);
            } else {
                p[how] = rng_.sign() * rng_.uniform(1.32, 1.6);
            }
        }

        // Small trajectory coefficients, then the world-space mean that puts the Gaussian at p at tau:
        // mu(tau) = Rv^T (p - tv), mean = mu(tau) - sum_j basis_j pos_coefs[j].
        double* pc = &g_.pos_coefs[static_cast<size_t>(i) * nb * 3];
        for (int k = 0; k < nb * 3; ++k) pc[k] = to_float(rng_.uniform(-s.pos_coef_max, s.pos_coef_max));
        double d[3] = {p[0] - cam_.tv[0], p[1] - cam_.tv[1], p[2] - cam_.tv[2]};
        for (int k = 0; k < 3; ++k) {
            double mu = 0;
            for (int r = 0; r < 3; ++r) mu += cam_.Rv[3 * r + k] * d[r];  // (Rv^T d)_k
            for (int j = 0; j < nb; ++j) mu -= basis_[j] * pc[3 * j + k];
            g_.means[3 * i + k] = to_float(mu);
        }

        // Random rotation with a non-unit norm, and small rotation coefficients.
        double q[4], qn = 0;
        do {
            qn = 0;
            for (int k = 0; k < 4; ++k) {
                q[k] = rng_.normal();
                qn += q[k] * q[k];
            }
        } while (qn < 1e-6);
        const double qscale = rng_.uniform(0.6, 1.6) / std::sqrt(qn);
        for (int k = 0; k < 4; ++k) g_.quats[4 * i + k] = to_float(q[k] * qscale);
        double* rc = &g_.rot_coefs[static_cast<size_t>(i) * g_.nb_rot() * 4];
        for (int k = 0; k < g_.nb_rot() * 4; ++k) rc[k] = to_float(rng_.uniform(-s.rot_coef_max, s.rot_coef_max));

        // Scales: a pixel is about 4 / (W + H) NDC units.
        const double ndc_per_px = 4.0 / (s.width + s.height);
        const double small_side = std::min(s.width, s.height);
        for (int k = 0; k < 3; ++k) {
            double std_px;
            if (kind == Kind::Tiny)
                std_px = rng_.log_uniform(5e-4, 2e-3);
            else if (kind == Kind::Huge)
                std_px = rng_.log_uniform(small_side / 6, small_side / 2.5);
            else
                std_px = rng_.log_uniform(s.min_std_px, s.max_std_px);
            g_.log_scales[3 * i + k] = to_float(std::log(std_px * ndc_per_px));
        }

        double opacity;
        if (kind == Kind::Faint)
            opacity = rng_.uniform(1.1, 2.5) / 255.0;
        else if (kind == Kind::Huge)
            opacity = rng_.uniform(0.03, 0.25);
        else
            opacity = rng_.uniform(s.min_opacity, s.max_opacity);
        g_.opacity_logits[i] = to_float(std::log(opacity / (1 - opacity)));

        for (int k = 0; k < 3; ++k) g_.colors[3 * i + k] = to_float(rng_.uniform(0, 1));
        for (int k = 0; k < s.C; ++k) g_.extras[static_cast<size_t>(i) * s.C + k] = to_float(rng_.uniform(-1, 1));
    }

    const SceneSpec& spec_;
    const Camera& cam_;
    Rng rng_;
    Gaussians g_;
    std::vector<double> basis_;
    std::vector<int> slot_;
    std::vector<Kind> kind_;
    double depth_log_range_ = 0;
};

Camera camera_for(const SceneSpec& spec, const Camera& cam) {
    if ((cam.width != 0 && cam.width != spec.width) || (cam.height != 0 && cam.height != spec.height))
        throw std::invalid_argument("vgr::ref::random_scene: camera size " + std::to_string(cam.width) + "x" +
                                    std::to_string(cam.height) + " differs from the spec's " +
                                    std::to_string(spec.width) + "x" + std::to_string(spec.height));
    Camera c = cam;
    c.width = spec.width;
    c.height = spec.height;
    return c;
}

}  // namespace

std::vector<int> boundary_cases(const Gaussians& g, const Camera& cam, double tau, const SceneSpec& spec) {
    const int n = g.n, W = cam.width, H = cam.height;
    std::vector<uint8_t> flag(n, 0);

    // Per Gaussian.
    const Projected pr = project(g, cam, tau);
    std::vector<int> candidates;  // not culled by the z / x / y tests
    for (int i = 0; i < n; ++i) {
        if (near_own_boundary(pr, i, W, H)) flag[i] = 1;
        const double x = (pr.uv[2 * i] + 0.5) * 2.0 / W - 1.0;
        const double y = (pr.uv[2 * i + 1] + 0.5) * 2.0 / H - 1.0;
        if (pr.depth[i] > 0.01 && std::abs(x) <= 1.3 && std::abs(y) <= 1.3) candidates.push_back(i);
    }
    // Depths: if any two are too close, two neighbours in depth order are.
    std::stable_sort(candidates.begin(), candidates.end(),
                     [&](int a, int b) { return pr.depth[a] < pr.depth[b]; });
    for (size_t k = 1; k < candidates.size(); ++k) {
        const int a = candidates[k - 1], b = candidates[k];
        if (pr.depth[b] - pr.depth[a] < 1e-4 * std::abs(pr.depth[b])) flag[std::max(a, b)] = 1;
    }

    // Per pixel: walk the lists like the compositing loop and flag the Gaussian of any near-tie.
    if (spec.screen_pixels) {
        const Forward fw = render(g, cam, tau);
        const double margin_px = margin_px_of(spec, W, H);
        const double log_min_T = std::log(1e-4);
        const int tiles_x = (W + 15) / 16;
        for (int py = 0; py < H; ++py) {
            for (int px = 0; px < W; ++px) {
                const std::vector<int>& list = fw.tile_lists[(py / 16) * tiles_x + px / 16];
                double T = 1.0;
                double log_T_err = 0;  // error bound on log T accumulated so far
                for (int gi : list) {
                    const PixelTerm t = pixel_term(pr, gi, px, py, spec.margin_rel, margin_px);
                    if (t.near_alpha) flag[gi] = 1;
                    if (t.sigma < 0) continue;
                    const double alpha = std::min(0.99, t.raw);
                    if (alpha < 1.0 / 255.0) continue;
                    const double alpha_tol = t.raw > 0.99 ? 0.0 : t.tol;  // relative error bound on alpha
                    const double next = T * (1 - alpha);
                    const double next_err = log_T_err + (3e-7 + alpha_tol * alpha) / (1 - alpha);
                    if (std::abs(std::log(next) - log_min_T) < next_err + spec.margin_rel) flag[gi] = 1;
                    if (next < 1e-4) break;
                    T = next;
                    log_T_err = next_err;
                }
            }
        }
    }

    std::vector<int> out;
    for (int i = 0; i < n; ++i)
        if (flag[i]) out.push_back(i);
    return out;
}

Gaussians random_scene(const SceneSpec& spec, const Camera& cam, SceneStats& stats) {
    if (spec.n < 0 || spec.width <= 0 || spec.height <= 0 || spec.P < 0 || spec.L < 0 || spec.C < 0)
        throw std::invalid_argument("vgr::ref::random_scene: bad SceneSpec");
    const Camera c = camera_for(spec, cam);
    Builder builder(spec, c);
    stats = SceneStats{};
    for (int round = 0; round < spec.max_rounds; ++round) {
        const std::vector<int> bad = boundary_cases(builder.gaussians(), c, spec.tau, spec);
        if (bad.empty()) return builder.gaussians();
        ++stats.rounds;
        stats.resampled += static_cast<int>(bad.size());
        for (int i : bad) builder.sample(i);
    }
    throw std::runtime_error("vgr::ref::random_scene: no boundary-free scene after " +
                             std::to_string(spec.max_rounds) + " re-sampling rounds (seed " +
                             std::to_string(spec.seed) + ")");
}

Gaussians random_scene(const SceneSpec& spec, const Camera& cam) {
    SceneStats stats;
    return random_scene(spec, cam, stats);
}

}  // namespace vgr::ref
