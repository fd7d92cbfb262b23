// Owns: the per-Gaussian mask term (docs/training.md, "Gaussian mask term"). A Gaussian the model labels as
// object k (its largest label channel is k's and above 0.5, labels detached) should be inside k's mask in
// every frame where the mask shows k: at frame t its centre's pixel p is scored by the distance d(p) from
// k's mask at t (0 inside; bilinear between pixel centres of a distance field [K,T,H,W] in 1/32 px; 65534 on
// another object's mask, where k may be hidden; 65535 where k is not seen at t), with a saturating penalty
// rho(d) = R (1 - exp(-d / R)), R = range px: a Gaussian far outside (occluded by the background, or
// wrongly labelled) is pulled less and less. It counts when k is seen at t, p lies within the pixel centres
// and none of the four field values around p is another object's. L = sum rho / (counted Gaussians max(W, H)). The gradient reaches
// the position at t (canonical mean and trajectory coefficients), in x and y only.
// Three launches: residuals (and per-group sums), the total (fixed order), the gradient.
// Defines: TRAJ_P, TRAJ_L, WG (work-group size of gmask_residuals).
#include "common/camera.h"

#ifndef WG
#define WG 64
#endif
#include "loss/group_sum.h"

#define GMASK_OTHER 65534  // this value and above: not counted
#define GMASK_SCALE 32.f

__kernel void gmask_residuals(const uint n, const int width, const int height, const int t, const int frames,
                              const int objects, const int attr_width, const float range,
                              __global const float* means,      // [N,3]
                              __global const float* pos_coefs,  // [N,NB,3]
                              __global const float* basis,      // [NB] at t
                              __global const float* attrs,      // [N,A] label channels first
                              __global const ushort* dist,      // [K,T,H,W] 1/32 px; 65534 other object, 65535 k not seen
                              __global float* dpix,             // [N,2] d rho / d(u, v), 0 when not counted
                              __global float* partials) {       // [3,G] sum rho, count, 0
    __local float red[3][WG];
    const uint i = get_global_id(0);
    float rho = 0.f, cnt = 0.f, gu = 0.f, gv = 0.f;
    if (i < n) {
        int k = 0;
        float best = attrs[(size_t)i * attr_width];
        for (int j = 1; j < objects; ++j) {
            const float a = attrs[(size_t)i * attr_width + j];
            if (a > best) best = a, k = j;
        }
        if (best > 0.5f) {
            const float3 mu = position_at(i, means, pos_coefs, basis);
            const float u = (mu.x + 1.f) * 0.5f * (float)width - 0.5f, v = (mu.y + 1.f) * 0.5f * (float)height - 0.5f;
            if (u >= 0.f && v >= 0.f && u <= (float)(width - 1) && v <= (float)(height - 1)) {
                const int x0 = min((int)u, max(width - 2, 0)), y0 = min((int)v, max(height - 2, 0));
                const int x1 = min(x0 + 1, width - 1), y1 = min(y0 + 1, height - 1);
                const float ax = u - (float)x0, ay = v - (float)y0;
                const size_t base = ((size_t)k * frames + t) * (size_t)height * width;
                const uint q00 = dist[base + (size_t)y0 * width + x0], q01 = dist[base + (size_t)y0 * width + x1];
                const uint q10 = dist[base + (size_t)y1 * width + x0], q11 = dist[base + (size_t)y1 * width + x1];
                if (q00 < GMASK_OTHER && q01 < GMASK_OTHER && q10 < GMASK_OTHER && q11 < GMASK_OTHER) {
                    const float d00 = (float)q00 / GMASK_SCALE, d01 = (float)q01 / GMASK_SCALE;
                    const float d10 = (float)q10 / GMASK_SCALE, d11 = (float)q11 / GMASK_SCALE;
                    const float d = (1.f - ay) * ((1.f - ax) * d00 + ax * d01) + ay * ((1.f - ax) * d10 + ax * d11);
                    const float e = exp(-d / range);
                    rho = range * (1.f - e);
                    gu = e * ((1.f - ay) * (d01 - d00) + ay * (d11 - d10));
                    gv = e * ((1.f - ax) * (d10 - d00) + ax * (d11 - d01));
                    cnt = 1.f;
                }
            }
        }
        vstore2((float2)(gu, gv), i, dpix);
    }
    group_sum3(red, get_local_id(0), rho, cnt, 0.f, get_num_groups(0), get_group_id(0), partials);
}

// One work-group of WG: out[0] = sum rho / (count max(W, H)), out[1] = count (fixed order over the groups).
__kernel void gmask_reduce(const uint groups, const int width, const int height,
                           __global const float* partials,  // [3,G]
                           __global float* out) {           // [2]
    __local float rs[WG], rc[WG];
    partials_mean(groups, width, height, partials, out, rs, rc);
}

// weight * dL/d(position at t), added to v_mu [N,3] (x and y; the trainer's Adam carries it to the mean and
// the coefficients through the basis at t).
__kernel void gmask_grad(const uint n, const int width, const int height, const float weight,
                         __global const float* dpix,   // [N,2]
                         __global const float* stats,  // [2] from gmask_reduce
                         __global float* v_mu) {       // [N,3] added to
    const uint i = get_global_id(0);
    if (i >= n) return;
    const float cnt = stats[1];
    if (cnt <= 0.f) return;
    const float2 g = vload2(i, dpix);
    if (g.x == 0.f && g.y == 0.f) return;
    const float s = weight / (cnt * (float)max(width, height));
    v_mu[3 * i] += s * g.x * 0.5f * (float)width;
    v_mu[3 * i + 1] += s * g.y * 0.5f * (float)height;
}
