// Owns: the occlusion-order term (docs/training.md "Occlusion order"): pairs of pixels of one frame, one
// behind the other by the flows' occlusions (vgr prep, order/pairs.npy); the rendered depth in front must be
// nearer than the one behind by a margin: L = (1/n) sum max(0, D[front] - D[behind] + margin) over the frame's
// n pairs, and dL/dD. No pixel is in two pairs (prep makes it so), so the gradient is written without
// atomics. Two launches: hinges and gradient (with per-group sums), the total (one work-group, fixed order).
// Defines: WG (work-group size of order_hinge and order_reduce).

#ifndef WG
#define WG 64
#endif
#include "loss/group_sum.h"

__kernel void order_hinge(const uint first, const uint n, const int width, const float margin, const float scale,
                          __global const int* pairs,    // [P,4] x, y behind; x, y in front; this frame's from first
                          __global const float* depth,  // [H,W] rendered depth
                          __global float* grad,         // [H,W] dL/dD, scale x the hinge's derivative added
                          __global float* partials) {   // [3,G] sum of hinges, pairs, 0
    __local float red[3][WG];
    const uint i = get_global_id(0);
    float h = 0.f, c = 0.f;
    if (i < n) {
        const int4 p = vload4(first + i, pairs);
        const int b = p.y * width + p.x, f = p.w * width + p.z;
        c = 1.f;
        const float d = depth[f] - depth[b] + margin;
        if (d > 0.f) {
            h = d;
            grad[f] += scale;
            grad[b] -= scale;
        }
    }
    group_sum3(red, get_local_id(0), h, c, 0.f, get_num_groups(0), get_group_id(0), partials);
}

__kernel void order_reduce(const uint groups,
                           __global const float* partials,  // [3,G] from order_hinge
                           __global float* out) {           // [2] mean hinge, pairs
    __local float rs[WG], rc[WG];
    partials_mean(groups, 1, 1, partials, out, rs, rc);  // sum / (count max(1, 1))
}
