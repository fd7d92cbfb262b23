// Owns: the deterministic second stage of every loss reduction (per-work-group partial sums -> scaled
// totals, summed in a fixed order with compensation; no atomics) and the MSE partial sums of two arrays.
// WG (a power of two, given by the host) is the work-group size of both kernels.
#ifndef WG
#define WG 64
#endif

// Work-group k (global (WG, K), local (WG, 1)) sums row k of partials: out[k] = scale * sum_g partials[k*G + g].
// Each work-item sums a strided slice (Kahan), then a fixed tree over the work-group.
__kernel void reduce_partials(const uint G, const float scale,
                              __global const float* partials,  // [K,G]
                              __global float* out) {           // [K]
    __local float red[WG];
    const uint k = get_group_id(1), lid = get_local_id(0);
    __global const float* row = partials + (size_t)k * G;
    float s = 0.0f, comp = 0.0f;
    for (uint i = lid; i < G; i += WG) {
        const float yv = row[i] - comp;
        const float t = s + yv;
        comp = (t - s) - yv;
        s = t;
    }
    red[lid] = s;
    barrier(CLK_LOCAL_MEM_FENCE);
    for (uint h = WG / 2; h > 0; h >>= 1) {
        if (lid < h) red[lid] += red[lid + h];
        barrier(CLK_LOCAL_MEM_FENCE);
    }
    if (lid == 0) out[k] = red[0] * scale;
}

// Per-work-group sums of (a - b)^2 over n values (global round_up(n, WG), local WG).
__kernel void sq_diff_partials(const uint n,
                               __global const float* a,    // [n]
                               __global const float* b,    // [n]
                               __global float* partials) { // [G] G = number of work-groups
    __local float red[WG];
    const uint i = get_global_id(0), lid = get_local_id(0);
    float v = 0.0f;
    if (i < n) {
        const float d = a[i] - b[i];
        v = d * d;
    }
    red[lid] = v;
    barrier(CLK_LOCAL_MEM_FENCE);
    if (lid == 0) {  // fixed order
        float s = 0.0f;
        for (int t = 0; t < WG; ++t) s += red[t];
        partials[get_group_id(0)] = s;
    }
}
