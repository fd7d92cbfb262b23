// Owns: the forward projection in lanes, for CPU devices (the "tile" variant's projection). One work-item
// projects PL = 8 Gaussians, lane l Gaussian 8 g + l: their trajectories are evaluated one by one (rows of
// coefficients, splat/projection.h), then the per-Gaussian math (view transform, EWA covariance, opacity,
// the alpha >= 1/255 box, the tile rectangle and its tile mask) runs on float8 lanes, and the outputs are
// written lane by lane. Why: PoCL runs project_forward (project.cl) one work-item at a time in scalar code
// (its body uses vector types and calls, which its work-group vectoriser does not widen); in lanes the
// kernel takes about half the time (docs/RESULTS.md). Same outputs and rules as project_forward, to float
// rounding (the host picks the kernel with the rasterizer variant; tests compare both with the CPU reference).
// Defines: TRAJ_P, TRAJ_L, TRAJ_NB_ROT (common/camera.h).
#include "splat/lanes.h"  // seg_any (LW 8)
#include "splat/projection.h"
#include "splat/projection_lanes.h"

#define PL 8

inline int max_lane(int8 a) {
    const int4 b = max(a.lo, a.hi);
    const int2 c = max(b.lo, b.hi);
    return max(c.x, c.y);
}

// sigma_edge_min and sigma_min_rect (splat/projection.h) on lanes: the least sigma over the box [ax, bx] x
// [ay, by] around each lane's centre (0 when the centre lies inside).
inline float8 sigma_edge_min8(float8 a, float8 b, float8 c, float8 inv_a, float8 f, float8 lo, float8 hi) {
    const float8 d = clamp(-b * f * inv_a, lo, hi);
    return 0.5f * a * d * d + b * f * d + 0.5f * c * f * f;
}
inline float8 sigma_min_rect8(float8 cx, float8 cy, float8 cz, float8 inv_x, float8 inv_z, float8 ax, float8 bx,
                              float8 ay, float8 by) {
    float8 m = sigma_edge_min8(cx, cy, cz, inv_x, ay, ax, bx);
    m = fmin(m, sigma_edge_min8(cx, cy, cz, inv_x, by, ax, bx));
    m = fmin(m, sigma_edge_min8(cz, cy, cx, inv_z, ax, ay, by));
    m = fmin(m, sigma_edge_min8(cz, cy, cx, inv_z, bx, ay, by));
    const int8 inside = (ax <= 0.f) & (bx >= 0.f) & (ay <= 0.f) & (by >= 0.f);
    return select(m, (float8)(0.f), inside);
}

__kernel void project_forward_lanes(const uint n, const int width, const int height,
                                    const float16 view,
                                    __global const float* means,          // [N,3]
                                    __global const float* quats,          // [N,4]
                                    __global const float* log_scales,     // [N,3]
                                    __global const float* opacity_logits, // [N]
                                    __global const float* pos_coefs,      // [N,NB,3]
                                    __global const float* rot_coefs,      // [N,NB_ROT,4]
                                    __global const float* basis,          // [NB] trajectory basis at tau
                                    __global float* out_uv,               // [N,2]
                                    __global float* out_depth,            // [N]
                                    __global float* out_conic,            // [N,3]
                                    __global float* out_opacity,          // [N]
                                    __global int* out_rect,               // [N,4] x0,y0,x1,y1 (tiles, exclusive ends)
                                    __global float* out_extent,           // [N,2] half-size of the alpha >= 1/255 box
                                    __global uint* out_ntiles,            // [N] tiles reached
                                    __global uint* out_tile_mask,         // [N] which tiles of a rectangle of <= 32
                                    __global uint* out_depth_key,         // [N] sortable depth bits; ~0 when culled
                                    __global uint* out_index,             // [N] identity, the sort's values
                                    __global float* out_mu,               // [N,3] position at tau (model space)
                                    __global float* out_q) {              // [N,4] rotation at tau (not normalised)
    const uint g0 = get_global_id(0) * PL;
    if (g0 >= n) return;
    // Lane inputs; lanes past n repeat Gaussian n - 1 and are never written.
    float a_mx[PL], a_my[PL], a_mz[PL], a_qw[PL], a_qx[PL], a_qy[PL], a_qz[PL];
    float a_sx[PL], a_sy[PL], a_sz[PL], a_lo[PL];
    for (int l = 0; l < PL; ++l) {
        const uint i = min(g0 + (uint)l, n - 1u);
        float3 mu;
        float4 q;
        trajectory_at(i, means, quats, pos_coefs, rot_coefs, basis, &mu, &q);
        if (g0 + (uint)l < n) {
            vstore3(mu, i, out_mu);
            vstore4(q, i, out_q);
            out_index[i] = i;
        }
        a_mx[l] = mu.x;
        a_my[l] = mu.y;
        a_mz[l] = mu.z;
        a_qw[l] = q.s0;
        a_qx[l] = q.s1;
        a_qy[l] = q.s2;
        a_qz[l] = q.s3;
        const float3 ls = vload3(i, log_scales);
        a_sx[l] = ls.x;
        a_sy[l] = ls.y;
        a_sz[l] = ls.z;
        a_lo[l] = opacity_logits[i];
    }
    const float8 mx = vload8(0, a_mx), my = vload8(0, a_my), mz = vload8(0, a_mz);
    // The view transform (view: s0..s8 = Rv row-major, s9..s11 = tv), as view_point in project.cl.
    const float8 px = view.s0 * mx + view.s1 * my + view.s2 * mz + view.s9;
    const float8 py = view.s3 * mx + view.s4 * my + view.s5 * mz + view.sa;
    const float8 pz = view.s6 * mx + view.s7 * my + view.s8 * mz + view.sb;

    float V[16];
    vstore16(view, 0, V);
    EwaLanes ec;
    ewa_covariance_lanes(vload8(0, a_qw), vload8(0, a_qx), vload8(0, a_qy), vload8(0, a_qz), vload8(0, a_sx),
                         vload8(0, a_sy), vload8(0, a_sz), V, width, height, &ec);
    const float8 c00 = ec.c00, c01 = ec.c01, c11 = ec.c11, det = ec.det;
    const float fx = 0.5f * (float)width, fy = 0.5f * (float)height;

    const float8 u = (px + 1.f) * fx - 0.5f;
    const float8 v = (py + 1.f) * fy - 0.5f;
    int8 visible = (pz > VGR_NEAR) & (fabs(px) <= VGR_CULL_EXTENT) & (fabs(py) <= VGR_CULL_EXTENT) & (det > 0.f);
    // The opacity and the alpha >= 1/255 box (alpha_reach in splat/projection.h).
    const float8 o = 1.f / (1.f + exp(-vload8(0, a_lo)));
    const float8 t = log(255.f * o);
    const float8 tm = select(t, t * 1.001f + 1e-3f, t > 0.f);
    visible &= tm > 0.f;
    const float8 ext_x = select((float8)(-1.f), sqrt(2.f * tm * c00) + 0.01f, tm > 0.f);
    const float8 ext_y = select((float8)(-1.f), sqrt(2.f * tm * c11) + 0.01f, tm > 0.f);
    const float8 mid = 0.5f * (c00 + c11);
    const float8 lambda = mid + sqrt(fmax((float8)(VGR_LAMBDA_FLOOR), mid * mid - det));
    const float8 radius = ceil(VGR_RADIUS_SIGMAS * sqrt(lambda));
    const int tiles_x = (width + VGR_TILE_SIZE - 1) / VGR_TILE_SIZE;
    const int tiles_y = (height + VGR_TILE_SIZE - 1) / VGR_TILE_SIZE;
    const float ts = (float)VGR_TILE_SIZE;
    const float8 rx = fmin(radius, ext_x), ry = fmin(radius, ext_y);
    // Lanes that are culled may hold any value here (NaN included); their rectangle is never used.
    const int8 r0 = clamp(convert_int8_sat(floor((u - rx) / ts)), 0, tiles_x);
    const int8 r1 = clamp(convert_int8_sat(floor((v - ry) / ts)), 0, tiles_y);
    const int8 r2 = clamp(convert_int8_sat(floor((u + rx) / ts)) + 1, 0, tiles_x);
    const int8 r3 = clamp(convert_int8_sat(floor((v + ry) / ts)) + 1, 0, tiles_y);
    visible &= (r2 > r0) & (r3 > r1);

    // The conic, and the tiles of a rectangle of at most VGR_MASK_TILES that the alpha >= 1/255 ellipse reaches
    // (splat_tile_mask in splat/projection.h, bit (ty - rect.y) width + (tx - rect.x)), on lanes; a rectangle
    // of one tile is taken as reached, a larger one is counted lane by lane below.
    const float8 cox = c11 / det, coy = -c01 / det, coz = c00 / det;
    const int8 rw = r2 - r0, rh = r3 - r1, area = rw * rh;
    const int8 masked = visible & (area > 1) & (area <= VGR_MASK_TILES);
    uint8 tmask = select((uint8)(0u), (uint8)(1u), as_uint8(visible & (area == 1)));
    if (seg_any(masked)) {
        const float8 inv_x = 1.f / cox, inv_z = 1.f / coz;
        const int maxw = max_lane(select((int8)(0), rw, masked)), maxh = max_lane(select((int8)(0), rh, masked));
        const float span = (float)(VGR_TILE_SIZE - 1);
        for (int dy = 0; dy < maxh; ++dy) {
            const float8 y0 = convert_float8((r1 + dy) * VGR_TILE_SIZE);
            for (int dx = 0; dx < maxw; ++dx) {
                const int8 in = masked & (dx < rw) & (dy < rh);
                if (!seg_any(in)) continue;
                const float8 x0 = convert_float8((r0 + dx) * VGR_TILE_SIZE);
                const float8 ax = x0 - u, bx = x0 + span - u, ay = y0 - v, by = y0 + span - v;
                const int8 reached = in & (sigma_min_rect8(cox, coy, coz, inv_x, inv_z, ax, bx, ay, by) <= tm);
                tmask |= select((uint8)(0u), (uint8)(1u) << as_uint8(dy * rw + dx), as_uint8(reached));
            }
        }
    }

    float a_u[PL], a_v[PL], a_z[PL], a_cx[PL], a_cy[PL], a_cz[PL], a_o[PL], a_tm[PL], a_ex[PL], a_ey[PL];
    int a_r0[PL], a_r1[PL], a_r2[PL], a_r3[PL], a_vis[PL];
    vstore8(u, 0, a_u);
    vstore8(v, 0, a_v);
    vstore8(pz, 0, a_z);
    vstore8(cox, 0, a_cx);
    vstore8(coy, 0, a_cy);
    vstore8(coz, 0, a_cz);
    vstore8(o, 0, a_o);
    vstore8(tm, 0, a_tm);
    vstore8(ext_x, 0, a_ex);
    vstore8(ext_y, 0, a_ey);
    vstore8(r0, 0, a_r0);
    vstore8(r1, 0, a_r1);
    vstore8(r2, 0, a_r2);
    vstore8(r3, 0, a_r3);
    vstore8(visible, 0, a_vis);
    uint a_mask[PL];
    int a_big[PL];
    vstore8(tmask, 0, a_mask);
    vstore8(area > VGR_MASK_TILES, 0, a_big);
    for (int l = 0; l < PL; ++l) {
        const uint i = g0 + (uint)l;
        if (i >= n) break;
        out_depth[i] = a_z[l];
        if (!a_vis[l]) {
            store_culled(i, out_uv, out_conic, out_extent, out_opacity, out_rect, out_ntiles, out_tile_mask, out_depth_key);
            continue;
        }
        const float2 uv = (float2)(a_u[l], a_v[l]);
        vstore2(uv, i, out_uv);
        const float3 co = (float3)(a_cx[l], a_cy[l], a_cz[l]);
        vstore3(co, i, out_conic);
        out_opacity[i] = a_o[l];
        vstore2((float2)(a_ex[l], a_ey[l]), i, out_extent);
        const int4 rect = (int4)(a_r0[l], a_r1[l], a_r2[l], a_r3[l]);
        vstore4(rect, i, out_rect);
        // The tiles the alpha >= 1/255 ellipse reaches, as project_forward writes them.
        if (a_big[l]) {
            out_tile_mask[i] = 0u;
            out_ntiles[i] = splat_tile_count(rect, uv, co, a_tm[l]);
        } else {
            out_tile_mask[i] = a_mask[l];
            out_ntiles[i] = popcount(a_mask[l]);
        }
        out_depth_key[i] = as_uint(a_z[l]);
    }
}
