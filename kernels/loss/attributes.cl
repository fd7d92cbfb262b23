// Owns: the label and feature losses: mean squared error between rendered extra-channel planes
// [c0, c0 + K) of extras [C,H,W] and target planes [K,H,W], over the pixels, and its gradient (times a
// weight) added to v_extras. Each plane k weighs its pixels by pix_w[2k] where the target is above 0.5 and
// by pix_w[2k + 1] elsewhere (the labels' class balance; all ones for features). Per-work-group partial
// sums, summed in a fixed order by attr_reduce.

__kernel void attr_mse(const uint hw, const int c0, const int K, const float weight,
                       __global const float* extras,   // [C,H,W]
                       __global const float* target,   // [K,H,W]
                       __global const float* pix_w,    // [K,2] pixel weight on (target > 0.5, else)
                       __global float* v_extras,       // [C,H,W] added to
                       __global float* partials,       // [groups]
                       __local float* scratch) {       // [work-group size]
    const uint p = get_global_id(0), lid = get_local_id(0), wg = get_local_size(0);
    float s = 0.f;
    if (p < hw) {
        const float inv = 1.f / ((float)hw * (float)K);
        for (int k = 0; k < K; ++k) {
            const size_t e = (size_t)(c0 + k) * hw + p;
            const float g = target[(size_t)k * hw + p];
            const float d = extras[e] - g, w = pix_w[2 * k + (g > 0.5f ? 0 : 1)];
            s += w * d * d;
            v_extras[e] += weight * 2.f * w * d * inv;
        }
        s *= inv;
    }
    scratch[lid] = s;
    barrier(CLK_LOCAL_MEM_FENCE);
    for (uint o = wg / 2; o > 0; o >>= 1) {
        if (lid < o) scratch[lid] += scratch[lid + o];
        barrier(CLK_LOCAL_MEM_FENCE);
    }
    if (lid == 0) partials[get_group_id(0)] = scratch[0];
}

// One work-group of ATTR_WG: strided slices, then work-item 0 sums the slices in order (repeatable).
#ifndef ATTR_WG
#define ATTR_WG 64
#endif
__kernel void attr_reduce(const uint groups, const uint slot,
                          __global const float* partials,  // [groups]
                          __global float* out) {           // [slots]
    __local float red[ATTR_WG];
    const uint l = get_local_id(0);
    float s = 0.f;
    for (uint g = l; g < groups; g += ATTR_WG) s += partials[g];
    red[l] = s;
    barrier(CLK_LOCAL_MEM_FENCE);
    if (l != 0) return;
    s = 0.f;
    for (int k = 0; k < ATTR_WG; ++k) s += red[k];
    out[slot] = s;
}
