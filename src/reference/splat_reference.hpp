// Plain double-precision CPU reference of the splatting engine (forward and vector-Jacobian product).
// Owns: nothing but the math of docs/conventions.md, written independently of kernels/splat/.
// Used only by tests and by `vgr bench` cross-checks; it is slow on purpose (clarity first).
#pragma once

#include <cstdint>
#include <vector>

namespace vgr::ref {

struct Camera {
    int width = 0;
    int height = 0;
    double Rv[9] = {1, 0, 0, 0, 1, 0, 0, 0, 1};  // row-major 3x3
    double tv[3] = {0, 0, 0};
    double bg[3] = {0, 0, 0};
    double bg_depth = 1.0;
};

// Per-Gaussian parameters (layouts as in docs/conventions.md).
struct Gaussians {
    int n = 0;
    int P = 0;  // polynomial degree of the trajectories
    int L = 0;  // Fourier terms of the trajectories
    int C = 0;  // extra channels
    int Lr = -1;  // Fourier terms of the rotation's trajectory (0..L; -1: L)
    std::vector<double> means;           // [N,3]
    std::vector<double> quats;           // [N,4] (w,x,y,z)
    std::vector<double> log_scales;      // [N,3]
    std::vector<double> opacity_logits;  // [N]
    std::vector<double> colors;          // [N,3]
    std::vector<double> pos_coefs;       // [N,NB,3]
    std::vector<double> rot_coefs;       // [N,NB_ROT,4] (the first NB_ROT basis values)
    std::vector<double> extras;          // [N,C]
    int nb() const { return P + 2 * L; }
    int nb_rot() const { return P + 2 * (Lr < 0 ? L : Lr); }
};

// Per-Gaussian projection at one time.
struct Projected {
    std::vector<uint8_t> visible;  // [N]
    std::vector<double> uv;        // [N,2] pixel coordinates of the centre
    std::vector<double> depth;     // [N]
    std::vector<double> conic;     // [N,3] (a,b,c)
    std::vector<double> opacity;   // [N] sigmoid(logit)
    std::vector<int> radius;       // [N]
    std::vector<int> tile_rect;    // [N,4] x0,y0,x1,y1 (exclusive ends); zeros when culled (a list holds
                                   // those of its tiles that tile_reach_gap admits)
    // Real-valued quantities that integer decisions were taken from, for tests that want to avoid
    // scenes sitting on a decision boundary: 3*sqrt(lambda_max), (u-rx)/16,(u+rx)/16,(v-ry)/16,(v+ry)/16
    // with rx, ry the smaller of r and the alpha >= 1/255 box's half-sizes (project.cl), and log(255 o)
    // (<= 0: the Gaussian can reach alpha 1/255 nowhere and is culled).
    std::vector<double> radius_real;  // [N]
    std::vector<double> tile_edges;   // [N,4]
    std::vector<double> log_255o;     // [N]
};

struct Image {
    int width = 0, height = 0, C = 0;
    std::vector<double> color;   // [3,H,W]
    std::vector<double> depth;   // [H,W]
    std::vector<double> alpha;   // [H,W]
    std::vector<double> extras;  // [C,H,W]
};

struct Forward {
    Projected proj;
    Image image;
    std::vector<std::vector<int>> tile_lists;  // [tiles] Gaussian indices in compositing order
    std::vector<int> n_contrib;                // [H,W] how many list entries the pixel walked (index of the
                                               // stopping entry, or the list length)
};

// Upstream gradients on every output map (same shapes as Image).
using Upstream = Image;

struct Grads {
    std::vector<double> means, quats, log_scales, opacity_logits, colors, pos_coefs, rot_coefs, extras;
    std::vector<double> grad2d_norm;  // [N] densification statistic (docs/conventions.md)
};

// The trajectory basis at tau: tau^(j+1) for j < P, then cos(l pi tau), sin(l pi tau) for l = 1..L (the
// reference's own; the engine's is trajectory_basis in include/vgr/splat.hpp).
std::vector<double> trajectory_basis(double tau, int P, int L);
Projected project(const Gaussians& g, const Camera& cam, double tau);
// The smallest sigma of Gaussian i over the pixel centres' rectangle of tile (tx, ty), minus the sigma up
// to which it can reach alpha 1/255 (log(255 o) with project.cl's margins): a tile of a rectangle of more
// than one tile is in the Gaussian's list when this is <= 0 (kernels/splat/projection.h).
double tile_reach_gap(const Projected& pr, int i, int tx, int ty);
Forward render(const Gaussians& g, const Camera& cam, double tau);
// depth_detached: the depth map's upstream reaches each Gaussian's depth only (SplatConfig::depth_detached);
// extra channels [att_first, att_first + att_count) are blended with opacity attached (SplatConfig::attached_*).
Grads vjp(const Gaussians& g, const Camera& cam, double tau, const Upstream& up, bool depth_detached = false,
          int att_first = 0, int att_count = 0);

// sum over every map of up * render(g) — the scalar whose gradient vjp() returns; used by the
// finite-difference self-check.
double dot(const Image& up, const Image& img);

}  // namespace vgr::ref
