// Plain double-precision CPU reference of the splatting engine: project, render, vjp and dot.
// Owns: the math of docs/conventions.md, written independently of kernels/splat/ (clarity first, slow on
// purpose).
#include "splat_reference.hpp"

#include <Eigen/Dense>

#include <algorithm>
#include <cmath>
#include <stdexcept>
#include <string>

namespace vgr::ref {
namespace {

// The constants of docs/conventions.md, restated here on purpose (the reference does not share code with
// the kernels).
constexpr int kTile = 16;
constexpr double kBlur = 0.3;           // added to the diagonal of cov2d
constexpr double kNearZ = 0.01;         // culled when p.z <= kNearZ
constexpr double kMaxXY = 1.3;          // culled when |p.x| or |p.y| > kMaxXY
constexpr double kMinLambdaGap = 0.1;   // radius: sqrt(max(0.1, mid^2 - det))
constexpr double kMaxAlpha = 0.99;
constexpr double kMinAlpha = 1.0 / 255.0;
constexpr double kMinT = 1e-4;
constexpr double kPi = 3.14159265358979323846;

using Mat3 = Eigen::Matrix3d;
using Vec3 = Eigen::Vector3d;
using Vec4 = Eigen::Vector4d;

int tiles_along(int pixels) { return (pixels + kTile - 1) / kTile; }

Mat3 view_rotation(const Camera& cam) {
    Mat3 Rv;
    for (int r = 0; r < 3; ++r)
        for (int c = 0; c < 3; ++c) Rv(r, c) = cam.Rv[3 * r + c];
    return Rv;
}

// Rotation matrix of a unit quaternion (w, x, y, z).
Mat3 rotation_of(const Vec4& q) {
    const double w = q[0], x = q[1], y = q[2], z = q[3];
    Mat3 R;
    R << 1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y),
        2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x),
        2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y);
    return R;
}

// Gradient wrt the unit quaternion (w, x, y, z) of sum_ij gR(i,j) * R(q)(i,j).
Vec4 rotation_vjp(const Vec4& q, const Mat3& gR) {
    const double w = q[0], x = q[1], y = q[2], z = q[3];
    Vec4 g = Vec4::Zero();
    // Each line: d R(i,j) / d(w, x, y, z).
    auto add = [&](int i, int j, double dw, double dx, double dy, double dz) {
        g[0] += gR(i, j) * dw;
        g[1] += gR(i, j) * dx;
        g[2] += gR(i, j) * dy;
        g[3] += gR(i, j) * dz;
    };
    add(0, 0, 0, 0, -4 * y, -4 * z);
    add(0, 1, -2 * z, 2 * y, 2 * x, -2 * w);
    add(0, 2, 2 * y, 2 * z, 2 * w, 2 * x);
    add(1, 0, 2 * z, 2 * y, 2 * x, 2 * w);
    add(1, 1, 0, -4 * x, 0, -4 * z);
    add(1, 2, -2 * x, -2 * w, 2 * z, 2 * y);
    add(2, 0, -2 * y, 2 * z, -2 * w, 2 * x);
    add(2, 1, 2 * x, 2 * w, 2 * z, 2 * y);
    add(2, 2, 0, -4 * x, -4 * y, 0);
    return g;
}

double sigmoid(double x) { return 1.0 / (1.0 + std::exp(-x)); }

// Everything about one Gaussian at one time that project() and vjp() need.
struct Geometry {
    Vec3 mu;       // world position at tau
    Vec4 q;        // unnormalised quaternion at tau
    double qnorm;  // |q|
    Vec4 qn;       // q / |q|
    Mat3 R;        // rotation of qn
    Vec3 s;        // exp(log_scales)
    Mat3 VR;       // Rv * R
    Mat3 M;        // Rv * R * S, so Sigma = M M^T
    Vec3 p;        // camera-space point
    Mat3 Sigma;    // camera-space covariance
    double A, B, Cc;  // cov2d = [[A, B], [B, Cc]]
    double det;       // A Cc - B^2
};

Geometry evaluate(const Gaussians& g, const Camera& cam, const Mat3& Rv, const std::vector<double>& b, int i) {
    const int nb = g.nb();
    Geometry e;
    for (int k = 0; k < 3; ++k) {
        e.mu[k] = g.means[3 * i + k];
        for (int j = 0; j < nb; ++j) e.mu[k] += b[j] * g.pos_coefs[(i * nb + j) * 3 + k];
    }
    const int nr = g.nb_rot();
    for (int k = 0; k < 4; ++k) {
        e.q[k] = g.quats[4 * i + k];
        for (int j = 0; j < nr; ++j) e.q[k] += b[j] * g.rot_coefs[(i * nr + j) * 4 + k];
    }
    e.qnorm = e.q.norm();
    e.qn = e.q / e.qnorm;
    e.R = rotation_of(e.qn);
    for (int k = 0; k < 3; ++k) e.s[k] = std::exp(g.log_scales[3 * i + k]);
    e.VR = Rv * e.R;
    e.M = e.VR * e.s.asDiagonal();
    e.Sigma = e.M * e.M.transpose();
    e.p = Rv * e.mu + Vec3(cam.tv[0], cam.tv[1], cam.tv[2]);
    const double hw = 0.5 * cam.width, hh = 0.5 * cam.height;
    e.A = hw * hw * e.Sigma(0, 0) + kBlur;
    e.B = hw * hh * e.Sigma(0, 1);
    e.Cc = hh * hh * e.Sigma(1, 1) + kBlur;
    e.det = e.A * e.Cc - e.B * e.B;
    return e;
}

void check_gaussians(const Gaussians& g) {
    const size_t n = static_cast<size_t>(g.n), nb = static_cast<size_t>(g.nb());
    auto need = [](const std::vector<double>& v, size_t size, const char* name) {
        if (v.size() != size)
            throw std::invalid_argument(std::string("vgr::ref: Gaussians.") + name + " has size " +
                                        std::to_string(v.size()) + ", expected " + std::to_string(size));
    };
    need(g.means, 3 * n, "means");
    need(g.quats, 4 * n, "quats");
    need(g.log_scales, 3 * n, "log_scales");
    need(g.opacity_logits, n, "opacity_logits");
    need(g.colors, 3 * n, "colors");
    need(g.pos_coefs, n * nb * 3, "pos_coefs");
    need(g.rot_coefs, n * static_cast<size_t>(g.nb_rot()) * 4, "rot_coefs");
    need(g.extras, n * static_cast<size_t>(g.C), "extras");
}

// One Gaussian that a pixel actually composited.
struct Hit {
    int g;           // Gaussian index
    double dx, dy;   // px - u, py - v
    double G;        // exp(-sigma)
    double alpha;    // min(0.99, opacity * G)
    bool clamped;    // opacity * G > 0.99
    double T;        // transmittance before this Gaussian
};

// Walks one pixel's tile list exactly as the compositing pseudo-code does. Returns n_contrib; fills the
// composited Gaussians in order and the final transmittance.
int walk_pixel(const Projected& pr, const std::vector<int>& list, int px, int py, std::vector<Hit>& hits,
               double& T_final) {
    hits.clear();
    double T = 1.0;
    int walked = static_cast<int>(list.size());
    for (size_t k = 0; k < list.size(); ++k) {
        const int gi = list[k];
        const double dx = px - pr.uv[2 * gi], dy = py - pr.uv[2 * gi + 1];
        const double a = pr.conic[3 * gi], b = pr.conic[3 * gi + 1], c = pr.conic[3 * gi + 2];
        const double sigma = 0.5 * (a * dx * dx + c * dy * dy) + b * dx * dy;
        if (sigma < 0) continue;
        const double G = std::exp(-sigma);
        const double raw = pr.opacity[gi] * G;
        const double alpha = std::min(kMaxAlpha, raw);
        if (alpha < kMinAlpha) continue;
        if (T * (1 - alpha) < kMinT) {
            walked = static_cast<int>(k);
            break;
        }
        hits.push_back(Hit{gi, dx, dy, G, alpha, raw > kMaxAlpha, T});
        T *= (1 - alpha);
    }
    T_final = T;
    return walked;
}

Image blank_image(int W, int H, int C) {
    Image im;
    im.width = W;
    im.height = H;
    im.C = C;
    const size_t hw = static_cast<size_t>(W) * H;
    im.color.assign(3 * hw, 0.0);
    im.depth.assign(hw, 0.0);
    im.alpha.assign(hw, 0.0);
    im.extras.assign(static_cast<size_t>(C) * hw, 0.0);
    return im;
}

}  // namespace

std::vector<double> trajectory_basis(double tau, int P, int L) {
    std::vector<double> b(P + 2 * L);
    for (int j = 0; j < P; ++j) b[j] = std::pow(tau, j + 1);
    for (int l = 1; l <= L; ++l) {
        b[P + 2 * (l - 1)] = std::cos(l * kPi * tau);
        b[P + 2 * (l - 1) + 1] = std::sin(l * kPi * tau);
    }
    return b;
}

Projected project(const Gaussians& g, const Camera& cam, double tau) {
    check_gaussians(g);
    const int n = g.n;
    const int tiles_x = tiles_along(cam.width), tiles_y = tiles_along(cam.height);
    const Mat3 Rv = view_rotation(cam);
    const std::vector<double> b = trajectory_basis(tau, g.P, g.L);

    Projected out;
    out.visible.assign(n, 0);
    out.uv.assign(2 * n, 0.0);
    out.depth.assign(n, 0.0);
    out.conic.assign(3 * n, 0.0);
    out.opacity.assign(n, 0.0);
    out.radius.assign(n, 0);
    out.tile_rect.assign(4 * n, 0);
    out.radius_real.assign(n, 0.0);
    out.tile_edges.assign(4 * n, 0.0);
    out.log_255o.assign(n, 0.0);

    for (int i = 0; i < n; ++i) {
        const Geometry e = evaluate(g, cam, Rv, b, i);
        const double u = (e.p[0] + 1) * cam.width / 2 - 0.5;
        const double v = (e.p[1] + 1) * cam.height / 2 - 0.5;
        out.uv[2 * i] = u;
        out.uv[2 * i + 1] = v;
        out.depth[i] = e.p[2];
        out.opacity[i] = sigmoid(g.opacity_logits[i]);

        // The real-valued quantities are filled whenever they are defined (also for culled Gaussians, so
        // that scene generators can keep culled ones away from the boundaries too); radius and tile_rect
        // stay 0 for culled Gaussians.
        int r = 0;
        const double t = std::log(255.0 * out.opacity[i]);
        out.log_255o[i] = t;
        if (e.det > 0) {
            out.conic[3 * i] = e.Cc / e.det;
            out.conic[3 * i + 1] = -e.B / e.det;
            out.conic[3 * i + 2] = e.A / e.det;
            const double mid = 0.5 * (e.A + e.Cc);
            const double lambda_max = mid + std::sqrt(std::max(kMinLambdaGap, mid * mid - e.det));
            out.radius_real[i] = 3 * std::sqrt(lambda_max);
            r = static_cast<int>(std::ceil(out.radius_real[i]));
            // The tiles reached by both the 3-sigma square and the box where alpha = o exp(-sigma) can reach
            // 1/255 (sigma <= t: half-sizes sqrt(2 t cov_xx), sqrt(2 t cov_yy), with project.cl's margins).
            double rx = r, ry = r;
            if (t > 0) {
                const double tm = t * 1.001 + 1e-3;
                rx = std::min(rx, std::sqrt(2 * tm * e.A) + 0.01);
                ry = std::min(ry, std::sqrt(2 * tm * e.Cc) + 0.01);
            }
            out.tile_edges[4 * i + 0] = (u - rx) / kTile;
            out.tile_edges[4 * i + 1] = (u + rx) / kTile;
            out.tile_edges[4 * i + 2] = (v - ry) / kTile;
            out.tile_edges[4 * i + 3] = (v + ry) / kTile;
        }
        const bool culled = e.p[2] <= kNearZ || std::abs(e.p[0]) > kMaxXY || std::abs(e.p[1]) > kMaxXY ||
                            e.det <= 0 || t <= 0;
        if (culled) continue;
        auto clampi = [](int x, int lo, int hi) { return std::min(std::max(x, lo), hi); };
        const int x0 = clampi(static_cast<int>(std::floor(out.tile_edges[4 * i + 0])), 0, tiles_x);
        const int x1 = clampi(static_cast<int>(std::floor(out.tile_edges[4 * i + 1])) + 1, 0, tiles_x);
        const int y0 = clampi(static_cast<int>(std::floor(out.tile_edges[4 * i + 2])), 0, tiles_y);
        const int y1 = clampi(static_cast<int>(std::floor(out.tile_edges[4 * i + 3])) + 1, 0, tiles_y);
        if (x1 <= x0 || y1 <= y0) continue;
        out.visible[i] = 1;
        out.radius[i] = r;
        out.tile_rect[4 * i + 0] = x0;
        out.tile_rect[4 * i + 1] = y0;
        out.tile_rect[4 * i + 2] = x1;
        out.tile_rect[4 * i + 3] = y1;
    }
    return out;
}

double tile_reach_gap(const Projected& pr, int i, int tx, int ty) {
    const double a = pr.conic[3 * i], b = pr.conic[3 * i + 1], c = pr.conic[3 * i + 2];
    const double ax = tx * kTile - pr.uv[2 * i], bx = ax + (kTile - 1);
    const double ay = ty * kTile - pr.uv[2 * i + 1], by = ay + (kTile - 1);
    const double reach = pr.log_255o[i] * 1.001 + 1e-3;
    if (ax <= 0 && bx >= 0 && ay <= 0 && by >= 0) return -reach;
    // Along an edge with the other coordinate fixed at f: 0.5 p d^2 + b f d + 0.5 q f^2, least at -b f / p.
    auto edge = [&](double p, double q, double f, double lo, double hi) {
        const double d = std::min(std::max(-b * f / p, lo), hi);
        return 0.5 * p * d * d + b * f * d + 0.5 * q * f * f;
    };
    const double m = std::min(std::min(edge(a, c, ay, ax, bx), edge(a, c, by, ax, bx)),
                              std::min(edge(c, a, ax, ay, by), edge(c, a, bx, ay, by)));
    return m - reach;
}

Forward render(const Gaussians& g, const Camera& cam, double tau) {
    Forward fw;
    fw.proj = project(g, cam, tau);
    const Projected& pr = fw.proj;
    const int W = cam.width, H = cam.height, C = g.C;
    const int tiles_x = tiles_along(W), tiles_y = tiles_along(H);

    // Visible Gaussians by (depth, index), each appended to the tiles of its rectangle it reaches.
    std::vector<int> order;
    for (int i = 0; i < g.n; ++i)
        if (pr.visible[i]) order.push_back(i);
    std::stable_sort(order.begin(), order.end(), [&](int a, int b) { return pr.depth[a] < pr.depth[b]; });
    fw.tile_lists.assign(static_cast<size_t>(tiles_x) * tiles_y, {});
    for (int i : order) {
        const int* rect = &pr.tile_rect[4 * i];
        const bool one = (rect[2] - rect[0]) * (rect[3] - rect[1]) == 1;  // kept untested (project.cl)
        for (int ty = rect[1]; ty < rect[3]; ++ty)
            for (int tx = rect[0]; tx < rect[2]; ++tx)
                if (one || tile_reach_gap(pr, i, tx, ty) <= 0) fw.tile_lists[ty * tiles_x + tx].push_back(i);
    }

    fw.image = blank_image(W, H, C);
    fw.n_contrib.assign(static_cast<size_t>(W) * H, 0);
    Image& im = fw.image;
    const size_t plane = static_cast<size_t>(W) * H;
    std::vector<Hit> hits;
    for (int py = 0; py < H; ++py) {
        for (int px = 0; px < W; ++px) {
            const std::vector<int>& list = fw.tile_lists[(py / kTile) * tiles_x + px / kTile];
            double T = 1.0;
            const size_t pix = static_cast<size_t>(py) * W + px;
            fw.n_contrib[pix] = walk_pixel(pr, list, px, py, hits, T);
            double col[3] = {0, 0, 0}, dep = 0;
            std::vector<double> ext(C, 0.0);
            for (const Hit& h : hits) {
                const double w = h.alpha * h.T;
                for (int k = 0; k < 3; ++k) col[k] += w * g.colors[3 * h.g + k];
                dep += w * pr.depth[h.g];
                for (int k = 0; k < C; ++k) ext[k] += w * g.extras[static_cast<size_t>(h.g) * C + k];
            }
            for (int k = 0; k < 3; ++k) im.color[k * plane + pix] = col[k] + T * cam.bg[k];
            im.depth[pix] = dep + T * cam.bg_depth;
            im.alpha[pix] = 1 - T;
            for (int k = 0; k < C; ++k) im.extras[k * plane + pix] = ext[k];
        }
    }
    return fw;
}

Grads vjp(const Gaussians& g, const Camera& cam, double tau, const Upstream& up, bool depth_detached, int att_first,
          int att_count) {
    const Forward fw = render(g, cam, tau);
    const Projected& pr = fw.proj;
    const int n = g.n, nb = g.nb(), W = cam.width, H = cam.height, C = g.C;
    const int tiles_x = tiles_along(W);
    const size_t plane = static_cast<size_t>(W) * H;
    if (up.color.size() != 3 * plane || up.depth.size() != plane || up.alpha.size() != plane ||
        up.extras.size() != static_cast<size_t>(C) * plane)
        throw std::invalid_argument("vgr::ref::vjp: upstream maps do not match the camera and C");

    // Gradients wrt the per-Gaussian 2D quantities, accumulated over pixels.
    std::vector<double> v_uv(2 * n, 0.0), v_conic(3 * n, 0.0), v_opacity(n, 0.0), v_depth(n, 0.0);
    Grads out;
    out.colors.assign(3 * n, 0.0);
    out.extras.assign(static_cast<size_t>(n) * C, 0.0);

    std::vector<Hit> hits;
    for (int py = 0; py < H; ++py) {
        for (int px = 0; px < W; ++px) {
            const size_t pix = static_cast<size_t>(py) * W + px;
            const std::vector<int>& list = fw.tile_lists[(py / kTile) * tiles_x + px / kTile];
            double T_final = 1.0;
            walk_pixel(pr, list, px, py, hits, T_final);
            const double upC[3] = {up.color[pix], up.color[plane + pix], up.color[2 * plane + pix]};
            const double upD = up.depth[pix], upA = up.alpha[pix];

            // L_pixel = sum_i alpha_i T_i f_i + T_final f_bg + (extras, opacity detached), with
            // f_i = upC . color_i + upD depth_i (+ upE . extras_i over the attached channels) and
            // f_bg = upC . bg + upD bg_depth - upA (alpha_out = 1 - T; the extras' background is 0).
            // With depth detached the depth map's weights are constants: upD enters only through v_depth.
            const double upDw = depth_detached ? 0.0 : upD;
            const double f_bg = upC[0] * cam.bg[0] + upC[1] * cam.bg[1] + upC[2] * cam.bg[2] +
                                upDw * cam.bg_depth - upA;
            // Suffix sum of everything behind Gaussian i: sum_{j>i} w_j f_j + T_final f_bg. All of it is
            // proportional to (1 - alpha_i), hence its derivative wrt alpha_i is -suffix / (1 - alpha_i).
            double suffix = T_final * f_bg;
            for (int k = static_cast<int>(hits.size()) - 1; k >= 0; --k) {
                const Hit& h = hits[k];
                const int gi = h.g;
                const double w = h.alpha * h.T;
                for (int c = 0; c < 3; ++c) out.colors[3 * gi + c] += w * upC[c];
                v_depth[gi] += w * upD;
                for (int c = 0; c < C; ++c) out.extras[static_cast<size_t>(gi) * C + c] += w * up.extras[c * plane + pix];

                double f = upC[0] * g.colors[3 * gi] + upC[1] * g.colors[3 * gi + 1] +
                           upC[2] * g.colors[3 * gi + 2] + upDw * pr.depth[gi];
                for (int c = att_first; c < att_first + att_count; ++c)
                    f += up.extras[c * plane + pix] * g.extras[static_cast<size_t>(gi) * C + c];
                const double dL_dalpha = h.T * f - suffix / (1 - h.alpha);
                suffix += w * f;

                if (h.clamped) continue;  // alpha = 0.99: no derivative wrt opacity or sigma
                v_opacity[gi] += dL_dalpha * h.G;
                const double dL_dsigma = -dL_dalpha * h.alpha;
                const double a = pr.conic[3 * gi], b = pr.conic[3 * gi + 1], c = pr.conic[3 * gi + 2];
                v_conic[3 * gi + 0] += dL_dsigma * 0.5 * h.dx * h.dx;
                v_conic[3 * gi + 1] += dL_dsigma * h.dx * h.dy;
                v_conic[3 * gi + 2] += dL_dsigma * 0.5 * h.dy * h.dy;
                // dx = px - u, so d sigma / du = -(a dx + b dy), d sigma / dv = -(b dx + c dy).
                v_uv[2 * gi] += dL_dsigma * -(a * h.dx + b * h.dy);
                v_uv[2 * gi + 1] += dL_dsigma * -(b * h.dx + c * h.dy);
            }
        }
    }

    // Chain the 2D gradients back to the parameters, Gaussian by Gaussian.
    out.means.assign(3 * n, 0.0);
    out.quats.assign(4 * n, 0.0);
    out.log_scales.assign(3 * n, 0.0);
    out.opacity_logits.assign(n, 0.0);
    out.pos_coefs.assign(static_cast<size_t>(n) * nb * 3, 0.0);
    out.rot_coefs.assign(static_cast<size_t>(n) * g.nb_rot() * 4, 0.0);
    out.grad2d_norm.assign(n, 0.0);
    const Mat3 Rv = view_rotation(cam);
    const std::vector<double> basis = trajectory_basis(tau, g.P, g.L);
    const double hw = 0.5 * W, hh = 0.5 * H;
    for (int i = 0; i < n; ++i) {
        if (!pr.visible[i]) continue;  // culled: in no tile list, so every gradient stays zero
        const Geometry e = evaluate(g, cam, Rv, basis, i);

        // Opacity.
        const double o = pr.opacity[i];
        out.opacity_logits[i] = v_opacity[i] * o * (1 - o);

        // Position: u = (p.x + 1) W/2 - 0.5, v = (p.y + 1) H/2 - 0.5, depth = p.z, p = Rv mu + tv.
        const Vec3 v_p(v_uv[2 * i] * hw, v_uv[2 * i + 1] * hh, v_depth[i]);
        out.grad2d_norm[i] = std::hypot(v_p[0], v_p[1]);
        const Vec3 v_mu = Rv.transpose() * v_p;
        for (int k = 0; k < 3; ++k) {
            out.means[3 * i + k] = v_mu[k];
            for (int j = 0; j < nb; ++j) out.pos_coefs[(static_cast<size_t>(i) * nb + j) * 3 + k] = basis[j] * v_mu[k];
        }

        // Conic (a, b, c) = (Cc, -B, A) / det, with the three independent entries A, B, Cc of cov2d
        // (B appears once here: no double counting of the symmetric off-diagonal).
        const double ga = v_conic[3 * i], gb = v_conic[3 * i + 1], gc = v_conic[3 * i + 2];
        const double A = e.A, B = e.B, Cc = e.Cc, d2 = e.det * e.det;
        const double gA = ga * (-Cc * Cc / d2) + gb * (B * Cc / d2) + gc * (-B * B / d2);
        const double gB = ga * (2 * B * Cc / d2) + gb * (-(A * Cc + B * B) / d2) + gc * (2 * A * B / d2);
        const double gCc = ga * (-B * B / d2) + gb * (A * B / d2) + gc * (-A * A / d2);

        // cov2d from Sigma: A = hw^2 S00 + 0.3, B = hw hh S01, Cc = hh^2 S11 + 0.3.
        const double gS00 = hw * hw * gA, gS01 = hw * hh * gB, gS11 = hh * hh * gCc;

        // Sigma = M M^T: S00 = sum_k M0k^2, S01 = sum_k M0k M1k, S11 = sum_k M1k^2 (row 2 unused).
        Mat3 gM = Mat3::Zero();
        for (int k = 0; k < 3; ++k) {
            gM(0, k) = 2 * gS00 * e.M(0, k) + gS01 * e.M(1, k);
            gM(1, k) = 2 * gS11 * e.M(1, k) + gS01 * e.M(0, k);
        }
        // M = (Rv R) diag(s).
        Mat3 gVR;
        for (int k = 0; k < 3; ++k) {
            double gs = 0;
            for (int r = 0; r < 3; ++r) {
                gs += gM(r, k) * e.VR(r, k);
                gVR(r, k) = gM(r, k) * e.s[k];
            }
            out.log_scales[3 * i + k] = gs * e.s[k];  // s = exp(log_scale)
        }
        const Mat3 gR = Rv.transpose() * gVR;
        const Vec4 g_qn = rotation_vjp(e.qn, gR);
        // qn = q / |q|: dL/dq = (g_qn - qn (qn . g_qn)) / |q|.
        const Vec4 g_q = (g_qn - e.qn * e.qn.dot(g_qn)) / e.qnorm;
        for (int k = 0; k < 4; ++k) {
            out.quats[4 * i + k] = g_q[k];
            for (int j = 0; j < g.nb_rot(); ++j) out.rot_coefs[(static_cast<size_t>(i) * g.nb_rot() + j) * 4 + k] = basis[j] * g_q[k];
        }
    }
    return out;
}

double dot(const Image& up, const Image& img) {
    auto sum = [](const std::vector<double>& a, const std::vector<double>& b, const char* name) {
        if (a.size() != b.size()) throw std::invalid_argument(std::string("vgr::ref::dot: size mismatch in ") + name);
        double s = 0;
        for (size_t k = 0; k < a.size(); ++k) s += a[k] * b[k];
        return s;
    };
    return sum(up.color, img.color, "color") + sum(up.depth, img.depth, "depth") +
           sum(up.alpha, img.alpha, "alpha") + sum(up.extras, img.extras, "extras");
}

}  // namespace vgr::ref
