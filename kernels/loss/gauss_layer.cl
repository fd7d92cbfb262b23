// Owns: the per-Gaussian layer term (docs/training.md, "Per-Gaussian layer term"). Where the depth prior is
// the layered one from the masks (objects in front of the background), the depth loss orders what is seen:
// a Gaussian behind every other at its pixels has no weight there, and nothing says where its depth is. So
// an object that passes behind a part of the background (a tree trunk, a post: background to the masks)
// cannot hide behind it, and its Gaussians are drawn over the occluder. This term orders each Gaussian the
// model labels as object k (as the mask term: largest label channel k's and above 0.5, labels detached) by
// whether k's mask at frame t shows it there: its depth z at t against the depths the depth loss asks for
// the background and the objects at frame t1 (z_bg = median D + scale D * pb, gap = scale D * pg, the
// rendered depth's median and scale from the depth loss, pb and pg the background's and the layers'
// separation in the prior's normalisation at t1):
//   on k's mask (distance d < 0.5 px):  h = max(0, z - (z_bg - margin gap))       (in front of the background)
//   off it:     h = s(d) max(0, z_bg + margin gap - z), s(d) = 1 - exp(-(d - 0.5) / range)  (hidden behind it)
// Counted like the mask term (k seen at t, the centre within the pixel centres, none of the four field values
// another object's). L = sum h / (counted gap). The gradient reaches z at t only (the canonical mean and the
// trajectory coefficients through the basis at t): where a Gaussian is stays the other terms' business.
// Three launches: residuals (and per-group sums), the total (fixed order), the gradient.
// Defines: TRAJ_P, TRAJ_L, WG (work-group size of glayer_residuals).
#include "common/camera.h"

#ifndef WG
#define WG 64
#endif
#include "loss/group_sum.h"
#include "loss/mask_field.h"

// The background's depth and the layers' separation in the render's units from the depth loss's terms
// [loss, median D, scale D, n_valid].
inline float2 layer_depths(__global const float* dterms, const float pb, const float pg) {
    return (float2)(dterms[1] + dterms[2] * pb, dterms[2] * pg);
}

__kernel void glayer_residuals(const uint n, const int width, const int height, const int t, const int frames,
                               const int objects, const int attr_width, const float pb, const float pg,
                               const float margin, const float range,
                               __global const float* means,      // [N,3]
                               __global const float* pos_coefs,  // [N,NB,3]
                               __global const float* basis,      // [NB] at t
                               __global const float* attrs,      // [N,A] label channels first
                               __global const ushort* dist,      // [K,T,H,W] as gauss_mask.cl
                               __global const float* dterms,     // [4] the depth loss's terms at t1
                               __global float* dz,               // [N] dh/dz, 0 when not counted or h = 0
                               __global float* partials) {       // [3,G] sum h, count, 0
    __local float red[3][WG];
    const uint i = get_global_id(0);
    float h = 0.f, cnt = 0.f, g = 0.f;
    const float2 lay = layer_depths(dterms, pb, pg);
    if (i < n && lay.y > 0.f) {
        const int k = labelled_object(i, objects, attr_width, attrs);
        if (k >= 0) {
            const float3 mu = position_at(i, means, pos_coefs, basis);
            const float u = (mu.x + 1.f) * 0.5f * (float)width - 0.5f, v = (mu.y + 1.f) * 0.5f * (float)height - 0.5f;
            float d;
            float2 gd;
            if (mask_distance(u, v, k, t, frames, width, height, dist, &d, &gd)) {
                cnt = 1.f;
                if (d < 0.5f) {
                    const float e = mu.z - (lay.x - margin * lay.y);
                    if (e > 0.f) h = e, g = 1.f;
                } else {
                    const float s = 1.f - exp(-(d - 0.5f) / range);
                    const float e = lay.x + margin * lay.y - mu.z;
                    if (e > 0.f) h = s * e, g = -s;
                }
            }
        }
    }
    if (i < n) dz[i] = g;
    group_sum3(red, get_local_id(0), h, cnt, 0.f, get_num_groups(0), get_group_id(0), partials);
}

// One work-group of WG: out[0] = sum h / (count gap), out[1] = count (fixed order over the groups).
__kernel void glayer_reduce(const uint groups, const float pg,
                            __global const float* partials,  // [3,G]
                            __global const float* dterms,    // [4]
                            __global float* out) {           // [2]
    __local float rs[WG], rc[WG];
    // per_gaussian_mean divides by count max(W, H): with W = H = 1 that is the count alone.
    per_gaussian_mean(groups, 1, 1, partials, out, rs, rc);
    if (get_local_id(0) == 0) {
        const float gap = layer_depths(dterms, 0.f, pg).y;
        out[0] = gap > 0.f ? out[0] / gap : 0.f;
    }
}

// weight * dL/dz at t, added to v_mu [N,3] (z only; the trainer's Adam carries it to the mean and the
// coefficients through the basis at t).
__kernel void glayer_grad(const uint n, const float weight, const float pg,
                          __global const float* dz,      // [N]
                          __global const float* dterms,  // [4]
                          __global const float* stats,   // [2] from glayer_reduce
                          __global float* v_mu) {        // [N,3] added to
    const uint i = get_global_id(0);
    if (i >= n) return;
    const float cnt = stats[1], gap = layer_depths(dterms, 0.f, pg).y;
    const float g = dz[i];
    if (cnt <= 0.f || !(gap > 0.f) || g == 0.f) return;
    v_mu[3 * i + 2] += weight * g / (cnt * gap);
}
