// Deterministic generator of hard random test scenes for the splatting engine (CPU reference side).
// Owns: SceneSpec, random_scene() and the float-vs-double decision-boundary screening of a scene.
#pragma once

#include <cstdint>
#include <vector>

#include "splat_reference.hpp"

namespace vgr::ref {

struct SceneSpec {
    int n = 1000;        // number of Gaussians
    int width = 128;     // image size (must match the camera's, or the camera's may be left at 0)
    int height = 96;
    int P = 2, L = 1;    // trajectory basis
    int Lr = -1;         // the rotation's Fourier terms (-1: L)
    int C = 2;           // extra channels
    uint32_t seed = 1;
    double tau = 0.5;    // the time at which the scene is screened for decision boundaries

    // Population (fractions of n; the rest are regular Gaussians).
    double frac_tiny = 0.03;       // all three scales ~1e-3 px
    double frac_huge = 0.01;       // scales of W/6 .. W/2.5 px, low opacity: cover much of the image
    double frac_faint = 0.05;      // opacity in (1.1 .. 2.5) / 255
    double frac_offscreen = 0.08;  // centre near or just past the image border (partly visible or rect-culled)
    double frac_culled = 0.02;     // |x| or |y| beyond 1.3, or z <= 0.01

    // Regular Gaussians.
    double min_std_px = 0.7, max_std_px = 4.0;       // per-axis standard deviation, log-uniform, in pixels
    double min_opacity = 0.05, max_opacity = 0.998;  // uniform (values above 0.99 exercise the clamp)
    double depth_min = 0.5, depth_max = 2.0;         // widened automatically when n is too large to keep
                                                     // every pair of depths 1e-4 (relative) apart
    double pos_coef_max = 0.02;  // |pos_coefs| bound (camera NDC units)
    double rot_coef_max = 0.05;  // |rot_coefs| bound (quaternion norms are drawn in [0.6, 1.6])

    // Decision-boundary screening. Per Gaussian (always): radius_real or a tile edge within 1e-3 of an
    // integer, depth within 1e-4 (relative) of another depth, or within 1e-3 of a cull threshold.
    // Per pixel (when screen_pixels): alpha within a margin of 1/255 or of the 0.99 clamp, or the
    // transmittance test T (1 - alpha) within a margin of 1e-4. The per-pixel margin on log(alpha) is
    // margin_rel + margin_px * |grad sigma| (+1e-6 sigma): margin_px is the pixel-position error assumed of
    // a float32 evaluation (<= 0 picks 1e-6 * (W + H)). Each Gaussian is first re-drawn until it is clear
    // of the rules that involve it alone (so huge Gaussians end up with their 1/255 contour off-screen);
    // then whole-scene rounds re-draw the Gaussians of the remaining cases (depth ties, T (1 - alpha)).
    bool screen_pixels = true;
    double margin_rel = 2e-5;
    double margin_px = -1;
    int max_rounds = 300;  // re-sampling rounds before giving up (std::runtime_error)
};

struct SceneStats {
    int rounds = 0;     // screening rounds that found something to re-sample
    int resampled = 0;  // total re-sampled Gaussians
};

// A hard random scene: every value is exactly representable as a float. The camera's Rv/tv are honoured
// (positions are drawn in camera space at spec.tau and mapped back to the world).
Gaussians random_scene(const SceneSpec& spec, const Camera& cam);
Gaussians random_scene(const SceneSpec& spec, const Camera& cam, SceneStats& stats);

// Indices (increasing) of the Gaussians that sit on a float-vs-double decision boundary at `tau`, by the
// rules above (spec supplies the margins and whether pixels are screened). Empty for a screened scene.
std::vector<int> boundary_cases(const Gaussians& g, const Camera& cam, double tau, const SceneSpec& spec);

}  // namespace vgr::ref
