// Owns: the render loss L = 0.8 mean|x - y| + 0.2 (1 - mean SSIM) on planar [3,H,W] images and its
// gradient: separable 11x11 Gaussian blurs (zero padding, 'same' size) of the 5 forward maps, the SSIM map,
// per-work-group partial sums of |x - y|, SSIM and (x - y)^2 (a work-item per row), and the 3 backward
// blurs -> dL/dx.
//
// Layout (so that no blur tap needs a bounds check and PoCL vectorises the unrolled taps across
// work-items): every launch is 2D, Wx = round_up(W, WG) columns wide with work-groups (WG, 1), rows
// channel-major (row = c * rows_per_channel + y). Padded planes have Hp = H + 2R rows and Ws = Wx + 2R
// columns with the interior pixel (y, x) at (y + R, x + R); everything else in them is zero (zeroed once by
// the host, and columns >= W only ever receive zeros). Work-items with x >= W compute on zeros or on
// finite junk and contribute nothing.
#include "loss/loss_constants.h"

#ifndef WG
#define WG 64
#endif
#include "loss/group_sum.h"
#define SR VGR_SSIM_RADIUS
#define TAPS (2 * SR + 1)

// exp(-(i - 5)^2 / (2 * 1.5^2)), normalised to sum 1 (computed in double, rounded to float).
__constant float SSIM_WIN[TAPS] = {
    1.028380084e-03f, 7.598758135e-03f, 3.600077213e-02f, 1.093606895e-01f, 2.130055377e-01f, 2.660117249e-01f,
    2.130055377e-01f, 1.093606895e-01f, 3.600077213e-02f, 7.598758135e-03f, 1.028380084e-03f};

// Copies x and y into the interiors of the padded planes. Global (Wx, 3H).
__kernel void ssim_pad(const int W, const int H, const int Ws,
                       __global const float* x,  // [3,H,W]
                       __global const float* y,  // [3,H,W]
                       __global float* xp,       // [3,Hp,Ws]
                       __global float* yp) {     // [3,Hp,Ws]
    const int col = get_global_id(0), row = get_global_id(1);
    if (col >= W) return;
    const int c = row / H, yr = row - c * H;
    const size_t i = (size_t)row * W + col, j = (size_t)(c * (H + 2 * SR) + yr + SR) * Ws + col + SR;
    xp[j] = x[i];
    yp[j] = y[i];
}

// Horizontal blur of x, y, x*x, y*y, x*y on every padded row (border rows give 0). Global (Wx, 3Hp).
__kernel void ssim_blur_h5(const int Wx, const int Hp, const int Ws,
                           __global const float* xp,  // [3,Hp,Ws]
                           __global const float* yp,  // [3,Hp,Ws]
                           __global float* h5) {      // [5,3,Hp,Wx] blurred x, y, xx, yy, xy
    const int col = get_global_id(0), row = get_global_id(1);
    const size_t src = (size_t)row * Ws + col, plane = (size_t)3 * Hp * Wx;
    float mx = 0.0f, my = 0.0f, mxx = 0.0f, myy = 0.0f, mxy = 0.0f;
#pragma unroll
    for (int k = 0; k < TAPS; ++k) {
        const float w = SSIM_WIN[k];
        const float a = xp[src + k], b = yp[src + k];
        const float wa = w * a, wb = w * b;
        mx += wa;
        my += wb;
        mxx += wa * a;
        myy += wb * b;
        mxy += wa * b;
    }
    const size_t i = (size_t)row * Wx + col;
    h5[i] = mx;
    h5[plane + i] = my;
    h5[2 * plane + i] = mxx;
    h5[3 * plane + i] = myy;
    h5[4 * plane + i] = mxy;
}

// Vertical blur of the 5 maps, the SSIM map and its derivatives w.r.t. the blurred maps that depend on x:
// coef = ssim_scale * [dS/dmu_x, dS/dE[xx], dS/dE[xy]] (0 outside the image), smap = SSIM. No barrier (the
// sums are ssim_sums': with one here PoCL ran this kernel 1.7 times as long). Global (Wx, 3H).
__kernel void ssim_blur_v5(const int W, const int H, const int Wx, const int Ws, const float ssim_scale,
                           __global const float* h5,     // [5,3,Hp,Wx]
                           __global float* coef,         // [3,3,Hp,Ws]
                           __global float* smap) {       // [3H,Wx]
    const int col = get_global_id(0), row = get_global_id(1);
    const int Hp = H + 2 * SR;
    const int c = row / H, yr = row - c * H;
    const bool inside = col < W;
    const size_t plane = (size_t)3 * Hp * Wx, src = (size_t)(c * Hp + yr) * Wx + col;
    float mx = 0.0f, my = 0.0f, exx = 0.0f, eyy = 0.0f, exy = 0.0f;
#pragma unroll
    for (int k = 0; k < TAPS; ++k) {
        const float w = SSIM_WIN[k];
        const size_t j = src + (size_t)k * Wx;
        mx += w * h5[j];
        my += w * h5[plane + j];
        exx += w * h5[2 * plane + j];
        eyy += w * h5[3 * plane + j];
        exy += w * h5[4 * plane + j];
    }
    const float mx2 = mx * mx, my2 = my * my, mxy = mx * my;
    const float a1 = 2.0f * mxy + VGR_SSIM_C1;
    const float a2 = 2.0f * (exy - mxy) + VGR_SSIM_C2;
    const float b1 = mx2 + my2 + VGR_SSIM_C1;
    const float b2 = (exx - mx2) + (eyy - my2) + VGR_SSIM_C2;
    const float inv_d = 1.0f / (b1 * b2);
    const float s = a1 * a2 * inv_d;
    // S = a1 a2 / (b1 b2): dS/dmu_x = 2 (mu_y (a2 - a1) + mu_x S (b1 - b2)) / (b1 b2),
    // dS/dE[xx] = -S / b2, dS/dE[xy] = 2 a1 / (b1 b2).
    const size_t cplane = (size_t)3 * Hp * Ws, o = (size_t)(c * Hp + yr + SR) * Ws + col + SR;
    const float ca = ssim_scale * 2.0f * (my * (a2 - a1) + mx * s * (b1 - b2)) * inv_d;
    const float cb = ssim_scale * (-s * b1 * inv_d);
    const float cc = ssim_scale * 2.0f * a1 * inv_d;
    coef[o] = inside ? ca : 0.0f;  // outside the image: keep the zero border zero
    coef[cplane + o] = inside ? cb : 0.0f;
    coef[2 * cplane + o] = inside ? cc : 0.0f;
    smap[(size_t)row * Wx + col] = s;
}

// partials[k*G + g] for k = |x-y|, SSIM, (x-y)^2: one work-item per image row (rows channel-major) summing
// its W pixels in order, group_sum3 over the work-group's rows. Global round_up(3H, WG).
__kernel void ssim_sums(const int W, const int H, const int Wx, const int Ws,
                        __global const float* smap,   // [3H,Wx]
                        __global const float* xp,     // [3,Hp,Ws]
                        __global const float* yp,     // [3,Hp,Ws]
                        __global float* partials) {   // [3,G] G = work-groups of the launch
    __local float red[3][WG];
    const int row = get_global_id(0);
    float sa = 0.0f, ss = 0.0f, sq = 0.0f;
    if (row < 3 * H) {
        const int c = row / H, yr = row - c * H;
        const size_t o = (size_t)(c * (H + 2 * SR) + yr + SR) * Ws + SR, so = (size_t)row * Wx;
        for (int x = 0; x < W; ++x) {
            const float d = xp[o + x] - yp[o + x];
            sa += fabs(d);
            ss += smap[so + x];
            sq += d * d;
        }
    }
    group_sum3(red, get_local_id(0), sa, ss, sq, get_num_groups(0), get_group_id(0), partials);
}

// Horizontal blur of the 3 coefficient maps on every padded row (the window is symmetric, so the adjoint
// of the zero-padded 'same' blur is the same blur). Global (Wx, 3Hp).
__kernel void ssim_blur_h3(const int Wx, const int Hp, const int Ws,
                           __global const float* coef,  // [3,3,Hp,Ws]
                           __global float* h3) {        // [3,3,Hp,Wx]
    const int col = get_global_id(0), row = get_global_id(1);
    const size_t src = (size_t)row * Ws + col, cplane = (size_t)3 * Hp * Ws, plane = (size_t)3 * Hp * Wx;
    float s0 = 0.0f, s1 = 0.0f, s2 = 0.0f;
#pragma unroll
    for (int k = 0; k < TAPS; ++k) {
        const float w = SSIM_WIN[k];
        s0 += w * coef[src + k];
        s1 += w * coef[cplane + src + k];
        s2 += w * coef[2 * cplane + src + k];
    }
    const size_t i = (size_t)row * Wx + col;
    h3[i] = s0;
    h3[plane + i] = s1;
    h3[2 * plane + i] = s2;
}

// Vertical blur of the 3 maps and the chain rule through mu_x = G*x, E[xx] = G*(x x), E[xy] = G*(x y):
// grad = G*c0 + 2 x G*c1 + y G*c2 + l1_scale sign(x - y), written or added. Global (Wx, 3H).
__kernel void ssim_grad(const int W, const int H, const int Wx, const int Ws, const float l1_scale,
                        const int accumulate,
                        __global const float* h3,  // [3,3,Hp,Wx]
                        __global const float* xp,  // [3,Hp,Ws]
                        __global const float* yp,  // [3,Hp,Ws]
                        __global float* grad) {    // [3,H,W]
    const int col = get_global_id(0), row = get_global_id(1);
    const int Hp = H + 2 * SR;
    const int c = row / H, yr = row - c * H;
    const size_t plane = (size_t)3 * Hp * Wx, src = (size_t)(c * Hp + yr) * Wx + col;
    float s0 = 0.0f, s1 = 0.0f, s2 = 0.0f;
#pragma unroll
    for (int k = 0; k < TAPS; ++k) {
        const float w = SSIM_WIN[k];
        const size_t j = src + (size_t)k * Wx;
        s0 += w * h3[j];
        s1 += w * h3[plane + j];
        s2 += w * h3[2 * plane + j];
    }
    const size_t o = (size_t)(c * Hp + yr + SR) * Ws + col + SR;
    const float xi = xp[o], yi = yp[o];
    const float g = s0 + 2.0f * xi * s1 + yi * s2 + l1_scale * sign(xi - yi);
    if (col < W) {
        const size_t i = (size_t)row * W + col;
        grad[i] = accumulate ? grad[i] + g : g;
    }
}
