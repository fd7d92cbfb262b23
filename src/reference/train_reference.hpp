// Plain double-precision CPU reference of the trainer's own kernels (METHOD.md, docs/training.md): the flow /
// track loss, the attribute MSE, the extra render channels, ARAP (Eigen SVD), densification and two-rate Adam.
// Owns: nothing but the formulas, written from the specification independently of kernels/; slow on purpose.
#pragma once

#include <array>
#include <cstdint>
#include <vector>

namespace vgr::ref {

// ---- flow / track loss -----------------------------------------------------------------------------
// tracks [T,N,4] (x, y, visible, confidence) of query frame t1, extras [C,H,W] (planes 0, 1 = rendered
// pixel position at t2). Point n is valid when visible (> 0.5) at t1 and t2 and its query pixel
// (round-half-even of x, y at t1) lies in the image and its alpha a (alpha [H,W]; none: 1) is >= min_alpha.
// r_n = (|u2 / a - x_t2| + |v2 / a - y_t2|) / 2 at that pixel (a is a constant: opacity is detached).
// Threshold = the valid residual at rank floor(0.98 n_valid) of the ascending order (clamped to the last);
// kept = valid points with r <= threshold; L = sum_kept conf_t2 exp(-2 |t2 - t1| / T) r / (kept max(W, H)).
// grad [C,H,W] = weight * dL/dextras (sign subgradient, 0 at 0; summed where points share a pixel).
struct FlowResult {
    double loss = 0, threshold = -1;
    int kept = 0, valid = 0;
    std::vector<double> resid;  // [N], -1 = not valid
    std::vector<double> grad;   // [C,H,W]
};
FlowResult flow_loss(const std::vector<double>& tracks, int npts, const std::vector<double>& extras, int C, int W,
                     int H, int t1, int t2, int T, double weight = 1.0,
                     const std::vector<double>* alpha = nullptr, double min_alpha = 0.0);

// ---- per-Gaussian motion term (kernels/loss/gauss_flow.cl) ---------------------------------------------
// Gaussian i (mu(t) = means + sum_j basis_j coefs_j; pixel u = (x + 1) W/2 - 0.5, v likewise) counts when
// its t1 pixel (round-half-even) is in the image with alpha a >= min_alpha and its z1 <= (depth - (1 - a)
// bg) / a + z_margin, and when the cells around it (bilinear weights b_k over the centres (k + 0.5) cell of
// the [gy,gx] grid, clamped) give tracks visible at t1 and t2 with sum b_k >= 0.5 and displacements within
// max_spread (|dx| + |dy| from their b-weighted mean). Motion error e = (u2 - u1, v2 - v1) - mean
// displacement; r = (|e_u| + |e_v|) / 2, w = b-weighted conf(t2) exp(-2 |t2 - t1| / T);
// L = sum w r / (count max(W, H)); grad_coefs [N,NB,3] = weight dL/dcoefs (sign subgradient, 0 at 0).
struct GaussFlowResult {
    double loss = 0;
    int count = 0;
    std::vector<double> w;           // [N], 0 when not counted
    std::vector<double> grad_coefs;  // [N,NB,3]
};
GaussFlowResult gauss_flow(const std::vector<double>& means, const std::vector<double>& coefs, int NB,
                           const std::vector<double>& basis1, const std::vector<double>& basis2,
                           const std::vector<double>& tracks, int npts, const std::vector<int>& cells, int cell,
                           int gx, int gy, const std::vector<double>& depth, const std::vector<double>& alpha,
                           double bg_depth, double min_alpha, double z_margin, double max_spread, int W, int H,
                           int t1, int t2, int T, double weight = 1.0);

// ---- per-Gaussian mask term (kernels/loss/gauss_mask.cl) ----------------------------------------------
// Gaussian i is labelled object k when its largest of the K label channels (attrs [N,A], labels first) is
// k's and above 0.5. At frame t its pixel (u, v) = ((x + 1) W/2 - 0.5, (y + 1) H/2 - 0.5) counts when
// 0 <= u <= W - 1, 0 <= v <= H - 1 and none of the four field values around it is another object's (65534)
// or unseen (65535); d is the
// bilinear interpolation of dist [K,T,H,W] / 32 (cell x0 = min(floor u, W - 2)), rho = R (1 - exp(-d / R)).
// L = sum rho / (count max(W, H)); grad_means [N,3] and grad_coefs [N,NB,3] = weight dL/d(...).
struct GaussMaskResult {
    double loss = 0;
    int count = 0;
    std::vector<int> counted;        // [N] 1 when counted
    std::vector<double> grad_means;  // [N,3]
    std::vector<double> grad_coefs;  // [N,NB,3]
};
GaussMaskResult gauss_mask(const std::vector<double>& means, const std::vector<double>& coefs, int NB,
                           const std::vector<double>& basis, const std::vector<double>& attrs, int A, int K,
                           const std::vector<uint16_t>& dist, int W, int H, int t, int T, double range,
                           double weight = 1.0);

// ---- attribute (label / feature) MSE -----------------------------------------------------------------
// L = mean over the K planes [c0, c0 + K) of extras [C,H,W] and the pixels of w (extras - target)^2, target
// [K,H,W], w = pix_w[2k] where the target is above 0.5, pix_w[2k + 1] elsewhere (pix_w [K,2]; empty: 1);
// grad [C,H,W] = weight * dL/dextras (0 outside the planes).
struct AttrResult {
    double loss = 0;
    std::vector<double> grad;
};
AttrResult attr_mse(const std::vector<double>& extras, int C, int W, int H, int c0, int K,
                    const std::vector<double>& target, double weight = 1.0, const std::vector<double>& pix_w = {});

// ---- extra render channels ---------------------------------------------------------------------------
// Per Gaussian [F + A]: with F = 2, the pixel (u, v) of p = Rv mu(t2) + tv, mu(t2) = means + sum_j basis2_j
// pos_coefs_j, u = (p.x + 1) W/2 - 0.5, v = (p.y + 1) H/2 - 0.5; then the A attributes as they are.
std::vector<double> build_extras(const std::vector<double>& means, const std::vector<double>& pos_coefs,
                                 const std::vector<double>& basis2, const std::vector<double>& attrs, int n, int A,
                                 int F, int W, int H, const std::array<double, 9>& Rv, const std::array<double, 3>& tv);

// ---- ARAP ----------------------------------------------------------------------------------------------
using Mat3 = std::array<double, 9>;  // row-major
// Positions p = means + sum_j basis_j pos_coefs_j, [N,3].
std::vector<double> positions(const std::vector<double>& means, const std::vector<double>& pos_coefs,
                              const std::vector<double>& basis, int n);
// The rotation R maximising tr(R^T S) (S = sum e2 e1^T): S = U diag(s) V^T by Eigen::JacobiSVD,
// R = U diag(1, 1, det(U V^T)) V^T.
Mat3 best_rotation(const Mat3& S);
// For each node, the K nearest other Gaussians by position (brute force, ascending distance, ties by
// index); slot k kept when k < 3 or d^2 <= radius2, else -1 (also -1 when fewer than K others exist).
std::vector<int> knn(const std::vector<uint32_t>& nodes, const std::vector<double>& pos, int n, int K,
                     double radius2);
// E = weight / (M K) sum_nodes sum_{slots j >= 0} || e2_j - R_i e1_j ||^2, e_j(t) = p_j(t) - p_i(t), R_i the
// best rotation of the node's edges (or frozen[i] when given). Gradient w.r.t. means and pos_coefs with R
// held fixed (no gradient through R).
struct ArapResult {
    double energy = 0;
    std::vector<double> node_energy;  // [M]
    std::vector<Mat3> R;              // [M]
    std::vector<double> v_means, v_pos_coefs;
};
ArapResult arap(const std::vector<uint32_t>& nodes, const std::vector<int>& nbr, int K,
                const std::vector<double>& means, const std::vector<double>& pos_coefs, int n, int NB,
                const std::vector<double>& basis1, const std::vector<double>& basis2, double weight,
                const std::vector<Mat3>* frozen = nullptr);

// ---- densification --------------------------------------------------------------------------------------
enum DensifyAction { kPrune = 0, kKeep = 1, kClone = 2, kSplit = 3 };
// prune: sigmoid(opacity) < min_opacity, or max exp(log_scale) > max_scale, or either not finite;
// else with grow and denom > 0 and accum / denom >= grad_threshold: clone when max scale <= split_scale,
// split otherwise; else keep.
std::vector<int> densify_decide(const std::vector<double>& accum, const std::vector<double>& denom,
                                const std::vector<double>& log_scales, const std::vector<double>& opacity_logits,
                                double grad_threshold, double split_scale, double min_opacity, double max_scale,
                                bool grow);
// The rows the new arrays hold, in order: for each Gaussian that is not pruned, its row (keep), or two rows
// (clone: original, copy; split: two children). Row r of the result is (source Gaussian, fresh), fresh =
// the row starts with zero Adam moments (clone copy, both split children).
struct DensifyRow {
    int source;
    bool fresh;
};
std::vector<DensifyRow> densify_rows(const std::vector<int>& actions);

// ---- Adam with two learning rates per row ----------------------------------------------------------------
// One Adam step (ref::adam_step's formula) over [n] values in rows of `width`: columns < split use lr_a,
// the others lr_b.
void adam_rows_step(std::vector<double>& p, const std::vector<double>& g, std::vector<double>& m,
                    std::vector<double>& v, int width, int split, double lr_a, double lr_b, int t, double b1,
                    double b2, double eps);

}  // namespace vgr::ref
