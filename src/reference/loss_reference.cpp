// Plain double-precision CPU reference of the trainer's losses and Adam (see loss_reference.hpp).
// Owns: the formulas of docs/losses.md only; SSIM uses a direct (non-separable) 11x11 window sum.
#include "loss_reference.hpp"

#include <algorithm>
#include <cmath>
#include <stdexcept>

namespace vgr::ref {

std::vector<double> ssim_window() {
    std::vector<double> g(11);
    double s = 0;
    for (int i = 0; i < 11; ++i) s += g[i] = std::exp(-double((i - 5) * (i - 5)) / (2.0 * 1.5 * 1.5));
    for (auto& v : g) v /= s;
    return g;
}

ImageLossResult image_loss(const std::vector<double>& x, const std::vector<double>& y, int W, int H, double weight,
                           bool with_grad) {
    const size_t hw = (size_t)W * H, n = 3 * hw;
    if (x.size() != n || y.size() != n) throw std::invalid_argument("image_loss: sizes");
    const double C1 = 0.01 * 0.01, C2 = 0.03 * 0.03;
    const auto g1 = ssim_window();
    auto win = [&](int dy, int dx) { return g1[dy + 5] * g1[dx + 5]; };
    ImageLossResult r;
    std::vector<double> ca(n), cb(n), cc(n);  // dS/dmu_x, dS/dE[xx], dS/dE[xy] per pixel
    double ssim_sum = 0, l1 = 0, sq = 0;
    for (int c = 0; c < 3; ++c)
        for (int py = 0; py < H; ++py)
            for (int px = 0; px < W; ++px) {
                double mx = 0, my = 0, exx = 0, eyy = 0, exy = 0;
                for (int dy = -5; dy <= 5; ++dy)
                    for (int dx = -5; dx <= 5; ++dx) {
                        const int qy = py + dy, qx = px + dx;
                        if (qy < 0 || qy >= H || qx < 0 || qx >= W) continue;  // zero padding
                        const size_t q = (size_t)c * hw + (size_t)qy * W + qx;
                        const double w = win(dy, dx);
                        mx += w * x[q];
                        my += w * y[q];
                        exx += w * x[q] * x[q];
                        eyy += w * y[q] * y[q];
                        exy += w * x[q] * y[q];
                    }
                const double sxx = exx - mx * mx, syy = eyy - my * my, sxy = exy - mx * my;
                const double A1 = 2 * mx * my + C1, A2 = 2 * sxy + C2;
                const double B1 = mx * mx + my * my + C1, B2 = sxx + syy + C2;
                const double S = A1 * A2 / (B1 * B2);
                ssim_sum += S;
                const size_t p = (size_t)c * hw + (size_t)py * W + px;
                // Partial derivatives of S(mu_x, E[xx], E[xy]) with mu_y, E[yy] fixed.
                const double dA1 = 2 * my, dA2 = -2 * my, dB1 = 2 * mx, dB2 = -2 * mx;
                ca[p] = (dA1 * A2 + A1 * dA2) / (B1 * B2) - S * (dB1 / B1 + dB2 / B2);
                cb[p] = -S / B2;
                cc[p] = 2 * A1 / (B1 * B2);
                const double d = x[p] - y[p];
                l1 += std::abs(d);
                sq += d * d;
            }
    r.l1 = l1 / (double)n;
    r.ssim = ssim_sum / (double)n;
    r.mse = sq / (double)n;
    r.loss = 0.8 * r.l1 + 0.2 * (1.0 - r.ssim);
    if (!with_grad) return r;
    // dL/dx(q) = 0.8 sign(d_q) / n - 0.2 / n sum_p w(p - q) [ca(p) + 2 x(q) cb(p) + y(q) cc(p)].
    r.grad.assign(n, 0.0);
    for (int c = 0; c < 3; ++c)
        for (int qy = 0; qy < H; ++qy)
            for (int qx = 0; qx < W; ++qx) {
                const size_t q = (size_t)c * hw + (size_t)qy * W + qx;
                double sa = 0, sb = 0, sc = 0;
                for (int dy = -5; dy <= 5; ++dy)
                    for (int dx = -5; dx <= 5; ++dx) {
                        const int py = qy + dy, px = qx + dx;
                        if (py < 0 || py >= H || px < 0 || px >= W) continue;
                        const size_t p = (size_t)c * hw + (size_t)py * W + px;
                        const double w = win(-dy, -dx);
                        sa += w * ca[p];
                        sb += w * cb[p];
                        sc += w * cc[p];
                    }
                const double d = x[q] - y[q];
                const double sgn = d > 0 ? 1.0 : (d < 0 ? -1.0 : 0.0);
                r.grad[q] = weight * (0.8 * sgn - 0.2 * (sa + 2 * x[q] * sb + y[q] * sc)) / (double)n;
            }
    return r;
}

double mse(const std::vector<double>& a, const std::vector<double>& b) {
    if (a.size() != b.size() || a.empty()) throw std::invalid_argument("mse: sizes");
    double s = 0;
    for (size_t i = 0; i < a.size(); ++i) s += (a[i] - b[i]) * (a[i] - b[i]);
    return s / (double)a.size();
}

namespace {
bool valid_at(const std::vector<uint8_t>& mask, size_t i) { return mask.empty() || mask[i] != 0; }

struct Stats {
    double median = 0, scale = 0;
    int n = 0;
};

Stats stats(const std::vector<double>& X, const std::vector<uint8_t>& mask) {
    if (!mask.empty() && mask.size() != X.size()) throw std::invalid_argument("depth: mask size");
    std::vector<double> v;
    for (size_t i = 0; i < X.size(); ++i)
        if (valid_at(mask, i)) v.push_back(X[i]);
    Stats s;
    s.n = (int)v.size();
    if (v.empty()) return s;
    std::sort(v.begin(), v.end());
    s.median = v[(v.size() - 1) / 2];
    double a = 0;
    for (double x : v) a += std::abs(x - s.median);
    s.scale = std::max(a / (double)v.size(), kDepthScaleEps);
    return s;
}
}  // namespace

DepthNorm normalize_depth(const std::vector<double>& X, const std::vector<uint8_t>& mask) {
    const Stats s = stats(X, mask);
    DepthNorm r;
    r.median = s.median;
    r.scale = s.scale;
    r.n = s.n;
    r.xn.assign(X.size(), 0.0);
    if (s.n == 0) return r;
    for (size_t i = 0; i < X.size(); ++i)
        if (valid_at(mask, i)) r.xn[i] = (X[i] - s.median) / s.scale;
    return r;
}

DepthLossResult depth_loss(const std::vector<double>& D, const std::vector<double>& Pn,
                           const std::vector<uint8_t>& mask, double weight) {
    if (Pn.size() != D.size()) throw std::invalid_argument("depth_loss: sizes");
    const Stats st = stats(D, mask);
    DepthLossResult r;
    r.grad.assign(D.size(), 0.0);
    r.n = st.n;
    if (st.n == 0) return r;
    r.median = st.median;
    r.scale = st.scale;
    const double n = st.n, m = st.median, s = st.scale;
    const bool scale_clamped = s <= kDepthScaleEps;  // then s is a constant
    // L = (1/n) sum_j r_j^2, r_j = (D_j - m)/s - Pn_j, s = (1/n) sum_j |D_j - m|.
    double sum_r2 = 0, sum_rdn = 0, sum_r = 0, sum_sign = 0, ties = 0;
    for (size_t j = 0; j < D.size(); ++j) {
        if (!valid_at(mask, j)) continue;
        const double d = D[j] - m, dn = d / s, rj = dn - Pn[j];
        sum_r2 += rj * rj;
        sum_rdn += rj * dn;
        sum_r += rj;
        sum_sign += d > 0 ? 1 : (d < 0 ? -1 : 0);
        ties += D[j] == m ? 1 : 0;
    }
    r.loss = sum_r2 / n;
    // With m fixed: dL/dD_i = (2/n) [r_i / s - (sum_j r_j d_j / s^2) ds/dD_i], ds/dD_i = sign(d_i)/n.
    // Through m: dL/dm = (2/n) sum_j r_j (-1/s - (d_j/s^2) ds/dm), ds/dm = -(1/n) sum_j sign(d_j);
    // the pixel(s) equal to the median move it (split evenly over ties).
    const double dsdm = scale_clamped ? 0.0 : -sum_sign / n;
    const double dLdm = (2.0 / n) * (-sum_r / s - (sum_rdn / s) * dsdm);
    for (size_t i = 0; i < D.size(); ++i) {
        if (!valid_at(mask, i)) continue;
        const double d = D[i] - m, rj = d / s - Pn[i];
        const double sgn = scale_clamped ? 0.0 : (d > 0 ? 1 : (d < 0 ? -1 : 0));
        double g = (2.0 / n) * (rj / s - (sum_rdn / s) * sgn / n);
        if (D[i] == m) g += dLdm / ties;
        r.grad[i] = weight * g;
    }
    return r;
}

void adam_step(std::vector<double>& p, const std::vector<double>& g, std::vector<double>& m, std::vector<double>& v,
               double lr, int t, double b1, double b2, double eps) {
    if (t < 1) throw std::invalid_argument("adam_step: t must be >= 1");
    const double bc1 = 1 - std::pow(b1, t), bc2 = 1 - std::pow(b2, t);
    for (size_t i = 0; i < p.size(); ++i) {
        m[i] = b1 * m[i] + (1 - b1) * g[i];
        v[i] = b2 * v[i] + (1 - b2) * g[i] * g[i];
        p[i] -= lr * (m[i] / bc1) / (std::sqrt(v[i] / bc2) + eps);
    }
}

OrderLossResult order_loss(const std::vector<double>& D, int W, const std::vector<int>& pairs, double margin,
                           double weight) {
    OrderLossResult r;
    r.grad.assign(D.size(), 0.0);
    const size_t n = pairs.size() / 4;
    if (n == 0) return r;
    for (size_t i = 0; i < n; ++i) {
        const size_t behind = (size_t)pairs[4 * i + 1] * W + pairs[4 * i], front = (size_t)pairs[4 * i + 3] * W + pairs[4 * i + 2];
        const double h = D[front] - D[behind] + margin;
        if (h <= 0) continue;
        r.loss += h / n;
        r.grad[front] += weight / n;
        r.grad[behind] -= weight / n;
    }
    return r;
}

}  // namespace vgr::ref
