// Owns: the forward projection stage. One work-item per Gaussian: evaluates its trajectory at tau,
// applies the view transform, projects it orthographically (EWA, docs/conventions.md), culls it, and
// computes its radius, tile rectangle and tile count. Saves for the backward: uv, conic, opacity, depth,
// rect (and the count of its tiles the splat reaches), and the position and rotation at tau (out_mu, out_q: the backward and the trainer's per-Gaussian
// terms read them instead of evaluating the trajectory again; the backward recomputes the rest).
// Defines: TRAJ_P, TRAJ_L (trajectory basis).
#include "splat/projection.h"

// view: s0..s8 = Rv row-major, s9..s11 = tv.
inline float3 view_point(float16 view, float3 p) {
    return (float3)(view.s0 * p.x + view.s1 * p.y + view.s2 * p.z + view.s9,
                    view.s3 * p.x + view.s4 * p.y + view.s5 * p.z + view.sa,
                    view.s6 * p.x + view.s7 * p.y + view.s8 * p.z + view.sb);
}

__kernel void project_forward(const uint n, const int width, const int height,
                              const float16 view,
                              __global const float* means,          // [N,3]
                              __global const float* quats,          // [N,4]
                              __global const float* log_scales,     // [N,3]
                              __global const float* opacity_logits, // [N]
                              __global const float* pos_coefs,      // [N,NB,3]
                              __global const float* rot_coefs,      // [N,NB_ROT,4] (NB_ROT <= NB: common/camera.h)
                              __global const float* basis,          // [NB] trajectory basis at tau
                              __global float* out_uv,               // [N,2]
                              __global float* out_depth,            // [N]
                              __global float* out_conic,            // [N,3]
                              __global float* out_opacity,          // [N]
                              __global int* out_rect,               // [N,4] x0,y0,x1,y1 (tiles, exclusive ends)
                              __global float* out_extent,           // [N,2] half-size of the alpha >= 1/255 box
                              __global uint* out_ntiles,            // [N] tiles reached (splat/projection.h)
                              __global uint* out_tile_mask,         // [N] which tiles of a rectangle of <= 32
                              __global uint* out_depth_key,         // [N] sortable depth bits; ~0 when culled
                              __global uint* out_index,             // [N] identity, the sort's values
                              __global float* out_mu,               // [N,3] position at tau (model space)
                              __global float* out_q) {              // [N,4] rotation at tau (not normalised)
    const uint i = get_global_id(0);
    if (i >= n) return;
    out_index[i] = i;

    float3 mu;
    float4 q;
    trajectory_at(i, means, quats, pos_coefs, rot_coefs, basis, &mu, &q);
    vstore3(mu, i, out_mu);
    vstore4(q, i, out_q);
    const float3 p = view_point(view, mu);
    float V[16];
    vstore16(view, 0, V);
    EwaCovariance ec;
    ewa_covariance(q, vload3(i, log_scales), V, width, height, &ec);
    const float c00 = ec.c00, c01 = ec.c01, c11 = ec.c11, det = ec.det;
    const float fx = 0.5f * (float)width, fy = 0.5f * (float)height;

    const float u = (p.x + 1.f) * fx - 0.5f;
    const float v = (p.y + 1.f) * fy - 0.5f;
    bool visible = p.z > VGR_NEAR && fabs(p.x) <= VGR_CULL_EXTENT && fabs(p.y) <= VGR_CULL_EXTENT && det > 0.f;
    int4 rect = (int4)(0, 0, 0, 0);
    // Where alpha = o exp(-sigma) can reach 1/255: sigma <= t = log(255 o), an ellipse whose bounding box has
    // half-sizes sqrt(2 t cov_xx), sqrt(2 t cov_yy) (the margins cover float rounding of sigma). The tile
    // rectangle is the part of the 3-sigma square within that box, and t <= 0 culls: the pixels left out fail
    // the 1/255 test anyway, so the image and gradients are unchanged and the lists shorter. The rasterizers
    // also skip the box's rows and tiles outside it.
    const float o = 1.f / (1.f + exp(-opacity_logits[i]));
    const float tm = alpha_reach(o);
    float2 ext = (float2)(-1.f, -1.f);
    if (tm > 0.f) {
        ext = (float2)(sqrt(2.f * tm * c00) + 0.01f, sqrt(2.f * tm * c11) + 0.01f);
    } else visible = false;
    if (visible) {
        const float mid = 0.5f * (c00 + c11);
        const float lambda = mid + sqrt(max(VGR_LAMBDA_FLOOR, mid * mid - det));
        const float radius = ceil(VGR_RADIUS_SIGMAS * sqrt(lambda));
        const int tiles_x = (width + VGR_TILE_SIZE - 1) / VGR_TILE_SIZE;
        const int tiles_y = (height + VGR_TILE_SIZE - 1) / VGR_TILE_SIZE;
        const float ts = (float)VGR_TILE_SIZE;
        const float rx = min(radius, ext.x), ry = min(radius, ext.y);
        rect.x = clamp((int)floor((u - rx) / ts), 0, tiles_x);
        rect.y = clamp((int)floor((v - ry) / ts), 0, tiles_y);
        rect.z = clamp((int)floor((u + rx) / ts) + 1, 0, tiles_x);
        rect.w = clamp((int)floor((v + ry) / ts) + 1, 0, tiles_y);
        if (rect.z <= rect.x || rect.w <= rect.y) visible = false;
    }
    if (!visible) {
        out_depth[i] = p.z;
        store_culled(i, out_uv, out_conic, out_extent, out_opacity, out_rect, out_ntiles, out_tile_mask, out_depth_key);
        return;
    }
    vstore2((float2)(u, v), i, out_uv);
    out_depth[i] = p.z;
    const float3 co = (float3)(c11 / det, -c01 / det, c00 / det);
    vstore3(co, i, out_conic);
    out_opacity[i] = o;
    vstore2(ext, i, out_extent);
    vstore4(rect, i, out_rect);
    // The tiles of the rectangle that the alpha >= 1/255 ellipse reaches (splat/projection.h): a mask for
    // emit_intersections when the rectangle is small, else counted here and tested again there.
    const int area = (rect.z - rect.x) * (rect.w - rect.y);
    uint count = 0u;
    if (area == 1) {  // kept untested: nearly always reached (an unreached entry costs time, not results)
        out_tile_mask[i] = 1u;
        count = 1u;
    } else if (area <= VGR_MASK_TILES) {
        const uint mask = splat_tile_mask(rect, (float2)(u, v), co, tm);
        out_tile_mask[i] = mask;
        count = popcount(mask);
    } else {
        count = splat_tile_count(rect, (float2)(u, v), co, tm);
    }
    out_ntiles[i] = count;
    out_depth_key[i] = as_uint(p.z);  // p.z > 0: the float's bits order like its value
}
