// Plain double-precision CPU reference of the trainer's kernels (see train_reference.hpp).
// Owns: the formulas of METHOD.md / docs/training.md only; the SVD is Eigen's, the KNN brute force.
#include "train_reference.hpp"

#include <algorithm>
#include <cmath>
#include <stdexcept>
#include <utility>

#include <Eigen/Dense>

namespace vgr::ref {

namespace {
double sgn(double x) { return x > 0 ? 1.0 : (x < 0 ? -1.0 : 0.0); }
}  // namespace

// ---------------------------------------------------------------------------------------------------
FlowResult flow_loss(const std::vector<double>& tracks, int npts, const std::vector<double>& extras, int C, int W,
                     int H, int t1, int t2, int T, double weight, const std::vector<double>* alpha,
                     double min_alpha) {
    const size_t hw = (size_t)W * H;
    if (C < 2 || extras.size() != (size_t)C * hw) throw std::invalid_argument("flow_loss: extras size");
    if (tracks.size() != (size_t)T * npts * 4) throw std::invalid_argument("flow_loss: tracks size");
    FlowResult r;
    r.resid.assign((size_t)npts, -1.0);
    r.grad.assign((size_t)C * hw, 0.0);
    std::vector<long> pix((size_t)npts, -1);
    std::vector<double> du((size_t)npts, 0), dv((size_t)npts, 0), al((size_t)npts, 1.0), valid;
    if (alpha && alpha->size() != hw) throw std::invalid_argument("flow_loss: alpha size");
    auto at = [&](int t, int n) { return &tracks[((size_t)t * npts + n) * 4]; };
    for (int n = 0; n < npts; ++n) {
        const double* a = at(t1, n);
        const double* b = at(t2, n);
        if (!(a[2] > 0.5 && b[2] > 0.5)) continue;
        const double px = std::nearbyint(a[0]), py = std::nearbyint(a[1]);  // round half to even
        if (px < 0 || py < 0 || px >= W || py >= H) continue;
        const long p = (long)py * W + (long)px;
        if (alpha) al[n] = (*alpha)[p];
        if (al[n] < min_alpha || al[n] <= 0) continue;
        pix[n] = p;
        du[n] = extras[p] / al[n] - b[0];
        dv[n] = extras[hw + p] / al[n] - b[1];
        r.resid[n] = 0.5 * (std::abs(du[n]) + std::abs(dv[n]));
        valid.push_back(r.resid[n]);
    }
    r.valid = (int)valid.size();
    if (valid.empty()) return r;
    std::sort(valid.begin(), valid.end());
    size_t k = (size_t)valid.size() * 98 / 100;  // floor(0.98 n), exact in integers
    if (k >= valid.size()) k = valid.size() - 1;
    r.threshold = valid[k];
    const double decay = std::exp(-2.0 * std::abs((double)(t2 - t1)) / T);
    double sum = 0;
    for (int n = 0; n < npts; ++n)
        if (r.resid[n] >= 0 && r.resid[n] <= r.threshold) {
            sum += at(t2, n)[3] * decay * r.resid[n];
            ++r.kept;
        }
    const double norm = 1.0 / ((double)r.kept * std::max(W, H));
    r.loss = sum * norm;
    for (int n = 0; n < npts; ++n)
        if (r.resid[n] >= 0 && r.resid[n] <= r.threshold) {
            const double g = weight * at(t2, n)[3] * decay * 0.5 * norm / al[n];
            r.grad[pix[n]] += g * sgn(du[n]);
            r.grad[hw + pix[n]] += g * sgn(dv[n]);
        }
    return r;
}

// ---------------------------------------------------------------------------------------------------
GaussMaskResult gauss_mask(const std::vector<double>& means, const std::vector<double>& coefs, int NB,
                           const std::vector<double>& basis, const std::vector<double>& attrs, int A, int K,
                           const std::vector<uint16_t>& dist, int W, int H, int t, int T, double range,
                           double weight) {
    const size_t n = means.size() / 3, hw = (size_t)W * H;
    if (coefs.size() != n * NB * 3) throw std::invalid_argument("gauss_mask: coefs size");
    if (attrs.size() != n * A || K > A || K < 1) throw std::invalid_argument("gauss_mask: attrs size");
    if (dist.size() != (size_t)K * T * hw) throw std::invalid_argument("gauss_mask: dist size");
    GaussMaskResult r;
    r.counted.assign(n, 0);
    r.grad_means.assign(n * 3, 0.0);
    r.grad_coefs.assign(n * NB * 3, 0.0);
    std::vector<std::array<double, 2>> g(n, {0.0, 0.0});
    double sum = 0;
    for (size_t i = 0; i < n; ++i) {
        int k = 0;
        for (int j = 1; j < K; ++j)
            if (attrs[i * A + j] > attrs[i * A + k]) k = j;
        if (!(attrs[i * A + k] > 0.5)) continue;
        double x = means[3 * i], y = means[3 * i + 1];
        for (int j = 0; j < NB; ++j) x += basis[j] * coefs[(i * NB + j) * 3], y += basis[j] * coefs[(i * NB + j) * 3 + 1];
        const double u = (x + 1) * 0.5 * W - 0.5, v = (y + 1) * 0.5 * H - 0.5;
        if (!(u >= 0 && v >= 0 && u <= W - 1 && v <= H - 1)) continue;
        const int x0 = std::min((int)u, std::max(W - 2, 0)), y0 = std::min((int)v, std::max(H - 2, 0));
        const int x1 = std::min(x0 + 1, W - 1), y1 = std::min(y0 + 1, H - 1);
        const uint16_t* f = &dist[((size_t)k * T + t) * hw];
        const uint16_t q[4] = {f[(size_t)y0 * W + x0], f[(size_t)y0 * W + x1], f[(size_t)y1 * W + x0], f[(size_t)y1 * W + x1]};
        if (q[0] >= 65534 || q[1] >= 65534 || q[2] >= 65534 || q[3] >= 65534) continue;
        const double d00 = q[0] / 32.0, d01 = q[1] / 32.0, d10 = q[2] / 32.0, d11 = q[3] / 32.0;
        const double ax = u - x0, ay = v - y0;
        const double d = (1 - ay) * ((1 - ax) * d00 + ax * d01) + ay * ((1 - ax) * d10 + ax * d11);
        const double e = std::exp(-d / range);
        sum += range * (1 - e);
        g[i] = {e * ((1 - ay) * (d01 - d00) + ay * (d11 - d10)), e * ((1 - ax) * (d10 - d00) + ax * (d11 - d01))};
        r.counted[i] = 1;
        ++r.count;
    }
    if (r.count == 0) return r;
    const double norm = 1.0 / ((double)r.count * std::max(W, H));
    r.loss = sum * norm;
    for (size_t i = 0; i < n; ++i) {
        if (!r.counted[i]) continue;
        const double gx = weight * norm * g[i][0] * 0.5 * W, gy = weight * norm * g[i][1] * 0.5 * H;
        r.grad_means[3 * i] = gx;
        r.grad_means[3 * i + 1] = gy;
        for (int j = 0; j < NB; ++j) {
            r.grad_coefs[(i * NB + j) * 3] = gx * basis[j];
            r.grad_coefs[(i * NB + j) * 3 + 1] = gy * basis[j];
        }
    }
    return r;
}

// ---------------------------------------------------------------------------------------------------
GaussFlowResult gauss_flow(const std::vector<double>& means, const std::vector<double>& coefs, int NB,
                           const std::vector<double>& basis1, const std::vector<double>& basis2,
                           const std::vector<double>& tracks, int npts, const std::vector<int>& cells, int cell,
                           int gx, int gy, const std::vector<double>& depth, const std::vector<double>& alpha,
                           double bg_depth, double min_alpha, double z_margin, double max_spread, int W, int H,
                           int t1, int t2, int T, double weight) {
    const size_t n = means.size() / 3;
    if (coefs.size() != n * NB * 3) throw std::invalid_argument("gauss_flow: coefs size");
    if (cells.size() != (size_t)gx * gy) throw std::invalid_argument("gauss_flow: cells size");
    GaussFlowResult r;
    r.w.assign(n, 0.0);
    r.grad_coefs.assign(n * NB * 3, 0.0);
    std::vector<std::array<double, 2>> e(n, {0.0, 0.0});
    auto pos = [&](size_t i, const std::vector<double>& b, int c) {
        double v = means[3 * i + c];
        for (int j = 0; j < NB; ++j) v += b[j] * coefs[(i * NB + j) * 3 + c];
        return v;
    };
    double sum = 0;
    for (size_t i = 0; i < n; ++i) {
        const double u1 = (pos(i, basis1, 0) + 1) * 0.5 * W - 0.5, v1 = (pos(i, basis1, 1) + 1) * 0.5 * H - 0.5;
        const double u2 = (pos(i, basis2, 0) + 1) * 0.5 * W - 0.5, v2 = (pos(i, basis2, 1) + 1) * 0.5 * H - 0.5;
        const double px = std::nearbyint(u1), py = std::nearbyint(v1);
        if (px < 0 || py < 0 || px >= W || py >= H) continue;
        const size_t pix = (size_t)py * W + (size_t)px;
        const double a = alpha[pix];
        const double d = a > 0 ? (depth[pix] - (1 - a) * bg_depth) / a : bg_depth;
        if (!(a >= min_alpha && pos(i, basis1, 2) <= d + z_margin)) continue;
        const double fx = (u1 + 0.5) / cell - 0.5, fy = (v1 + 0.5) / cell - 0.5;
        const int cx0 = (int)std::floor(fx), cy0 = (int)std::floor(fy);
        const double ax = fx - cx0, ay = fy - cy0;
        std::vector<std::array<double, 4>> got;  // dx, dy, b, conf
        double wsum = 0;
        for (int k = 0; k < 4; ++k) {
            const int cx = std::clamp(cx0 + (k & 1), 0, gx - 1), cy = std::clamp(cy0 + (k >> 1), 0, gy - 1);
            const double b = ((k & 1) ? ax : 1 - ax) * ((k >> 1) ? ay : 1 - ay);
            const int j = cells[(size_t)cy * gx + cx];
            if (j < 0 || b <= 0) continue;
            const double* q1 = &tracks[((size_t)t1 * npts + j) * 4];
            const double* q2 = &tracks[((size_t)t2 * npts + j) * 4];
            if (q1[2] <= 0.5 || q2[2] <= 0.5) continue;
            got.push_back({q2[0] - q1[0], q2[1] - q1[1], b, q2[3]});
            wsum += b;
        }
        if (got.empty() || wsum < 0.5) continue;
        double mx = 0, my = 0, c = 0;
        for (const auto& g : got) mx += g[2] * g[0], my += g[2] * g[1], c += g[2] * g[3];
        mx /= wsum, my /= wsum, c /= wsum;
        double spread = 0;
        for (const auto& g : got) spread = std::max(spread, std::abs(g[0] - mx) + std::abs(g[1] - my));
        if (spread > max_spread) continue;
        e[i] = {(u2 - u1) - mx, (v2 - v1) - my};
        r.w[i] = c * std::exp(-2.0 * std::abs((double)(t2 - t1)) / T);
        sum += r.w[i] * 0.5 * (std::abs(e[i][0]) + std::abs(e[i][1]));
        ++r.count;
    }
    if (r.count == 0) return r;
    const double norm = 1.0 / ((double)r.count * std::max(W, H));
    r.loss = sum * norm;
    for (size_t i = 0; i < n; ++i) {
        if (r.w[i] <= 0) continue;
        const double g = weight * r.w[i] * 0.5 * norm;
        for (int j = 0; j < NB; ++j) {
            const double db = basis2[j] - basis1[j];
            r.grad_coefs[(i * NB + j) * 3 + 0] += g * sgn(e[i][0]) * 0.5 * W * db;
            r.grad_coefs[(i * NB + j) * 3 + 1] += g * sgn(e[i][1]) * 0.5 * H * db;
        }
    }
    return r;
}

AttrResult attr_mse(const std::vector<double>& extras, int C, int W, int H, int c0, int K,
                    const std::vector<double>& target, double weight, const std::vector<double>& pix_w) {
    const size_t hw = (size_t)W * H;
    if (extras.size() != (size_t)C * hw || target.size() != (size_t)K * hw || c0 < 0 || c0 + K > C ||
        (!pix_w.empty() && pix_w.size() != 2 * (size_t)K))
        throw std::invalid_argument("attr_mse: sizes");
    AttrResult r;
    r.grad.assign(extras.size(), 0.0);
    const double n = (double)hw * K;
    double s = 0;
    for (int k = 0; k < K; ++k)
        for (size_t p = 0; p < hw; ++p) {
            const size_t e = (size_t)(c0 + k) * hw + p;
            const double g = target[(size_t)k * hw + p];
            const double d = extras[e] - g, w = pix_w.empty() ? 1.0 : pix_w[2 * (size_t)k + (g > 0.5 ? 0 : 1)];
            s += w * d * d;
            r.grad[e] = weight * 2.0 * w * d / n;
        }
    r.loss = s / n;
    return r;
}

// ---------------------------------------------------------------------------------------------------
std::vector<double> build_extras(const std::vector<double>& means, const std::vector<double>& pos_coefs,
                                 const std::vector<double>& basis2, const std::vector<double>& attrs, int n, int A,
                                 int F, int W, int H, const std::array<double, 9>& Rv, const std::array<double, 3>& tv) {
    const int NB = (int)basis2.size(), C = F + A;
    std::vector<double> out((size_t)n * C);
    for (int i = 0; i < n; ++i) {
        if (F > 0) {
            double mu[3];
            for (int c = 0; c < 3; ++c) {
                mu[c] = means[3 * i + c];
                for (int j = 0; j < NB; ++j) mu[c] += basis2[j] * pos_coefs[((size_t)i * NB + j) * 3 + c];
            }
            double p[3];
            for (int r = 0; r < 3; ++r) p[r] = Rv[3 * r] * mu[0] + Rv[3 * r + 1] * mu[1] + Rv[3 * r + 2] * mu[2] + tv[r];
            out[(size_t)i * C + 0] = (p[0] + 1.0) * W / 2.0 - 0.5;
            out[(size_t)i * C + 1] = (p[1] + 1.0) * H / 2.0 - 0.5;
        }
        for (int a = 0; a < A; ++a) out[(size_t)i * C + F + a] = attrs[(size_t)i * A + a];
    }
    return out;
}

// ---------------------------------------------------------------------------------------------------
std::vector<double> positions(const std::vector<double>& means, const std::vector<double>& pos_coefs,
                              const std::vector<double>& basis, int n) {
    const int NB = (int)basis.size();
    std::vector<double> p((size_t)n * 3);
    for (int i = 0; i < n; ++i)
        for (int c = 0; c < 3; ++c) {
            double v = means[3 * i + c];
            for (int j = 0; j < NB; ++j) v += basis[j] * pos_coefs[((size_t)i * NB + j) * 3 + c];
            p[3 * i + c] = v;
        }
    return p;
}

Mat3 best_rotation(const Mat3& S) {
    Eigen::Matrix3d m;
    for (int r = 0; r < 3; ++r)
        for (int c = 0; c < 3; ++c) m(r, c) = S[3 * r + c];
    Eigen::JacobiSVD<Eigen::Matrix3d> svd(m, Eigen::ComputeFullU | Eigen::ComputeFullV);
    const Eigen::Matrix3d U = svd.matrixU(), V = svd.matrixV();
    Eigen::Matrix3d D = Eigen::Matrix3d::Identity();
    D(2, 2) = (U * V.transpose()).determinant() < 0 ? -1.0 : 1.0;
    const Eigen::Matrix3d R = U * D * V.transpose();
    Mat3 out;
    for (int r = 0; r < 3; ++r)
        for (int c = 0; c < 3; ++c) out[3 * r + c] = R(r, c);
    return out;
}

std::vector<int> knn(const std::vector<uint32_t>& nodes, const std::vector<double>& pos, int n, int K,
                     double radius2) {
    std::vector<int> out(nodes.size() * K, -1);
    for (size_t a = 0; a < nodes.size(); ++a) {
        const int i = (int)nodes[a];
        std::vector<std::pair<double, int>> d;
        for (int j = 0; j < n; ++j) {
            if (j == i) continue;
            double s = 0;
            for (int c = 0; c < 3; ++c) s += (pos[3 * j + c] - pos[3 * i + c]) * (pos[3 * j + c] - pos[3 * i + c]);
            d.emplace_back(s, j);
        }
        std::sort(d.begin(), d.end());
        for (int k = 0; k < K && k < (int)d.size(); ++k)
            if (k < 3 || d[k].first <= radius2) out[a * K + k] = d[k].second;
    }
    return out;
}

ArapResult arap(const std::vector<uint32_t>& nodes, const std::vector<int>& nbr, int K,
                const std::vector<double>& means, const std::vector<double>& pos_coefs, int n, int NB,
                const std::vector<double>& basis1, const std::vector<double>& basis2, double weight,
                const std::vector<Mat3>* frozen) {
    const size_t M = nodes.size();
    if (nbr.size() != M * K || (int)basis1.size() != NB || (int)basis2.size() != NB)
        throw std::invalid_argument("arap: sizes");
    const auto p1 = positions(means, pos_coefs, basis1, n), p2 = positions(means, pos_coefs, basis2, n);
    ArapResult r;
    r.node_energy.assign(M, 0.0);
    r.R.resize(M);
    r.v_means.assign((size_t)n * 3, 0.0);
    r.v_pos_coefs.assign((size_t)n * NB * 3, 0.0);
    const double scale = weight / ((double)M * K);
    // dE/dp(t1) and dE/dp(t2) of one Gaussian, carried to means and coefficients.
    auto add = [&](int g, const double* d1, const double* d2) {
        for (int c = 0; c < 3; ++c) {
            r.v_means[3 * g + c] += d1[c] + d2[c];
            for (int j = 0; j < NB; ++j) r.v_pos_coefs[((size_t)g * NB + j) * 3 + c] += basis1[j] * d1[c] + basis2[j] * d2[c];
        }
    };
    for (size_t a = 0; a < M; ++a) {
        const int i = (int)nodes[a];
        Mat3 S{};
        std::vector<std::array<double, 3>> e1(K), e2(K);
        for (int k = 0; k < K; ++k) {
            const int j = nbr[a * K + k];
            if (j < 0) continue;
            for (int c = 0; c < 3; ++c) {
                e1[k][c] = p1[3 * j + c] - p1[3 * i + c];
                e2[k][c] = p2[3 * j + c] - p2[3 * i + c];
            }
            for (int rr = 0; rr < 3; ++rr)
                for (int cc = 0; cc < 3; ++cc) S[3 * rr + cc] += e2[k][rr] * e1[k][cc];
        }
        const Mat3 R = frozen ? (*frozen)[a] : best_rotation(S);
        r.R[a] = R;
        double E = 0;
        for (int k = 0; k < K; ++k) {
            const int j = nbr[a * K + k];
            if (j < 0) continue;
            double d[3], rtd[3];
            for (int rr = 0; rr < 3; ++rr)
                d[rr] = e2[k][rr] - (R[3 * rr] * e1[k][0] + R[3 * rr + 1] * e1[k][1] + R[3 * rr + 2] * e1[k][2]);
            for (int c = 0; c < 3; ++c) {
                E += d[c] * d[c];
                rtd[c] = R[c] * d[0] + R[3 + c] * d[1] + R[6 + c] * d[2];
            }
            // d = (p2_j - p2_i) - R (p1_j - p1_i)
            double gj1[3], gj2[3], gi1[3], gi2[3];
            for (int c = 0; c < 3; ++c) {
                gj2[c] = 2 * scale * d[c];
                gi2[c] = -gj2[c];
                gj1[c] = -2 * scale * rtd[c];
                gi1[c] = -gj1[c];
            }
            add(j, gj1, gj2);
            add(i, gi1, gi2);
        }
        r.node_energy[a] = scale * E;
        r.energy += r.node_energy[a];
    }
    return r;
}

// ---------------------------------------------------------------------------------------------------
std::vector<int> densify_decide(const std::vector<double>& accum, const std::vector<double>& denom,
                                const std::vector<double>& log_scales, const std::vector<double>& opacity_logits,
                                double grad_threshold, double split_scale, double min_opacity, double max_scale,
                                bool grow) {
    const size_t n = accum.size();
    std::vector<int> act(n, kKeep);
    for (size_t i = 0; i < n; ++i) {
        const double smax = std::exp(std::max({log_scales[3 * i], log_scales[3 * i + 1], log_scales[3 * i + 2]}));
        const double o = 1.0 / (1.0 + std::exp(-opacity_logits[i]));
        const bool finite = std::isfinite(smax) && std::isfinite(o) && std::isfinite(log_scales[3 * i]) &&
                            std::isfinite(log_scales[3 * i + 1]) && std::isfinite(log_scales[3 * i + 2]);
        if (!finite || o < min_opacity || smax > max_scale) act[i] = kPrune;
        else if (grow && denom[i] > 0 && accum[i] / denom[i] >= grad_threshold) act[i] = smax <= split_scale ? kClone : kSplit;
    }
    return act;
}

std::vector<DensifyRow> densify_rows(const std::vector<int>& actions) {
    std::vector<DensifyRow> rows;
    for (size_t i = 0; i < actions.size(); ++i) {
        const int s = (int)i;
        if (actions[i] == kKeep) rows.push_back({s, false});
        else if (actions[i] == kClone) rows.push_back({s, false}), rows.push_back({s, true});
        else if (actions[i] == kSplit) rows.push_back({s, true}), rows.push_back({s, true});
    }
    return rows;
}

// ---------------------------------------------------------------------------------------------------
void adam_rows_step(std::vector<double>& p, const std::vector<double>& g, std::vector<double>& m,
                    std::vector<double>& v, int width, int split, double lr_a, double lr_b, int t, double b1,
                    double b2, double eps) {
    if (t < 1 || width < 1) throw std::invalid_argument("adam_rows_step: t and width must be >= 1");
    const double bc1 = 1 - std::pow(b1, t), bc2 = 1 - std::pow(b2, t);
    for (size_t i = 0; i < p.size(); ++i) {
        const double lr = (int)(i % (size_t)width) < split ? lr_a : lr_b;
        m[i] = b1 * m[i] + (1 - b1) * g[i];
        v[i] = b2 * v[i] + (1 - b2) * g[i] * g[i];
        p[i] -= lr * (m[i] / bc1) / (std::sqrt(v[i] / bc2) + eps);
    }
}

}  // namespace vgr::ref
